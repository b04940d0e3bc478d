"""Parameter studies on Dask: `spherebot sweep STUDY.toml`.

A study file:

    [study]
    scenario = "nominal"             # built-in name, or a scenario file (relative to this file)
    controller = "pid-fnn"
    mode = "cs"                      # optional, "cs" or "me"

    [grid]                           # every combination of these values
    "controller.learning_rate" = [10.0, 30.0, 100.0]
    "plant.zeta" = [0.2, 0.5, 0.8]

    [random]                         # optional Monte-Carlo draws, crossed with the grid
    draws = 8
    seed = 1
    "noise.seed" = { integers = [0, 1000000] }     # inclusive bounds
    "plant.I_p" = { uniform = [0.004, 0.02] }

Fields are "section.key" of a scenario file ([simulation], [plant], [initial], [noise],
[controller]); every case is validated like a scenario file. Each case runs as one Dask
task on its own FMU instance and leaves `cases/<id>.json` (atomically) in the output
folder, so a study that is interrupted or fails half-way resumes where it stopped: cases
already done are skipped. The metrics table (`metrics.csv`, `metrics.parquet`) is
assembled from the case files at the end, plus `figure.png` for a one- or two-axis grid.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import random
import tomllib
from pathlib import Path

from ..errors import ConfigurationError

__all__ = ["Study", "load_study", "expand_cases", "run_case", "run_study", "METRIC_COLUMNS"]

METRIC_COLUMNS = ("complete", "diverged", "worst_settling_time", "mean_settling_time", "worst_abs_steady_state_error",
                  "worst_overshoot", "iae", "worst_takeover_ratio", "max_abs_tau_rate", "wall_time")
_FIELD_SECTIONS = ("simulation", "plant", "initial", "noise", "controller")


class Study:
    """A validated study: the base scenario's TOML data, the controller, and the cases."""

    def __init__(self, path: Path, base_data: dict, base_name: str, base_source: str, controller: str, mode: str,
                 cases: list[dict], grid_axes: list[str]):
        self.path, self.base_data, self.base_name, self.base_source = path, base_data, base_name, base_source
        self.controller, self.mode, self.cases, self.grid_axes = controller, mode, cases, grid_axes


def _fail(path, where, message):
    return ConfigurationError(f"{path}: {where}: {message}")


def _field(path, name):
    section, _, key = name.partition(".")
    if section not in _FIELD_SECTIONS or not key:
        raise _fail(path, f"'{name}'", f"not a field; allowed: section.key with section one of "
                                       f"{', '.join(_FIELD_SECTIONS)}")
    return section, key


