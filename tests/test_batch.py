"""Batches: N runs in lockstep equal the same runs made one at a time."""

import dataclasses

import numpy as np
import pytest

from controller import ControllerConfig, make_controller
from controller.batch import BatchController
from cosim.batch import run_batch
from cosim.errors import ConfigurationError
from cosim.master import COLUMNS, run
from cosim.scenario import load_scenario


@pytest.mark.parametrize("kind", ["pd", "pd-fnn", "pid", "pid-fnn"])
def test_batch_controller_equals_scalar_controllers(kind):
    configs = [ControllerConfig(kind=kind, learning_rate=20.0 + 10 * i, k_d=0.05 + 0.01 * i,
                                derivative_time_constant=0.002 * i) for i in range(4)]
    batch = BatchController(configs)
    singles = [make_controller(c) for c in configs]
    omega = np.linspace(0.0, 0.3, 4)
    for k in range(2000):
        reference = np.full(4, 1.0 if k < 1000 else 2.0)
        out = batch.step(reference, omega, 1e-3)
        for i, ctrl in enumerate(singles):
            expected = ctrl.step(reference[i], omega[i], 1e-3)
            np.testing.assert_allclose([o[i] for o in out], list(expected), rtol=1e-12, atol=1e-12)
        omega = omega + 1e-3 * (out[0] - 0.2 * omega) / 0.3


def test_batch_runs_equal_single_runs(fmu_path):
    """Within 1e-12 where the learning converges; 1e-5 where it chatters (alpha = 300).

    NumPy's exp rounds differently from libm's in the last bit for a few % of arguments;
    a chattering network amplifies that over 15,000 steps.
    """
    base = load_scenario("damping-steps")
    scenarios = [dataclasses.replace(base, controller={"learning_rate": rate}) for rate in (30.0, 100.0, 300.0)]
    scenarios.append(dataclasses.replace(load_scenario("nominal")))
    tolerances = (1e-12, 1e-12, 1e-5, 1e-12)
    batch = run_batch(scenarios, "pid-fnn", fmu_path)
    for scenario, result, tolerance in zip(scenarios, batch, tolerances):
        single = run(scenario, "pid-fnn", fmu_path, "cs")
        assert result.complete and len(result.rows) == len(single.rows)
        for name in COLUMNS:
            np.testing.assert_allclose(result.array(name), single.array(name), rtol=tolerance, atol=tolerance,
                                       err_msg=name)
        assert result.theorem1_condition_held == single.theorem1_condition_held
        assert result.max_abs_tau_rate == pytest.approx(single.max_abs_tau_rate, rel=1e-12)


def test_noisy_runs_are_chaotic_so_batch_agrees_statistically(fmu_path):
    """A 1e-15 change of the noise moves a noisy PID + FNN trajectory by ~1e-2: compare statistics, not samples."""
    base = load_scenario("noisy")
    scenarios = [dataclasses.replace(base, seed=s) for s in range(3)]
    batch = run_batch(scenarios, "pid-fnn", fmu_path)
    for scenario, result in zip(scenarios, batch):
        single = run(scenario, "pid-fnn", fmu_path, "cs")
        np.testing.assert_array_equal(result.array("omega_measured")[:50], single.array("omega_measured")[:50])
        assert np.mean(np.abs(result.array("error"))) == pytest.approx(np.mean(np.abs(single.array("error"))), rel=0.1)


def test_a_diverging_run_does_not_stop_the_others(fmu_path):
    base = load_scenario("nominal")
    scenarios = [base, dataclasses.replace(base, controller={"k_d": 0.5})]
    good, bad = run_batch(scenarios, "pd", fmu_path)
    assert good.complete and len(good.rows) == base.steps + 1
    assert bad.diverged and not bad.complete and len(bad.rows) < 100


def test_batch_constraints_are_explained(fmu_path, tmp_path):
    base = load_scenario("nominal")
    with pytest.raises(ConfigurationError, match="one step and stop_time"):
        run_batch([base, dataclasses.replace(base, step=0.002)], "pid", fmu_path)
    off_grid = dataclasses.replace(base, damping=((5.0005, 0.5),))
    with pytest.raises(ConfigurationError, match="not on the sampling grid"):
        run_batch([off_grid], "pid", fmu_path)
    with pytest.raises(ValueError, match="one n_error_sets"):
        BatchController([ControllerConfig(), ControllerConfig(n_error_sets=5)])


def test_simulate_over_seeds_in_one_call(fmu_path, tmp_path, capsys):
    from cosim.cli import main

    out = tmp_path / "noisy.csv"
    assert main(["simulate", "--scenario", "noisy", "--controller", "pid", "--out", str(out), "--fmu", str(fmu_path),
                 "--seeds", "3,7-8"]) == 0
    for seed in (3, 7, 8):
        meta = __import__("json").loads((tmp_path / f"noisy_seed{seed}.json").read_text())
        assert meta["scenario"]["seed"] == seed and meta["complete"]
    single = run(dataclasses.replace(load_scenario("noisy"), seed=7), "pid", fmu_path, "cs")
    batch = __import__("pandas").read_csv(tmp_path / "noisy_seed7.csv")
    np.testing.assert_allclose(batch["omega"], single.array("omega"), rtol=1e-12, atol=1e-12)  # PID: no exp
    assert main(["simulate", "--scenario", "noisy", "--controller", "pid", "--out", str(out), "--fmu", str(fmu_path),
                 "--seeds", "1,1"]) == 2
    assert "distinct integers" in capsys.readouterr().err


def test_concurrent_first_runs_build_the_helper_safely(fmu_path, tmp_path):
    """Two processes on a fresh cache compile the batch helper at once: each stages it under a name of its own."""
    import os
    import subprocess
    import sys

    code = ("import dataclasses, sys\nfrom cosim.batch import run_batch\nfrom cosim.scenario import load_scenario\n"
            "s = dataclasses.replace(load_scenario('nominal'), stop_time=0.01)\n"
            "r = run_batch([s, s], 'pid', sys.argv[1])\nprint(all(x.complete for x in r))\n")
    env = dict(os.environ, SPHEREBOT_CACHE_DIR=str(tmp_path / "fresh"))
    procs = [subprocess.Popen([sys.executable, "-c", code, str(fmu_path)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outputs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outputs
    assert all(out.strip() == "True" for out, _ in outputs)
    assert not list((tmp_path / "fresh").glob("*.partial"))
