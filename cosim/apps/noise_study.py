"""`spherebot study noise`: the paper's robustness-under-noise claim under every reading of its words.

Section IV: with zeta = 0.5 and "SNR = 20 dB", PID + FNN "is much more robust ... and gives
more satisfactory results regarding smaller rise time and settling time than the PID
controller working alone". The paper does not say where the noise enters, against which
power the SNR is taken, or how often it is drawn, so the study crosses

    the noise readings      x  the derivative           x  the learning law
    (READINGS below)           paper (backward           paper, dead zone,
                               difference) or filtered    per-set width law

and runs PID and PID + FNN over the same N seeds in every cell (lockstep batches). The claim
is judged seed-paired: for each seed, PID + FNN's measure minus PID's under the same noise;
a measure is "smaller" when the 95 % interval of the mean difference lies below zero in
every reference segment. The claim holds in a cell when rise time, settling time and IAE are
all smaller. Settling and rise are read off a moving average of the true omega (see
`cosim.metrics`); a run that never settles counts as the segment's length, so the settling
difference of such runs is a bound, never a win.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ..batch import BATCH_RUNS, run_batches
from ..metrics import (MOVING_AVERAGE_WINDOW, NOISE_METRIC_NAMES, NOISE_SETTLING_BAND, TAIL_WINDOW, mean_interval,
                       noise_run_metrics)
from ..results import atomic_write, csv_bytes
from ..scenario import Scenario, load_scenario

__all__ = ["READINGS", "DERIVATIVES", "LEARNING_LAWS", "COMPARED", "compare_runs", "noise_study", "write_noise_study"]

# name -> ([noise] settings, what it means)
READINGS = {
    "literal": ({}, "measurement noise, SNR on the reference's mean square, a new draw every sampling period"),
    "signal-snr": ({"noise_snr_of": "signal"}, "measurement noise, SNR on the noise-free omega's mean square "
                                               "(awgn 'measured')"),
    "held-0.1s": ({"noise_hold": 0.1}, "measurement noise as literal, each draw held 0.1 s (Simulink's "
                                       "Band-Limited White Noise at its default sample time)"),
    "torque": ({"noise_where": "torque", "noise_snr_of": "signal"}, "noise on the applied torque, SNR on the "
                                                                    "noise-free torque's mean square"),
}
FILTER_TIME_CONSTANT = 0.01  # s: 16 Hz corner, ten sampling periods, well above the loop's bandwidth
DERIVATIVES = {"paper": 0.0, "filtered": FILTER_TIME_CONSTANT}
LEARNING_LAWS = ("paper", "dead-zone", "per-set")
DEAD_ZONE_FACTOR = 2.0  # the dead zone: this many times the learning error's noise floor
COMPARED = ("rise_time_ma", "settling_time_ma", "iae")  # the claim's words: rise time, settling time, robustness
SEGMENT_COLUMNS = ("reading", "derivative", "learning", "dead_zone", "controller", "seed", "segment") \
    + NOISE_METRIC_NAMES + ("complete",)


def _cell_scenario(base: Scenario, reading: str, derivative: str, learning: str, dead_zone: float, seed: int):
    controller = dict(base.controller, derivative_time_constant=DERIVATIVES[derivative])
    if learning == "dead-zone":
        controller["learning_dead_zone"] = dead_zone
    elif learning == "per-set":
        controller["width_law"] = "per-set"
    return dataclasses.replace(base, seed=seed, controller=controller, **READINGS[reading][0])


def _chunk_metrics(chunk, kind, fmu_path):
    """One lockstep batch: key -> (segment metrics, complete, spread of tau_c before the first change)."""
    out = {}
    for (key, scenario), result in zip(chunk, run_batches([s for _, s in chunk], kind, fmu_path)):
        t = result.array("time")
        if result.complete:
            ms = noise_run_metrics(t, result.array("reference"), result.array("omega"), result.array("tau"),
                                   scenario.initial.get("theta_dot", 0.0))
        else:  # diverged: every measure is unknown, and the run counts as not settled
            ms = [dict.fromkeys(NOISE_METRIC_NAMES, math.nan) for _ in scenario.reference]
        first_change = scenario.reference[1][0] if len(scenario.reference) > 1 else t[-1]
        quiet = (t > first_change - TAIL_WINDOW) & (t < first_change)
        floor = float(np.std(result.array("tau_c")[quiet])) if result.complete else math.nan
        out[key] = (ms, result.complete, floor)
    return out


def _run_all(jobs, kind, fmu_path, progress, workers, stop_requested=lambda: False):
    """Every job (key, scenario) in lockstep batches of BATCH_RUNS, spread over `workers` processes."""
    from concurrent.futures import FIRST_COMPLETED, wait

    from .processes import spawn_pool, stop_pool

    chunks = [jobs[k:k + BATCH_RUNS] for k in range(0, len(jobs), BATCH_RUNS)]
    out, done = {}, 0
    if workers <= 1 or len(chunks) == 1:
        for chunk in chunks:
            if stop_requested():
                raise KeyboardInterrupt
            out.update(_chunk_metrics(chunk, kind, fmu_path))
            done += len(chunk)
            if progress:
                progress(done, len(jobs))
        return out
    pool = spawn_pool(workers)
    try:
        pending = {pool.submit(_chunk_metrics, chunk, kind, str(fmu_path)): len(chunk) for chunk in chunks}
        while pending:
            finished, _ = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            if stop_requested():  # SIGINT or SIGTERM turned into a request by the command
                raise KeyboardInterrupt
            for future in finished:
                out.update(future.result())
                done += pending.pop(future)
                if progress:
                    progress(done, len(jobs))
    except BaseException:  # Ctrl-C, SIGTERM or a failed batch: do not wait for the other batches
        stop_pool(pool)
        raise
    pool.shutdown()
    return out


def _censored(ms, name, k, base):
    value = ms[k][name]
    if math.isnan(value) and name in ("rise_time_ma", "settling_time_ma"):
        return base[k][1] - base[k][0]  # never reached / never settled: the segment's length
    return value


def _known_interval(values) -> tuple[float, float]:
    """Mean and 95 % half-width of the values that are not NaN (NaN, NaN when there are none)."""
    known = [v for v in values if not math.isnan(v)]
    return mean_interval(known) if known else (math.nan, math.nan)


def compare_runs(pid_runs, fnn_runs, spans) -> dict:
    """Seed-paired comparison of PID + FNN against PID.

    pid_runs, fnn_runs: lists (one per seed, same seeds in the same order) of per-segment metric
    dicts; spans: [(t_start, t_end)] of the segments. Returns, per measure and segment, both
    controllers' mean and interval, the paired difference's, and whether it is smaller; and
    `holds`: every compared measure smaller in every segment.
    """
    table = {}
    for name in NOISE_METRIC_NAMES:
        rows = []
        for k in range(len(spans)):
            pid = [_censored(ms, name, k, spans) for ms in pid_runs]
            fnn = [_censored(ms, name, k, spans) for ms in fnn_runs]
            diff = [b - a for a, b in zip(pid, fnn)]
            valid = [d for d in diff if not math.isnan(d)]
            d_mean, d_half = _known_interval(diff)
            smaller = bool(valid) and len(valid) == len(diff) and d_mean + d_half < 0
            rows.append({"pid": _known_interval(pid), "fnn": _known_interval(fnn),
                "difference": (d_mean, d_half), "smaller": smaller,
                "pid_settled": sum(not math.isnan(ms[k][name]) for ms in pid_runs),
                "fnn_settled": sum(not math.isnan(ms[k][name]) for ms in fnn_runs)})
        table[name] = rows
    table["holds"] = all(row["smaller"] for name in COMPARED for row in table[name])
    return table


def noise_study(fmu_path, seeds: int = 32, scenario: Scenario | None = None, progress=None,
                workers: int | None = None, stop_requested=lambda: False) -> dict:
    """Run every cell; return its per-run rows, its comparisons and the dead zones used.

    workers: processes for the batches (default: one per core, at most 4); 1 runs in this process.
    stop_requested: polled between batches (and every second while waiting for one); when true, the study
    stops its workers and raises KeyboardInterrupt.
    """
    import os

    if workers is None:
        workers = min(4, os.cpu_count() or 1)
    base = scenario if scenario is not None else load_scenario("noisy")
    seed_list = list(range(seeds))
    spans = [(t, base.reference[k + 1][0] if k + 1 < len(base.reference) else base.stop_time)
             for k, (t, _) in enumerate(base.reference)]
    conventional = [(r, d) for r in READINGS for d in DERIVATIVES]

    def report(stage):
        return (lambda done, total: progress(f"{stage}: {done}/{total} runs")) if progress else None

    pid = _run_all([((r, d, s), _cell_scenario(base, r, d, "paper", 0.0, s)) for r, d in conventional
                    for s in seed_list], "pid", fmu_path, report("PID"), workers, stop_requested)
    # The dead zone: DEAD_ZONE_FACTOR times the learning error's noise floor in the cell, i.e. the spread of
    # tau_c of PID alone over the last 2 s before the first reference change, averaged over the seeds.
    dead_zones = {(r, d): DEAD_ZONE_FACTOR * float(np.nanmean([pid[(r, d, s)][2] for s in seed_list]))
                  for r, d in conventional}
    fnn = _run_all([((r, d, law, s), _cell_scenario(base, r, d, law, dead_zones[(r, d)], s)) for r, d in conventional
                    for law in LEARNING_LAWS for s in seed_list], "pid-fnn", fmu_path, report("PID + FNN"), workers,
                   stop_requested)
    rows, cells = [], []
    for r, d in conventional:
        for law in LEARNING_LAWS:
            dz = dead_zones[(r, d)] if law == "dead-zone" else 0.0
            pid_runs = [pid[(r, d, s)][0] for s in seed_list]
            fnn_runs = [fnn[(r, d, law, s)][0] for s in seed_list]
            for controller, runs, complete in (("pid", pid_runs, [pid[(r, d, s)][1] for s in seed_list]),
                                               ("pid-fnn", fnn_runs, [fnn[(r, d, law, s)][1] for s in seed_list])):
                for s, ms, ok in zip(seed_list, runs, complete):
                    for k, m in enumerate(ms):
                        rows.append((r, d, law, dz, controller, s, k + 1, *(m[n] for n in NOISE_METRIC_NAMES), ok))
            cells.append({"reading": r, "derivative": d, "learning": law, "dead_zone": dz,
                          "diverged": (sum(not pid[(r, d, s)][1] for s in seed_list),
                                       sum(not fnn[(r, d, law, s)][1] for s in seed_list)),
                          "comparison": compare_runs(pid_runs, fnn_runs, spans)})
    return {"rows": rows, "cells": cells, "seeds": seeds, "spans": spans, "scenario": base}


def _pm(pair, digits=3) -> str:
    mean, half = pair
    if math.isnan(mean):
        return "n/a"
    return f"{mean:.{digits}f} ± {half:.{digits}f}" if not math.isnan(half) else f"{mean:.{digits}f}"


def literal_verdict(cell) -> str:
    return "holds" if cell["comparison"]["holds"] else "does not hold"


def report_section(study: dict, figure: str | None = None, level: int = 2) -> str:
    """Markdown: the set-up, one row per cell with its verdict, and the cells where the claim holds."""
    h = "#" * level
    seeds, cells = study["seeds"], study["cells"]
    held = [c for c in cells if c["comparison"]["holds"]]
    literal = next(c for c in cells if (c["reading"], c["derivative"], c["learning"]) == ("literal", "paper", "paper"))
    lines = [f"{h} Noise: the robustness claim over {seeds} seeds per cell", "",
             "The paper (Section IV): with zeta = 0.5 and SNR = 20 dB, PID + FNN is \"much more robust\" with "
             "\"smaller rise time and settling time than the PID controller working alone\". Judged seed-paired "
             f"(PID + FNN minus PID under the same noise, mean ± 95 % t-interval over {seeds} seeds): a measure is "
             "smaller when the interval lies below zero in all three segments; the claim holds when rise time, "
             "settling time and IAE all are. Rise and settling are read off a centred "
             f"{MOVING_AVERAGE_WINDOW:g} s moving average of the true omega, the band is ±{NOISE_SETTLING_BAND:.0%} "
             "of the reference step, a run that never settles counts as the segment's length. "
             f"Filtered derivative: T = {FILTER_TIME_CONSTANT:g} s. Dead zone: {DEAD_ZONE_FACTOR:g} x the spread "
             "of PID's tau_c over the 2 s before the first reference change (the learning error's noise floor), per "
             "cell. Per-set: Theorem 1's width law with each set's own s_i^2.", "",
             "Readings: " + "; ".join(f"**{name}**: {text}" for name, (_, text) in READINGS.items()) + ".", "",
             f"**The literal reading** (paper's derivative and learning law): the claim "
             f"**{literal_verdict(literal)}**. " + _cell_summary(literal), ""]
    if held:
        lines += ["Cells where the claim holds: " + "; ".join(
            f"{c['reading']} / {c['derivative']} derivative / {c['learning']} learning ({_cell_summary(c)})"
            for c in held) + ".", ""]
    else:
        lines += ["The claim holds in none of the cells.", ""]
    lines += ["| reading | derivative | learning | dead zone [N.m] | rise (MA) PID / PID+FNN [s] | "
              "settling (MA) PID / PID+FNN [s] | IAE PID / PID+FNN [rad] | RMS torque PID / PID+FNN [N.m] | "
              "diverged PID / PID+FNN | claim |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in cells:
        cmp = c["comparison"]

        def both(name, digits=3):
            return "<br>".join(f"{_pm(row['pid'], digits)} / {_pm(row['fnn'], digits)}{'' if name not in COMPARED else (' ✓' if row['smaller'] else ' ✗')}"
                               for row in cmp[name])
        lines.append(f"| {c['reading']} | {c['derivative']} | {c['learning']} | {c['dead_zone']:.3g} | "
                     f"{both('rise_time_ma')} | {both('settling_time_ma')} | {both('iae')} | {both('rms_torque', 2)} | "
                     f"{c['diverged'][0]} / {c['diverged'][1]} | {'**holds**' if cmp['holds'] else 'no'} |")
    lines += ["", "Each cell shows the three segments (0-5, 5-10, 10-15 s) one per line; ✓: PID + FNN smaller "
              "(paired interval below zero), ✗: not. Per-run rows: `noise_study.csv`."]
    if figure:
        lines += ["", f"![{figure}]({figure})"]
    return "\n".join(lines) + "\n"


def describe_difference(comparison) -> str:
    """The paired differences of the compared measures, per segment, with their verdicts."""
    parts = []
    for name, label, unit in (("rise_time_ma", "rise", "s"), ("settling_time_ma", "settling", "s"),
                              ("iae", "IAE", "rad")):
        diffs = ", ".join(_pm(row["difference"]) for row in comparison[name])
        verdict = "smaller" if all(row["smaller"] for row in comparison[name]) else "not smaller"
        parts.append(f"{label} {diffs} {unit} ({verdict})")
    return "; ".join(parts)


MEASURE_LABELS = {"iae": "IAE [rad]", "rms_error_tail": f"RMS error, last {TAIL_WINDOW:g} s [rad/s]",
                  "rise_time_ma": "rise time (moving average) [s]",
                  "settling_time_ma": "settling time (moving average) [s]", "rms_torque": "RMS torque [N.m]"}


def comparison_table(comparison, seeds: int) -> list[str]:
    """Markdown rows: every measure per segment, PID and PID + FNN (mean ± 95 % interval) and the paired difference."""
    lines = [f"| measure | segment | PID | PID + FNN | PID+FNN − PID (paired) | settled PID / PID+FNN of {seeds} |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name in NOISE_METRIC_NAMES:
        for k, row in enumerate(comparison[name]):
            settled = (f"{row['pid_settled']} / {row['fnn_settled']}" if name in ("rise_time_ma", "settling_time_ma")
                       else "")
            mark = (" (smaller)" if row["smaller"] else " (not smaller)") if name in COMPARED else ""
            lines.append(f"| {MEASURE_LABELS[name]} | {k + 1} | {_pm(row['pid'])} | {_pm(row['fnn'])} | "
                         f"{_pm(row['difference'])}{mark} | {settled} |")
    return lines


def _cell_summary(cell) -> str:
    return describe_difference(cell["comparison"])


def figure(study: dict, path: Path) -> None:
    """Mean ± 95 % interval of each measure (averaged over the segments per seed), PID beside PID + FNN."""
    from .style import CONTROLLER_COLOURS, pyplot, save_figure

    plt = pyplot()
    cells = study["cells"]
    rows = study["rows"]
    names = (("rise_time_ma", "rise time (moving average) [s]"), ("settling_time_ma", "settling time (moving average) [s]"),
             ("iae", "IAE [rad]"), ("rms_torque", "RMS torque [N.m]"))
    labels = [f"{c['reading']}\n{c['derivative']} d/dt\n{c['learning']}" for c in cells]
    index = {n: SEGMENT_COLUMNS.index(n) for n in SEGMENT_COLUMNS}
    spans = study["spans"]
    fig, axes = plt.subplots(len(names), 1, figsize=(max(10, 0.6 * len(cells)), 11), sharex=True)
    x = np.arange(len(cells))
    for ax, (name, label) in zip(axes, names):
        for offset, controller, text in ((-0.17, "pid", "PID"), (0.17, "pid-fnn", "PID + FNN")):
            colour = CONTROLLER_COLOURS[controller]
            means, halves = [], []
            for c in cells:
                per_seed = {}
                for row in rows:
                    if (row[0], row[1], row[2], row[4]) == (c["reading"], c["derivative"], c["learning"], controller):
                        value = row[index[name]]
                        if math.isnan(value) and name in ("rise_time_ma", "settling_time_ma"):
                            value = spans[row[6] - 1][1] - spans[row[6] - 1][0]
                        per_seed.setdefault(row[5], []).append(value)
                m, half = mean_interval([np.mean(v) for v in per_seed.values()])
                means.append(m)
                halves.append(half)
            ax.errorbar(x + offset, means, yerr=halves, fmt="o", color=colour, capsize=3, label=text)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
        if name == "rms_torque":  # the paper's derivative on noise gives tens of N.m, a filtered one about 1
            ax.set_yscale("log")
    axes[0].legend(loc="upper right")
    axes[0].set_title(f"Noise study: mean over the segments, 95 % interval over {study['seeds']} seeds "
                      "(never settled = segment length)")
    axes[-1].set_xticks(x, labels, fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)


def write_noise_study(study: dict, out_dir) -> dict:
    """noise_study.csv (one row per run and segment), noise_study.png and noise_study.md into out_dir."""
    out = Path(out_dir)
    atomic_write(out / "noise_study.csv", csv_bytes(SEGMENT_COLUMNS, study["rows"]).replace(b"'", b""))
    figure(study, out / "noise_study.png")
    section = report_section(study, "noise_study.png")
    atomic_write(out / "noise_study.md", section.encode())
    return {"csv": out / "noise_study.csv", "figure": out / "noise_study.png", "report": out / "noise_study.md",
            "section": section}
