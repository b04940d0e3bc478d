"""Batches: N scenarios (say, noise seeds or learning rates) run in lockstep, one process.

    from cosim.batch import run_batch
    results = run_batch([scenario_1, scenario_2, ...], "pid-fnn", fmu_path)

N Co-Simulation instances of the FMU step together; the controllers are one
`BatchController` vectorized over N; one compiled helper call per step sets every
instance's torque, steps it and reads its omega. Each `RunResult` is what `run` gives for
that scenario alone, up to the last bits (NumPy's exp may round differently from libm's;
the closed loop can amplify that to about 1e-9 over a run: see the README).

Constraints: all scenarios share step and stop_time; damping changes fall on the sampling
grid; Co-Simulation only.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import time as _time
from dataclasses import asdict
from importlib import resources
from pathlib import Path

import numpy as np

from controller.batch import BatchController

from .errors import ConfigurationError, FMIStatusError
from .master import (COLUMNS, OMEGA_BOUND, OMEGA_STATE, STATE_COLUMNS, RunResult, reference_samples,
                     result_columns, signal_power)
from .noise import noise_samples, noise_std
from .plant_fmu import PlantFMU, check_fmu
from .scenario import Scenario

__all__ = ["run_batch"]

_STAGES = {1: "fmi2SetReal", 2: "fmi2DoStep", 3: "fmi2GetReal"}


def _helper():
    """The compiled batch_step helper, built once into the FMU cache beside the FMUs."""
    from fmu.build import cache_directory
    from fmu.errors import BuildError

    source = resources.files("cosim").joinpath("c/batch_step.c").read_bytes()
    key = hashlib.sha256(source).hexdigest()[:20]
    library = cache_directory() / f"batch_step-{key}.so"
    if not library.is_file():
        library.parent.mkdir(parents=True, exist_ok=True)
        compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
        if not compiler:
            raise BuildError("no C compiler found for the batch helper: install gcc or set CC")
        with tempfile.TemporaryDirectory() as tmp:
            src = Path(tmp) / "batch_step.c"
            src.write_bytes(source)
            partial = Path(tmp) / "batch_step.so"
            done = subprocess.run([compiler, "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared", "-o",
                                   str(partial), str(src)], capture_output=True, text=True)
            if done.returncode != 0:
                raise BuildError(f"compiling the batch helper failed:\n{done.stderr.strip()}")
            fd, staged = tempfile.mkstemp(prefix=library.name + ".", suffix=".partial", dir=library.parent)
            os.close(fd)  # a name of its own: concurrent first runs on a fresh cache never share one
            shutil.copyfile(partial, staged)
            os.replace(staged, library)
    lib = ctypes.CDLL(str(library))
    f = lib.batch_exchange
    f.restype = ctypes.c_int
    pointers = ctypes.POINTER(ctypes.c_void_p)
    f.argtypes = [ctypes.c_int, pointers, pointers, pointers, pointers, ctypes.c_uint, ctypes.POINTER(ctypes.c_uint),
                  ctypes.c_size_t, ctypes.POINTER(ctypes.c_double), ctypes.c_double, ctypes.c_double,
                  ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_uint8), ctypes.POINTER(ctypes.c_int),
                  ctypes.POINTER(ctypes.c_int)]
    return f


def _check_lockstep(scenarios):
    first = scenarios[0]
    for s in scenarios[1:]:
        if s.step != first.step or s.stop_time != first.stop_time:
            raise ConfigurationError(f"{s.source}: a batch needs one step and stop_time for all runs; "
                                     f"{first.source} has {first.step}/{first.stop_time}, this {s.step}/{s.stop_time}")
    for s in scenarios:
        for t, _ in s.damping:
            if abs(t / s.step - round(t / s.step)) > 1e-9:
                raise ConfigurationError(f"{s.source}: [damping] time {t} is not on the sampling grid; "
                                         "allowed in a batch: multiples of step (run it alone instead)")


def _signal_powers(scenarios, kind, fmu_path) -> list[float | None]:
    """For runs whose SNR is taken against the noise-free signal: that signal's power, from one batch of
    the distinct noise-free scenarios (None for the others)."""
    import json

    wanted = [s.snr_db is not None and s.noise_snr_of == "signal" for s in scenarios]
    if not any(wanted):
        return [None] * len(scenarios)
    keys = [json.dumps(s.without_noise().to_dict(), sort_keys=True) if w else None for s, w in zip(scenarios, wanted)]
    quiet = {}  # each distinct noise-free scenario once
    for s, key in zip(scenarios, keys):
        if key is not None:
            quiet.setdefault(key, s.without_noise())
    powers = dict(zip(quiet, map(signal_power, run_batch(list(quiet.values()), kind, fmu_path))))
    return [powers[key] if key is not None else None for key in keys]


def run_batch(scenarios: list[Scenario], kind: str, fmu_path, progress=None) -> list[RunResult]:
    """Run every scenario with the same controller kind and settings, in lockstep (Co-Simulation)."""
    if not scenarios:
        return []
    _check_lockstep(scenarios)
    started = _time.perf_counter()
    n = len(scenarios)
    configs = [s.controller_config(kind) for s in scenarios]
    controller = BatchController(configs)
    h, n_steps = scenarios[0].step, scenarios[0].steps
    times = [k * h for k in range(n_steps + 1)]
    time_column = np.array(times)
    reference = np.empty((n_steps + 1, n))
    for i, s in enumerate(scenarios):
        reference[:, i] = reference_samples(s.reference, h, n_steps)
    powers = _signal_powers(scenarios, kind, fmu_path)
    sigmas = [noise_std(s, powers[i]) for i, s in enumerate(scenarios)]
    noise = np.zeros((n_steps + 1, n))  # on the measurement
    torque_noise = np.zeros((n_steps + 1, n))  # on the applied torque
    for i, s in enumerate(scenarios):
        if sigmas[i]:
            (noise if s.noise_where == "measurement" else torque_noise)[:, i] = noise_samples(s, sigmas[i])
    any_torque_noise = bool(torque_noise.any())
    zeta = np.array([s.initial_zeta() for s in scenarios])
    damping = {}  # step index -> [(run, zeta)]
    for i, s in enumerate(scenarios):
        for t, z in s.damping:
            damping.setdefault(int(round(t / h)), []).append((i, z))

    plants = []
    unpacked = check_fmu(fmu_path, "cs")  # read, checked and unpacked once; every instance loads the same library
    try:
        for s in scenarios:
            plant = PlantFMU(fmu_path, "cs", unpacked=unpacked)
            plants.append(plant)
            plant.initialize({**s.plant, **s.initial})
        exchange = _helper()
        fmu0 = plants[0]
        components = (ctypes.c_void_p * n)(*[p.fmu.component for p in plants])
        pointers = [(ctypes.c_void_p * n)(*[ctypes.cast(getattr(p.fmu.dll, name), ctypes.c_void_p).value
                                            for p in plants]) for name in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")]
        vr_tau = fmu0.vr["tau"]
        vr_states = (ctypes.c_uint * len(STATE_COLUMNS))(*[fmu0.vr[name] for name in STATE_COLUMNS])
        tau_in = np.zeros(n)
        states = np.array([p.states() for p in plants])  # (n, 4), updated in place by the helper
        omega = states[:, OMEGA_STATE]  # a view: theta_dot is the output omega
        status, stage = ctypes.c_int(), ctypes.c_int()
        columns = {name: np.empty((n_steps + 1, n)) for name in COLUMNS[1:] + ("tau_applied",)}
        state_log = np.empty((n_steps + 1, n, len(STATE_COLUMNS)))
        columns["reference"] = reference
        c_omega, c_measured, c_error, c_tau, c_tau_c, c_tau_n, c_zeta = (
            columns[name] for name in ("omega", "omega_measured", "error", "tau", "tau_c", "tau_n", "zeta"))
        alive = np.ones(n, dtype=bool)
        active = np.ones(n, dtype=np.uint8)
        diverged_at = [None] * n
        report_every = max(1, min(n_steps // 100, 100))
        double_p = ctypes.POINTER(ctypes.c_double)
        # The arrays below are updated in place, so their C pointers are made once, not per step.
        tau_in_p, states_p = tau_in.ctypes.data_as(double_p), states.ctypes.data_as(double_p)
        active_p = active.ctypes.data_as(ctypes.POINTER(ctypes.c_uint8))
        status_p, stage_p = ctypes.byref(status), ctypes.byref(stage)
        all_alive = True
        for k in range(n_steps + 1):
            t = times[k]
            for i, z in damping.get(k, ()):
                zeta[i] = z
                plants[i].set_tunable("zeta", z)
            measured = omega + noise[k]
            tau, tau_c, tau_n, error, _ = controller.step(reference[k], measured, h)
            c_omega[k], c_measured[k], c_error[k], c_tau[k], c_tau_c[k], c_tau_n[k], c_zeta[k] = (
                omega, measured, error, tau, tau_c, tau_n, zeta)
            if any_torque_noise:  # what the plant gets over the step
                tau = tau + torque_noise[k]
            columns["tau_applied"][k] = tau
            state_log[k] = states
            # |omega| <= bound is False for NaN too; one reduction each in the common case that all is well
            if not (all_alive and (np.abs(omega) <= OMEGA_BOUND).all() and np.isfinite(tau).all()):
                bad = alive & ~(np.isfinite(omega) & (np.abs(omega) <= OMEGA_BOUND) & np.isfinite(tau))
                for i in np.flatnonzero(bad):
                    diverged_at[i] = k
                    alive[i] = False
                all_alive = bool(alive.all())
                active[:] = alive
            if k == n_steps or not alive.any():
                break
            if all_alive:
                tau_in[:] = tau
            else:
                tau_in[:] = np.where(alive, tau, 0.0)
            failed = exchange(n, components, pointers[0], pointers[1], pointers[2], vr_tau, vr_states,
                              len(STATE_COLUMNS), tau_in_p, t, times[k + 1] - t, states_p, active_p, status_p, stage_p)
            if failed:
                raise FMIStatusError(f"{_STAGES[stage.value]} (batch run {failed - 1})", status.value, t)
            if progress is not None and k % report_every == 0:
                progress(k / n_steps)
        for p in plants:
            p.time = times[k]
    finally:
        for p in plants:
            p.close()
        shutil.rmtree(unpacked[1], ignore_errors=True)
    wall = _time.perf_counter() - started
    for j, name in enumerate(STATE_COLUMNS):
        columns[name] = state_log[:, :, j]
    results = []
    held = controller.theorem1_condition_held
    for i, s in enumerate(scenarios):
        last = diverged_at[i] if diverged_at[i] is not None else k
        names = result_columns(s)
        data = {"time": time_column[:last + 1], **{name: columns[name][:last + 1, i] for name in names[1:]}}
        result = RunResult(scenario=s, kind=kind, mode="cs", columns=names, _rows=None, data=data,
                           controller_settings=asdict(configs[i]), noise_std=sigmas[i],
                           noise_signal_power=powers[i], fmu_guid=plants[0].guid, wall_time=wall / n,
                           theorem1_condition_held=held[i], max_abs_tau_rate=float(controller.max_abs_tau_rate[i]))
        if diverged_at[i] is not None:
            result.diverged = True
            result.message = f"the run diverged at t = {times[diverged_at[i]]:.6g} s (bound |omega| <= {OMEGA_BOUND:g})"
        else:
            result.complete = True
        results.append(result)
    return results
