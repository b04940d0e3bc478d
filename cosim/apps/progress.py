"""Progress people can read: a live bar on a terminal (tqdm), plain one-line updates elsewhere (CI logs)."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """Counts finished items of a known total, and failures among them.

    On a terminal: tqdm's bar with done/total, rate, ETA and the failures so far. Elsewhere: one
    line at each tenth of the total and at least every `every` seconds, and one at the end.
    """

    def __init__(self, total: int, label: str, unit: str = "case", stream=None, every: float = 10.0):
        self.total, self.label, self.unit = total, label, unit
        self.stream = stream or sys.stderr
        self.done = self.failed = 0
        self.every = every
        self._bar = None
        self._started = self._last_time = time.monotonic()
        self._last_tenth = 0
        if self.stream.isatty():
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=label, unit=unit, file=self.stream, dynamic_ncols=True,
                             postfix={"failed": 0})

    def update(self, n: int = 1, failed: int = 0) -> None:
        self.done += n
        self.failed += failed
        if self._bar is not None:
            self._bar.update(n)
            if failed:
                self._bar.set_postfix(failed=self.failed)
            return
        now = time.monotonic()
        tenth = 10 * self.done // max(self.total, 1)
        if tenth > self._last_tenth or now - self._last_time >= self.every or self.done == self.total:
            self._last_tenth, self._last_time = tenth, now
            print(self.line(now), file=self.stream, flush=True)

    def line(self, now: float | None = None) -> str:
        elapsed = (now or time.monotonic()) - self._started
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        return (f"{self.label}: {self.done}/{self.total} {self.unit}s, {rate:.3g}/s, ETA {eta:.0f} s, "
                f"{self.failed} failed")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
