"""`spherebot bench`: where a paper run's time goes, measured side by side in one process.

Rows, all on the nominal scenario with PID + FNN (15,001 sampling instants):
(a) the ME master (RK4 in Python over the FMU's derivatives), (b) the CS master (the
FMU's doStep), (c) the controller step alone, (d) an in-process loop over the CasADi
ODE Function (no FMU), (e) a compiled lower bound: plant and controller generated to C
by CasADi and looped in C, (f) the plain NumPy loop of cosim/numpy_baseline.py; then
(g) a batch of 128 runs stepped in lockstep, per run; then whole processes:
`spherebot simulate` and the NumPy script, the start-up of `spherebot simulate` (a
one-step scenario), the hand-written FMPy loop (cosim/apps/fmpy_loop.py), a sweep of 128
noisy cases on a LocalCluster against one batch of the same cases, and with --sweep-cases N
a sweep of N cases with its wall time and peak memory.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["run_benchmark"]

NUMPY_LOOP = ["-m", "cosim.apps.numpy_baseline"]  # run as its own process, from any installation
FMPY_LOOP = ["-m", "cosim.apps.fmpy_loop"]  # the hand-written FMPy loop around our FMU, likewise
SWEEP_STUDY = """[study]
scenario = "noisy"
controller = "pid-fnn"
[random]
draws = {draws}
seed = 1
"noise.seed" = {{ integers = [0, 1000000] }}
"""


def _sweep_process(draws: int, fmu_path, workers: int = 2) -> tuple[float, float]:
    """Wall time [s] and peak memory [MiB, summed over the sweep's processes] of `spherebot sweep`."""
    import threading

    import psutil

    with tempfile.TemporaryDirectory() as d:
        study = Path(d) / "study.toml"
        study.write_text(SWEEP_STUDY.format(draws=draws))
        cmd = [sys.executable, "-m", "cosim.cli", "sweep", str(study), "--out", str(Path(d) / "out"), "--workers",
               str(workers), "--fmu", str(fmu_path)]
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        peak = [0.0]

        def sample():
            root = psutil.Process(proc.pid)
            while proc.poll() is None:
                try:
                    tree = [root, *root.children(recursive=True)]
                    peak[0] = max(peak[0], sum(p.memory_info().rss for p in tree if p.is_running()))
                except psutil.Error:
                    pass
                time.sleep(0.2)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        _, err = proc.communicate()
        wall = time.perf_counter() - start
        sampler.join()
        if proc.returncode != 0:
            raise RuntimeError(f"the sweep failed: {err.strip().splitlines()[-1:]}")
    return wall, peak[0] / 2**20


def _best(fn, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - start)
    return min(times), value


def _controller_alone(steps):
    from controller import make_controller
    from cosim.scenario import load_scenario

    def go():
        ctrl = make_controller(load_scenario("nominal").controller_config("pid-fnn"))
        omega = 0.0
        step = ctrl.step
        for k in range(steps):
            tau = step(1.0 if k < 5000 else 2.0, omega, 1e-3)[0]
            omega += 1e-3 * (tau - 0.2 * omega) / 0.3  # a first-order stand-in for the plant
        return omega

    return go


def _numpy_controller_alone(steps):
    """The same controller on NumPy arrays (the batch controller with one run): what plain floats save."""
    import numpy as np

    from controller.batch import BatchController
    from cosim.scenario import load_scenario

    def go():
        ctrl = BatchController([load_scenario("nominal").controller_config("pid-fnn")])
        omega = np.zeros(1)
        one, two = np.ones(1), np.full(1, 2.0)
        for k in range(steps):
            tau = ctrl.step(one if k < 5000 else two, omega, 1e-3)[0]
            omega = omega + 1e-3 * (tau - 0.2 * omega) / 0.3
        return float(omega[0])

    return go


def _casadi_loop(steps):
    import casadi as ca

    from controller import make_controller
    from plant_model import RobotParameters, equations
    from cosim.master import schedule_value
    from cosim.scenario import load_scenario

    scenario = load_scenario("nominal")
    h = scenario.step
    eom = equations()
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u")
    pv = RobotParameters(**scenario.plant).as_vector()

    def f(z):
        return eom.ode(z, u, pv)

    k1 = f(x); k2 = f(x + h / 2 * k1); k3 = f(x + h / 2 * k2); k4 = f(x + h * k3)
    rk4 = ca.Function("rk4", [x, u], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])

    def go():
        ctrl = make_controller(scenario.controller_config("pid-fnn"))
        state = ca.DM.zeros(4)
        for k in range(steps):
            tau = ctrl.step(schedule_value(scenario.reference, k * h, 1.0), float(state[2]), h)[0]
            state = rk4(state, tau)
        return float(state[2])

    return go


