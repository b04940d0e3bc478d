"""Faults during a run: signals, failing FMI calls; and determinism between runs and between ME and CS."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from cosim.cli import main

ROOT = Path(__file__).resolve().parent.parent
LONG = """
[simulation]
stop_time = 400.0
step = 0.001
[reference]
steps = [[0.0, 1.0], [1.0, 2.0]]
"""


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 130)])
def test_signals_write_the_rows_so_far_atomically(fmu_path, tmp_path, signum, status):
    path = tmp_path / "long.toml"
    path.write_text(LONG)
    out = tmp_path / "run.csv"
    out.write_text("an older result\n")
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "simulate", "--scenario", str(path), "--controller",
                             "pid-fnn", "--out", str(out), "--fmu", str(fmu_path)], cwd=ROOT, stderr=subprocess.PIPE,
                            text=True)
    time.sleep(2.5)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err
    assert "Traceback" not in err and "marked incomplete" in err
    frame = pd.read_csv(out)  # a whole CSV: the older file was replaced in one rename
    assert 100 < len(frame) < 400001 and frame["time"].is_monotonic_increasing
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["interrupted"] and not meta["complete"] and meta["rows"] == len(frame)


def test_a_failing_fmi_call_is_named_and_the_rows_kept(fmu_path, tmp_path, capsys):
    path = tmp_path / "fail.toml"
    # The FMU refuses a doStep that would need more than 1e6 internal steps.
    path.write_text(LONG.replace("stop_time = 400.0", "stop_time = 1.0") + "[plant]\nsolver_step = 1e-10\n")
    out = tmp_path / "fail.csv"
    assert main(["simulate", "--scenario", str(path), "--controller", "pid", "--out", str(out),
                 "--fmu", str(fmu_path)]) == 1
    err = capsys.readouterr().err
    assert "fmi2DoStep returned fmi2Error at t = 0 s" in err
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["failed"] and not meta["complete"] and "fmi2DoStep" in meta["message"]
    assert len(pd.read_csv(out)) == 1


@pytest.mark.parametrize("scenario", ["damping-steps", "noisy"])
def test_model_exchange_and_co_simulation_write_the_same_bytes(fmu_path, tmp_path, scenario):
    """Both integrate with RK4 at 1 ms in the same order of operations: the CSVs are identical."""
    outs = {}
    for mode in ("me", "cs"):
        outs[mode] = tmp_path / f"{mode}.csv"
        assert main(["simulate", "--scenario", scenario, "--controller", "pid-fnn", "--mode", mode,
                     "--out", str(outs[mode]), "--fmu", str(fmu_path)]) == 0
    assert outs["me"].read_bytes() == outs["cs"].read_bytes()
