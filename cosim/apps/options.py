"""What several commands share on the command line: the FMU they drive, and signals turned into a stop request."""

from __future__ import annotations

__all__ = ["StopFlag", "resolve_fmu"]


def resolve_fmu(path):
    """The --fmu given, or the built-in plant FMU from the build cache (built if needed)."""
    from fmu import build_fmu

    return path if path is not None else build_fmu()


class StopFlag:
    """Turns SIGINT/SIGTERM into a request the long loops poll, so what is finished is written first."""

    def __init__(self):
        self.signal = None

    def __call__(self) -> bool:
        return self.signal is not None

    def install(self):
        import signal

        def handler(signum, frame):
            self.signal = signum

        self._previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def restore(self):
        import signal

        for s, h in self._previous.items():
            signal.signal(s, h)
