"""The closed loop in a foreign master: `spherebot export-system` writes both FMUs, an OSP system structure
and a libcosim scenario; libcosim runs it, and its omega equals our master's under the same coupling."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from cosim.apps.export_system import SCENARIO_FILE, SYSTEM_FILE, run_in_libcosim
from cosim.cli import main
from cosim.master import run
from cosim.scenario import load_scenario


@pytest.mark.parametrize("scenario, kind", [("nominal", "pid-fnn"), ("damping-steps", "pid-fnn"),
                                            ("damping-steps", "pd")])
def test_libcosim_runs_the_exported_loop_as_our_master_with_delayed_coupling(fmu_path, tmp_path, scenario, kind):
    out = tmp_path / "system"
    assert main(["export-system", "--scenario", scenario, "--controller", kind, "--out", str(out),
                 "--fmu", str(fmu_path)]) == 0
    s = load_scenario(scenario)
    times, omega = run_in_libcosim(out, s.step, s.stop_time)
    ours = run(s, kind, fmu_path, "cs", coupling="delayed")
    assert np.allclose(times, ours.array("time")[1:], rtol=0, atol=1e-12)
    worst = np.max(np.abs(np.array(omega) - ours.array("omega")[1:]))
    assert worst <= 1e-9, worst  # measured: about 3e-12
    immediate = run(s, kind, fmu_path, "cs")  # not the loop libcosim runs: the comparison can fail
    assert np.max(np.abs(np.array(omega) - immediate.array("omega")[1:])) > 1e-6


def test_the_export_names_its_parts(fmu_path, tmp_path, capsys):
    out = tmp_path / "system"
    assert main(["export-system", "--scenario", "damping-steps", "--controller", "pid", "--out", str(out),
                 "--fmu", str(fmu_path)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(["FNNController.fmu", "OspSystemStructure.xml",
                                                            "SphericalRobot.fmu", SCENARIO_FILE])
    root = ET.parse(out / SYSTEM_FILE).getroot()
    ns = {"osp": root.tag.split("}")[0].strip("{")}
    values = {v.get("variable"): float(v.find("osp:Real", ns).get("value"))
              for v in root.iterfind(".//osp:Simulator[@name='controller']//osp:InitialValue", ns)}
    assert values["uses_fnn"] == 0.0 and values["uses_integral"] == 1.0 and values["reference"] == 1.0
    capsys.readouterr()
    refused = tmp_path / "noisy"
    assert main(["export-system", "--scenario", "noisy", "--controller", "pid", "--out", str(refused),
                 "--fmu", str(fmu_path)]) == 2
    err = capsys.readouterr().err
    assert "[noise]" in err and len(err.strip().splitlines()) == 1 and not refused.exists()
    assert main(["export-system", "--scenario", "nominal", "--controller", "pid", "--out", str(refused),
                 "--fmu", str(fmu_path), "--controller-fmu", str(fmu_path)]) == 2
    assert "not FNNController" in capsys.readouterr().err and not refused.exists()
