"""`spherebot reproduce`: the paper's eight runs; the acceptance items measured from the CSVs."""

import math

import numpy as np
import pandas as pd
import pytest

from cosim.cli import main
from cosim.metrics import run_metrics
from cosim.apps.reproduce import PAPER_RUNS


@pytest.fixture(scope="module")
def reproduced(fmu_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    assert main(["reproduce", "--out", str(out), "--fmu", str(fmu_path)]) == 0
    return out


def metrics_of(out, scenario, kind):
    frame = pd.read_csv(out / f"{scenario}_{kind}.csv")
    return run_metrics(frame["time"].to_numpy(), frame["reference"].to_numpy(), frame["omega"].to_numpy())


def test_all_outputs_are_written(reproduced):
    for scenario, kind in PAPER_RUNS:
        assert (reproduced / f"{scenario}_{kind}.csv").is_file()
        assert (reproduced / f"{scenario}_{kind}.json").is_file()
    assert len(pd.read_csv(reproduced / "metrics.csv")) == 3 * len(PAPER_RUNS)
    for figure in ("nominal_pd_response.png", "nominal_pid_zoom.png", "noisy_pid_zoom.png",
                   "damping-steps_pid_zoom.png", "damping-steps_control.png"):
        assert (reproduced / figure).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (reproduced / "report.md").read_text()
    assert "| claim | measured | reproduced |" in report and "claims reproduced" in report


def test_nominal_pd_steady_state_error_is_zeta_omega_over_kp_plus_zeta(reproduced):
    for m, omega_d in zip(metrics_of(reproduced, "nominal", "pd"), (1.0, 2.0, 1.5)):
        assert m["steady_state_error"] == pytest.approx(0.2 * omega_d / (1.0 + 0.2), rel=0.02)


def test_nominal_pd_fnn_removes_the_steady_state_error(reproduced):
    assert all(abs(m["steady_state_error"]) < 0.005 for m in metrics_of(reproduced, "nominal", "pd-fnn"))


def test_nominal_pid_fnn_settles_faster_without_more_overshoot(reproduced):
    pid, fnn = metrics_of(reproduced, "nominal", "pid"), metrics_of(reproduced, "nominal", "pid-fnn")
    for a, b in zip(fnn, pid):
        assert a["settling_time"] < b["settling_time"]
        assert a["overshoot"] <= b["overshoot"]


def test_damping_steps_pid_fnn_settles_within_a_second_and_takes_over(reproduced):
    pid, fnn = metrics_of(reproduced, "damping-steps", "pid"), metrics_of(reproduced, "damping-steps", "pid-fnn")
    for a, b in zip(fnn[1:], pid[1:]):  # the segments after the damping changes at 5 and 10 s
        assert a["settling_time"] < 1.0 and a["settling_time"] < b["settling_time"]
    frame = pd.read_csv(reproduced / "damping-steps_pid-fnn.csv")
    for end in (5.0, 10.0, 15.0):
        window = (frame["time"] > end - 1.0) & (frame["time"] < end)
        rms_c = np.sqrt(np.mean(frame["tau_c"][window] ** 2))
        rms_n = np.sqrt(np.mean(frame["tau_n"][window] ** 2))
        assert rms_c < 0.05 * rms_n


@pytest.mark.xfail(strict=True, reason=(
    "finding: at SNR 20 dB (noise sigma 0.155 rad/s on the reference's power) the paper's unfiltered "
    "backward-difference derivative turns the noise into torque spikes of several N.m; neither PID nor "
    "PID + FNN keeps the true omega within the 2 % band, and the FNN's fast learning makes it worse"))
def test_noisy_pid_fnn_settles_no_later_than_pid(reproduced):
    pid, fnn = metrics_of(reproduced, "noisy", "pid"), metrics_of(reproduced, "noisy", "pid-fnn")
    for a, b in zip(fnn, pid):
        assert not math.isnan(a["settling_time"])
        assert math.isnan(b["settling_time"]) or a["settling_time"] <= b["settling_time"]


def test_report_states_each_verdict(reproduced):
    report = (reproduced / "report.md").read_text()
    noisy_line = next(line for line in report.splitlines() if line.startswith("| Noise"))
    assert noisy_line.endswith("| **no** |")
    assert "Not reproduced:" in report