def _base_scenario_data(path: Path, name: str):
    from importlib import resources

    from ..scenario import BUILT_IN_SCENARIOS

    if name in BUILT_IN_SCENARIOS:
        text = resources.files("cosim").joinpath(f"scenarios/{name}.toml").read_text()
        return tomllib.loads(text), name, f"built-in scenario '{name}'"
    file = (path.parent / name) if not Path(name).is_absolute() else Path(name)
    try:
        return tomllib.loads(file.read_text()), file.stem, str(file)
    except FileNotFoundError:
        raise _fail(path, "[study] scenario", f"{name!r}: no such built-in scenario or file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"{file}: malformed TOML: {exc}") from None


def case_scenario(study: Study, overrides: dict):
    """The scenario of one case: the base scenario's data with the overrides, validated."""
    from ..scenario import parse_scenario

    data = json.loads(json.dumps(study.base_data))  # a deep copy of plain TOML data
    for name, value in overrides.items():
        section, key = name.split(".", 1)
        data.setdefault(section, {})[key] = value
    return parse_scenario(data, study.base_name, f"{study.path} (case {case_id(overrides)})")


def case_id(overrides: dict) -> str:
    return hashlib.sha256(json.dumps(overrides, sort_keys=True).encode()).hexdigest()[:12]


def expand_cases(path, grid: dict, randoms: dict) -> list[dict]:
    """Grid x Monte-Carlo draws, as a list of {"section.key": value} overrides (deterministic order)."""
    axes = []
    for name, values in grid.items():
        _field(path, name)
        if not isinstance(values, list) or not values:
            raise _fail(path, f"[grid] {name}", f"{values!r} is not a non-empty list of values")
        axes.append([(name, v) for v in values])
    grid_cases = [dict(combination) for combination in itertools.product(*axes)] if axes else [{}]
    randoms = dict(randoms)
    draws = randoms.pop("draws", 0 if not randoms else 1)
    seed = randoms.pop("seed", 0)
    if isinstance(draws, bool) or not isinstance(draws, int) or not 0 <= draws <= 1_000_000:
        raise _fail(path, "[random] draws", f"{draws!r} is not allowed; allowed: an integer from 0 to 1000000")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise _fail(path, "[random] seed", f"{seed!r} is not an integer")
    samplers = []
    for name, spec in randoms.items():
        _field(path, name)
        if not (isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in ("uniform", "integers")):
            raise _fail(path, f"[random] {name}", f"{spec!r} is not allowed; allowed: {{ uniform = [low, high] }} "
                                                  "or { integers = [low, high] }")
        kind, bounds = next(iter(spec.items()))
        if not (isinstance(bounds, list) and len(bounds) == 2 and all(isinstance(b, (int, float)) and
                                                                       not isinstance(b, bool) for b in bounds)
                and bounds[0] <= bounds[1]):
            raise _fail(path, f"[random] {name}", f"{bounds!r} is not allowed; allowed: [low, high] with low <= high")
        samplers.append((name, kind, bounds))
    if not samplers:
        return grid_cases
    rng = random.Random(seed)
    cases = []
    for _ in range(draws):
        draw = {name: (rng.randint(int(lo), int(hi)) if kind == "integers" else rng.uniform(lo, hi))
                for name, kind, (lo, hi) in samplers}
        cases.extend({**g, **draw} for g in grid_cases)
    return cases


def load_study(path) -> Study:
    from controller import CONTROLLER_KINDS

    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigurationError(f"{path}: no such study file") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise ConfigurationError(f"{path}: cannot be read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"{path}: malformed TOML: {exc}") from None
    for section in data:
        if section not in ("study", "grid", "random"):
            raise _fail(path, f"[{section}]", "unknown section; allowed: study, grid, random")
    study = data.get("study", {})
    for key in study:
        if key not in ("scenario", "controller", "mode"):
            raise _fail(path, f"[study] {key}", "unknown key; allowed: scenario, controller, mode")
    controller = study.get("controller", "pid-fnn")
    if controller not in CONTROLLER_KINDS:
        raise _fail(path, "[study] controller", f"{controller!r} is unknown; allowed: {', '.join(CONTROLLER_KINDS)}")
    mode = study.get("mode", "cs")
    if mode not in ("cs", "me"):
        raise _fail(path, "[study] mode", f"{mode!r} is unknown; allowed: cs, me")
    base_data, base_name, base_source = _base_scenario_data(path, study.get("scenario", "nominal"))
    cases = expand_cases(path, data.get("grid", {}), data.get("random", {}))
    result = Study(path, base_data, base_name, base_source, controller, mode, cases, list(data.get("grid", {})))
    for overrides in cases:  # validate every case before anything runs
        case_scenario(result, overrides)
    return result


_WORKER_FMUS: dict[str, str] = {}


def _worker_fmu(fmu_bytes: bytes) -> str:
    """The FMU as a file on this worker, written once per worker process."""
    import tempfile

    digest = hashlib.sha256(fmu_bytes).hexdigest()
    if digest not in _WORKER_FMUS or not os.path.exists(_WORKER_FMUS[digest]):
        folder = tempfile.mkdtemp(prefix="spherebot-worker-")
        target = os.path.join(folder, "SphericalRobot.fmu")
        with open(target, "wb") as f:
            f.write(fmu_bytes)
        _WORKER_FMUS[digest] = target
    return _WORKER_FMUS[digest]


def run_case(study: Study, overrides: dict, fmu_bytes: bytes, out_dir: str, save_run: bool) -> dict:
    """Run one case on a worker: its own FMU instance; returns and stores its metrics row."""
    from ..master import run
    from ..metrics import run_metrics
    from ..metrics import takeover_ratios
    from ..results import atomic_write, write_run

    identifier = case_id(overrides)
    scenario = case_scenario(study, overrides)
    fmu_path = _worker_fmu(fmu_bytes)
    result = run(scenario, study.controller, fmu_path, study.mode)
    row = {"case": identifier, **overrides, "complete": result.complete, "diverged": result.diverged,
           "max_abs_tau_rate": result.max_abs_tau_rate, "wall_time": result.wall_time}
    if result.complete:
        ms = run_metrics(result.array("time"), result.array("reference"), result.array("omega"))
        settle = [math.inf if math.isnan(m["settling_time"]) else m["settling_time"] for m in ms]
        row.update(worst_settling_time=max(settle), mean_settling_time=sum(settle) / len(settle),
                   worst_abs_steady_state_error=max(abs(m["steady_state_error"]) for m in ms),
                   worst_overshoot=max(m["overshoot"] for m in ms), iae=sum(m["iae"] for m in ms),
                   worst_takeover_ratio=max(takeover_ratios(result)) if study.controller.endswith("fnn") else None)
    else:
        row.update(worst_settling_time=math.inf, mean_settling_time=math.inf, worst_abs_steady_state_error=math.inf,
                   worst_overshoot=math.inf, iae=math.inf, worst_takeover_ratio=None)
    out = Path(out_dir)
    if save_run:
        (out / "runs").mkdir(exist_ok=True)
        write_run(out / "runs" / f"{identifier}.csv", result, fmu_path)
    atomic_write(out / "cases" / f"{identifier}.json", (json.dumps(row, allow_nan=True) + "\n").encode())
    return row


def _figure(out: Path, rows: list[dict], grid_axes: list[str]) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    if not 1 <= len(grid_axes) <= 2:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    if len(grid_axes) == 1:
        (x,) = grid_axes
        pts = sorted((r[x], r["worst_settling_time"]) for r in rows if x in r)
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-")
        ax.set_xlabel(x)
        ax.set_ylabel("worst 2 % settling time [s]")
    else:
        x, y = grid_axes
        xs = sorted({r[x] for r in rows})
        ys = sorted({r[y] for r in rows})
        grid = np.full((len(ys), len(xs)), np.nan)
        for r in rows:
            values = [q["worst_settling_time"] for q in rows if q[x] == r[x] and q[y] == r[y]]
            finite = [v for v in values if math.isfinite(v)]
            grid[ys.index(r[y]), xs.index(r[x])] = np.mean(finite) if finite else np.nan
        image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
        ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        fig.colorbar(image, label="worst 2 % settling time [s] (blank: never settles)")
    ax.set_title("sweep: settling time")
    fig.tight_layout()
    partial = out / "figure.png.partial"
    fig.savefig(partial, format="png", dpi=110)
    plt.close(fig)
    os.replace(partial, out / "figure.png")
    return "figure.png"


def run_study(study: Study, fmu_path, out_dir, scheduler: str | None = None, workers: int | None = None,
              save_runs: bool = False, stream=None) -> dict:
    """Run every case not done yet on Dask; then write metrics.csv, metrics.parquet and figure.png."""
    import sys

    import pandas as pd
    from dask.distributed import Client, LocalCluster, as_completed

    from ..results import atomic_write

    stream = stream or sys.stderr
    out = Path(out_dir)
    (out / "cases").mkdir(parents=True, exist_ok=True)
    done = {p.stem for p in (out / "cases").glob("*.json")}
    todo = [c for c in study.cases if case_id(c) not in done]
    print(f"{len(study.cases)} cases, {len(study.cases) - len(todo)} already done, {len(todo)} to run", file=stream)
    fmu_bytes = Path(fmu_path).read_bytes()
    cluster = None
    interrupted = False
    if todo:
        if scheduler:
            client = Client(scheduler)
        else:
            cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
        try:
            shared = client.scatter(fmu_bytes, broadcast=True)
            futures = [client.submit(run_case, study, c, shared, str(out), save_runs, key=f"case-{case_id(c)}",
                                     pure=False) for c in todo]
            finished = 0
            try:
                for future in as_completed(futures):
                    future.result()
                    finished += 1
                    print(f"\r[{finished}/{len(todo)}] cases done" if stream.isatty() else
                          f"[{finished}/{len(todo)}] case {future.key[5:]} done", end="\n" if not stream.isatty()
                          or finished == len(todo) else "", file=stream, flush=True)
            except KeyboardInterrupt:
                interrupted = True
                client.cancel(futures)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    rows = [json.loads(p.read_text()) for p in sorted((out / "cases").glob("*.json"))]
    wanted = {case_id(c) for c in study.cases}
    rows = [r for r in rows if r["case"] in wanted]
    frame = pd.DataFrame(rows)
    atomic_write(out / "metrics.csv", frame.to_csv(index=False).encode())
    parquet_partial = out / "metrics.parquet.partial"
    frame.to_parquet(parquet_partial, index=False)
    os.replace(parquet_partial, out / "metrics.parquet")
    figure = _figure(out, rows, study.grid_axes) if rows else None
    return {"cases": len(study.cases), "done": len(rows), "interrupted": interrupted, "figure": figure}