def _closed_loop_function(h):
    """The paper's PID + FNN and the plant's RK4 step as one CasADi SX Function (z, omega_d) -> z'."""
    import casadi as ca

    from plant_model import RobotParameters, equations
    from controller.fnn import SIGMA_CEILING
    from cosim.scenario import load_scenario

    scenario = load_scenario("nominal")
    cfg = scenario.controller_config("pid-fnn")
    pv = RobotParameters(**scenario.plant).as_vector()
    eom = equations()
    z = ca.SX.sym("z", 4 + 12 + 9 + 4)
    omega_d = ca.SX.sym("omega_d")
    x, ca_, sa, cb, sb, f = z[0:4], z[4:7], z[7:10], z[10:13], z[13:16], z[16:25]
    e_prev, ed_prev, integral, k = z[25], z[26], z[27], z[28]
    e = omega_d - x[2]
    ed = ca.if_else(k > 0, (e - e_prev) / h, 0)
    edd = ca.if_else(k > 0, (ed - ed_prev) / h, 0)

    def normalized(v, c, s):
        ex = ((v - c) / s) ** 2
        w = ca.exp(ca.mmin(ex) - ex)
        return w / ca.sum1(w)

    a, b = normalized(e, ca_, sa), normalized(ed, cb, sb)
    W = ca.vec(ca.mtimes(b, a.T))  # index i*J + j: column-major of b a'
    tau_n = ca.dot(W, f)
    u = cfg.k_p * e + cfg.k_d * ed
    integral_next = integral + u * h
    tau_c = cfg.pi_proportional * u + cfg.pi_integral * integral_next
    tau = tau_c - tau_n
    gain = cfg.learning_rate * tau_c / (ca.fabs(tau_c) + cfg.delta)
    f_next = f - h * gain / (ca.sumsqr(a) * ca.sumsqr(b)) * W

    def sets(v, v_dot, c, s):
        d = v - c
        ss = ca.fmax(ca.sumsqr(d), cfg.sigma_floor**2)
        return c + h * (v_dot + d * gain), ca.fmin(ca.fmax(s - h * (s + s**3 / ss) * gain, cfg.sigma_floor),
                                                   SIGMA_CEILING)

    ca_n, sa_n = sets(e, ed, ca_, sa)
    cb_n, sb_n = sets(ed, edd, cb, sb)

    def ode(xx):
        return eom.ode(xx, tau, pv)

    k1 = ode(x); k2 = ode(x + h / 2 * k1); k3 = ode(x + h / 2 * k2); k4 = ode(x + h * k3)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    z_next = ca.vertcat(x_next, ca_n, sa_n, cb_n, sb_n, f_next, e, ed, integral_next, k + 1)
    from controller import FuzzyNeuralNetwork

    fnn = FuzzyNeuralNetwork.from_config(cfg)
    z0 = [0.0] * 4 + fnn.centres_a + fnn.widths_a + fnn.centres_b + fnn.widths_b + [0.0] * 9 + [0.0] * 4
    return ca.Function("closed_loop", [z, omega_d], [z_next]), z0


_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "closed_loop.h"
int main(int argc, char **argv) {
    long steps = atol(argv[1]), k;
    double z[NZ] = {Z0}, z_next[NZ], omega_d;
    const casadi_real *arg[closed_loop_SZ_ARG];
    casadi_real *res[closed_loop_SZ_RES];
    casadi_int iw[closed_loop_SZ_IW + 1];
    casadi_real w[closed_loop_SZ_W + 1];
    struct timespec t0, t1;
    int i;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < steps; k++) {
        double t = k * H;
        omega_d = t >= 10.0 - 1e-12 ? 1.5 : (t >= 5.0 - 1e-12 ? 2.0 : 1.0);
        arg[0] = z; arg[1] = &omega_d; res[0] = z_next;
        closed_loop(arg, res, iw, w, 0);
        for (i = 0; i < NZ; i++) z[i] = z_next[i];
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%.17g %.17g\n", (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec), z[2]);
    return 0;
}
"""


def _compiled_lower_bound(steps):
    import casadi as ca

    h = 1e-3
    function, z0 = _closed_loop_function(h)
    tmp = Path(tempfile.mkdtemp(prefix="spherebot-bench-"))
    cwd = os.getcwd()
    try:
        os.chdir(tmp)
        gen = ca.CodeGenerator("closed_loop.c", {"with_header": True})
        gen.add(function)
        gen.generate()
    finally:
        os.chdir(cwd)
    driver = _DRIVER.replace("NZ", str(len(z0))).replace("{Z0}", "{" + ", ".join(repr(v) for v in z0) + "}")
    driver = driver.replace("* H", f"* {h!r}")
    (tmp / "main.c").write_text(driver)
    compiler = os.environ.get("CC") or shutil.which("cc") or "gcc"
    subprocess.run([compiler, "-O2", "-o", str(tmp / "loop"), str(tmp / "main.c"), str(tmp / "closed_loop.c"), "-lm"],
                   check=True, capture_output=True)

    def go():
        out = subprocess.run([str(tmp / "loop"), str(steps)], check=True, capture_output=True, text=True).stdout
        seconds, omega = map(float, out.split())
        return seconds, omega

    return go, tmp


def _process(cmd, repeats, env=None):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, env=env)
        times.append(time.perf_counter() - start)
    return min(times)


def run_benchmark(fmu_path, repeats: int = 3, stream=sys.stdout, sweep_cases: int = 0) -> dict:
    """Measure every row, print the table with ratios, and return the numbers (seconds and us/step)."""
    from cosim.master import run
    from cosim.scenario import load_scenario

    scenario = load_scenario("nominal")
    steps = scenario.steps + 1
    rows = {}
    t, me = _best(lambda: run(scenario, "pid-fnn", fmu_path, "me"), repeats)
    rows["(a) ME master, RK4 over the FMU"] = t / steps
    t, cs = _best(lambda: run(scenario, "pid-fnn", fmu_path, "cs"), repeats)
    rows["(b) CS master, fmi2DoStep"] = t / steps
    run(scenario, "pid-fnn", fmu_path, "cs", compiled_controller=True)  # built once, outside the timing
    t, _ = _best(lambda: run(scenario, "pid-fnn", fmu_path, "cs", compiled_controller=True), repeats)
    rows["(b2) CS master with the compiled controller (--compiled-controller)"] = t / steps
    from fmu import build_fmu
    from fmu.controller_model import controller_model

    controller_fmu = build_fmu(model=controller_model())  # built once, outside the timing
    t, _ = _best(lambda: run(scenario, "pid-fnn", fmu_path, "cs", controller_fmu=controller_fmu), repeats)
    rows["(b3) CS master with the controller FMU (--controller-fmu)"] = t / steps
    t, _ = _best(_controller_alone(steps), repeats)
    rows["(c) controller step alone"] = t / steps
    t, _ = _best(_numpy_controller_alone(steps), 1)
    rows["(c2) the same controller on NumPy arrays"] = t / steps
    t, casadi_omega = _best(_casadi_loop(steps), 1)
    rows["(d) loop over the CasADi ODE Function"] = t / steps
    go, tmp = _compiled_lower_bound(steps)
    try:
        best = min(go() for _ in range(repeats))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    rows["(e) compiled lower bound (CasADi C, looped in C)"] = best[0] / steps
    import dataclasses

    from cosim.batch import run_batch

    batch_size = 128
    batch = [dataclasses.replace(scenario, controller={"learning_rate": 50.0 + i}) for i in range(batch_size)]
    t, _ = _best(lambda: run_batch(batch, "pid-fnn", fmu_path), repeats)
    rows[f"(g) batch of {batch_size} runs in lockstep (CS), per run"] = t / steps / batch_size
    numpy_process = _process([sys.executable, *NUMPY_LOOP], repeats)
    numpy_loop_time = min(float(subprocess.run([sys.executable, *NUMPY_LOOP], capture_output=True, text=True,
                                               check=True).stdout.split(",")[-1].split()[0]) for _ in range(repeats))
    fmpy_process = _process([sys.executable, *FMPY_LOOP, str(fmu_path)], repeats)
    # the sweep against one batch of the same 128 noisy cases in this process
    from cosim.apps.sweep import case_scenario, load_study

    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "study.toml").write_text(SWEEP_STUDY.format(draws=128))
        study = load_study(Path(d) / "study.toml")
        noisy = [case_scenario(study, c) for c in study.cases]
    one_batch, _ = _best(lambda: run_batch(noisy, "pid-fnn", fmu_path), 1)
    try:  # the sweep rows need the 'sweep' extra (Dask, and psutil with it)
        import distributed  # noqa: F401
        import psutil  # noqa: F401

        sweep_128, sweep_128_memory = _sweep_process(128, fmu_path)
        big = _sweep_process(sweep_cases, fmu_path) if sweep_cases else None
    except ImportError:
        sweep_128 = sweep_128_memory = big = None
    rows["(f) plain NumPy loop"] = numpy_loop_time / steps

    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "run.csv"
        simulate = [sys.executable, "-m", "cosim.cli", "simulate", "--scenario", "nominal", "--controller", "pid-fnn",
                    "--out", str(out), "--fmu", str(fmu_path)]
        simulate_process = _process(simulate, repeats, env)
        compiled_process = _process(simulate + ["--compiled-controller"], repeats, env)
        fmu_controller_process = _process(simulate + ["--controller-fmu", str(controller_fmu)], repeats, env)
        one_step = Path(d) / "one.toml"
        one_step.write_text("[simulation]\nstop_time = 0.001\nstep = 0.001\n[reference]\nsteps = [[0.0, 1.0]]\n")
        startup = _process([sys.executable, "-m", "cosim.cli", "simulate", "--scenario", str(one_step), "--controller",
                            "pid-fnn", "--out", str(out), "--fmu", str(fmu_path)], repeats, env)
    numpy_us = rows["(f) plain NumPy loop"]
    print(f"spherebot bench: nominal scenario, PID + FNN, {steps} sampling instants; best of {repeats}", file=stream)
    print("", file=stream)
    print("| what | us per step | vs NumPy loop (f) |", file=stream)
    print("| --- | --- | --- |", file=stream)
    for name, seconds in rows.items():
        print(f"| {name} | {seconds * 1e6:.2f} | {seconds / numpy_us:.3f} |", file=stream)
    faster = min(rows["(a) ME master, RK4 over the FMU"], rows["(b) CS master, fmi2DoStep"])
    overhead = faster - rows["(e) compiled lower bound (CasADi C, looped in C)"]
    print("", file=stream)
    print("| whole process | seconds | ratio |", file=stream)
    print("| --- | --- | --- |", file=stream)
    print(f"| `spherebot simulate --scenario nominal --controller pid-fnn` | {simulate_process:.3f} | "
          f"{simulate_process / numpy_process:.3f} of the NumPy process |", file=stream)
    print(f"| the same with `--compiled-controller` | {compiled_process:.3f} | {compiled_process / numpy_process:.3f} "
          f"of the NumPy process, {compiled_process / fmpy_process:.3f} of the FMPy loop |", file=stream)
    print(f"| the same with `--controller-fmu FNNController.fmu` | {fmu_controller_process:.3f} | "
          f"{fmu_controller_process / numpy_process:.3f} of the NumPy process, "
          f"{fmu_controller_process / fmpy_process:.3f} of the FMPy loop |", file=stream)
    print(f"| `python -m cosim.apps.numpy_baseline` | {numpy_process:.3f} | 1 |", file=stream)
    print(f"| start-up of `spherebot simulate` (one-step scenario) | {startup:.3f} | "
          f"{startup / simulate_process:.3f} of a paper run |", file=stream)
    print(f"| `python -m cosim.apps.fmpy_loop` (hand-written FMPy loop, NumPy controller) | {fmpy_process:.3f} | "
          f"simulate is {simulate_process / fmpy_process:.3f} of it |", file=stream)
    if sweep_128 is None:
        print("| `spherebot sweep` rows | - | need the 'sweep' extra: pip install 'spherebot-cosim[sweep]' |",
              file=stream)
    else:
        print(f"| `spherebot sweep` of 128 noisy PID + FNN cases, LocalCluster with 2 workers | {sweep_128:.3f} | "
              f"{sweep_128 / one_batch:.3f} of one run_batch of the same 128 ({one_batch:.3f} s); peak "
              f"{sweep_128_memory:.0f} MiB |", file=stream)
    if big:
        print(f"| `spherebot sweep` of {sweep_cases} noisy PID + FNN cases, 2 workers | {big[0]:.1f} | peak memory "
              f"{big[1]:.0f} MiB (all processes) |", file=stream)
    single = rows["(b) CS master, fmi2DoStep"]
    batched = rows[f"(g) batch of {batch_size} runs in lockstep (CS), per run"]
    print("", file=stream)
    print(f"batch throughput: {single / batched:.2f} x the single-run throughput on one core", file=stream)
    print(f"master + controller overhead in the faster master: {overhead * 1e6:.2f} us per step "
          f"(faster master minus the compiled closed loop)", file=stream)
    print(f"final omega: ME {me.rows[-1][2]:.12f}, CS {cs.rows[-1][2]:.12f}, CasADi loop {casadi_omega:.12f}, "
          f"compiled {best[1]:.12f} rad/s", file=stream)
    return {"per_step": rows, "batch_speedup": single / batched, "simulate_process": simulate_process,
            "numpy_process": numpy_process, "fmpy_process": fmpy_process, "sweep_128": sweep_128,
            "compiled_process": compiled_process,
            "one_batch_128": one_batch, "sweep_big": big,
            "startup": startup, "overhead": overhead, "final_omega": (me.rows[-1][2], cs.rows[-1][2], casadi_omega,
                                                                      best[1])}
