"""The controller step as one CasADi expression (controller/symbolic.py): equal to the readable Python
controller step by step, evaluated by CasADi and as generated C compiled by gcc. The groundwork of the
controller FMU (issue 16) and of a compiled batch step."""

import ctypes
import shutil
import subprocess

import numpy as np
import pytest

from controller import make_controller
from controller.symbolic import (SETTING_NAMES, flags_of, initial_state, settings_vector, state_layout,
                                 step_function)
from tests.helpers import CONTROLLER_CASES as CASES
from tests.helpers import closed_loop_inputs


@pytest.mark.parametrize("scenario, kind, settings", CASES)
def test_symbolic_step_equals_the_python_controller(fmu_path, scenario, kind, settings):
    config, reference, measured = closed_loop_inputs(fmu_path, scenario, kind, settings)
    python = make_controller(config)
    step = step_function(config.n_error_sets, config.n_error_rate_sets)
    z, p = np.array(initial_state(config)), np.array(settings_vector(config))
    worst = 0.0
    for r, m in zip(reference, measured):
        expected = python.step(r, m, 1e-3)
        out = step(z, r, m, 1e-3, p)
        z = np.array(out[0]).ravel()
        got = [float(v) for v in out[1:]]
        worst = max(worst, max(abs(a - b) for a, b in zip(expected, got)))
    assert worst <= 1e-12
    layout = state_layout(config.n_error_sets, config.n_error_rate_sets)
    if python.fnn is not None:  # the learned parameters too
        np.testing.assert_allclose(z[layout["f"]], python.fnn.consequents, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(z[layout["sigma_a"]], python.fnn.widths_a, rtol=1e-12, atol=1e-12)
    assert z[layout["max_abs_tau_rate"]][0] == pytest.approx(python.max_abs_tau_rate, rel=1e-12)


@pytest.mark.parametrize("scenario, kind, settings", CASES)
def test_a_step_specialized_to_its_choices_computes_the_generic_steps_numbers(fmu_path, scenario, kind, settings):
    """With the kind and laws fixed (what the compiled controller and the batch run), the branches not taken are
    not built: fewer operations, and the same doubles as the generic step, every output and memory entry, every
    step of a real loop."""
    config, reference, measured = closed_loop_inputs(fmu_path, scenario, kind, settings)
    generic = step_function(config.n_error_sets, config.n_error_rate_sets)
    special = step_function(config.n_error_sets, config.n_error_rate_sets, flags=flags_of(config))
    assert special.n_instructions() < generic.n_instructions()
    z_generic = z_special = np.array(initial_state(config))
    p = np.array(settings_vector(config))
    for r, m in zip(reference, measured):
        a, b = generic(z_generic, r, m, 1e-3, p), special(z_special, r, m, 1e-3, p)
        z_generic, z_special = np.array(a[0]).ravel(), np.array(b[0]).ravel()
        assert np.array_equal(z_generic, z_special, equal_nan=True)
        assert [float(v) for v in a[1:]] == [float(v) for v in b[1:]]


def test_generated_c_equals_the_python_controller(fmu_path, tmp_path):
    """CasADi's C for the step, compiled with gcc and called through its ABI, gives the same numbers."""
    import casadi as ca

    config, reference, measured = closed_loop_inputs(fmu_path, "damping-steps", "pid-fnn", {}, seconds=15.0)
    step = step_function(3, 3)
    generator = ca.CodeGenerator("controller_step.c", {"with_header": False})
    generator.add(step)
    source = tmp_path / "controller_step.c"
    source.write_text(generator.dump())
    library = tmp_path / "controller_step.so"
    compiler = shutil.which("gcc") or shutil.which("cc")
    subprocess.run([compiler, "-O2", "-fPIC", "-shared", "-o", str(library), str(source), "-lm"], check=True)
    lib = ctypes.CDLL(str(library))
    double_p = ctypes.POINTER(ctypes.c_double)
    fn = lib.controller_step
    fn.restype = ctypes.c_int
    n_z = len(initial_state(config))
    z = (ctypes.c_double * n_z)(*initial_state(config))
    z_next = (ctypes.c_double * n_z)()
    p = (ctypes.c_double * len(SETTING_NAMES))(*settings_vector(config))
    scalars = [(ctypes.c_double * 1)() for _ in range(3)]  # reference, measurement, dt
    outputs = [(ctypes.c_double * 1)() for _ in range(5)]
    args = (double_p * 5)(ctypes.cast(z, double_p), *[ctypes.cast(s, double_p) for s in scalars],
                          ctypes.cast(p, double_p))
    results = (double_p * 6)(ctypes.cast(z_next, double_p), *[ctypes.cast(o, double_p) for o in outputs])
    iw = (ctypes.c_longlong * max(1, step.sz_iw()))()
    w = (ctypes.c_double * max(1, step.sz_w()))()
    python = make_controller(config)
    worst = 0.0
    for r, m in zip(reference, measured):
        scalars[0][0], scalars[1][0], scalars[2][0] = r, m, 1e-3
        assert fn(args, results, iw, w, 0) == 0
        ctypes.memmove(z, z_next, ctypes.sizeof(z))
        expected = python.step(r, m, 1e-3)
        worst = max(worst, max(abs(a - o[0]) for a, o in zip(expected, outputs)))
    assert worst <= 1e-12


OPT_IN = """[simulation]
stop_time = 6.0
step = 0.001
[plant]
zeta = 0.5
[reference]
steps = [[0.0, 1.0], [3.0, 2.0]]
[noise]
snr_db = 20.0
seed = 3
[controller]
learning_law = "discrete"
derivative_on = "measurement"
"""


@pytest.mark.parametrize("scenario, kind", [("noisy", "pid-fnn"), ("damping-steps", "pd-fnn"), ("nominal", "pid"),
                                            ("opt-in", "pid-fnn")])
def test_simulate_steps_the_compiled_controller_by_default_with_the_python_ones_bytes(fmu_path, tmp_path, scenario,
                                                                                        kind):
    """simulate's default, the compiled step, writes the Python reference's CSV to the byte, even in the chaotic
    noisy loop and under the opt-in derivative and learning law; the sidecar says which stepped."""
    import json

    from cosim.cli import main

    if scenario == "opt-in":
        scenario = str(tmp_path / "opt-in.toml")
        (tmp_path / "opt-in.toml").write_text(OPT_IN)
    paths = {}
    for choice in ("default", "--python-controller", "--compiled-controller"):
        paths[choice] = tmp_path / f"{choice.strip('-')}.csv"
        assert main(["simulate", "--scenario", scenario, "--controller", kind, "--out", str(paths[choice]),
                     "--fmu", str(fmu_path)] + ([choice] if choice != "default" else [])) == 0
    assert paths["default"].read_bytes() == paths["--python-controller"].read_bytes()
    assert paths["default"].read_bytes() == paths["--compiled-controller"].read_bytes()
    steps = {c: json.loads(p.with_suffix(".json").read_text())["controller_step"] for c, p in paths.items()}
    assert steps == {"default": "compiled", "--python-controller": "python", "--compiled-controller": "compiled"}


def test_log_parameters_steps_the_python_controller(fmu_path, tmp_path, capsys):
    import json

    from cosim.cli import main

    out = tmp_path / "r.csv"
    assert main(["simulate", "--scenario", "nominal", "--controller", "pd-fnn", "--out", str(out), "--fmu",
                 str(fmu_path), "--log-parameters"]) == 0
    assert json.loads(out.with_suffix(".json").read_text())["controller_step"] == "python"
    assert main(["simulate", "--scenario", "nominal", "--controller", "pd-fnn", "--out", str(out), "--fmu",
                 str(fmu_path), "--python-controller", "--compiled-controller"]) == 2
    assert "--python-controller: means nothing with --compiled-controller" in capsys.readouterr().err


def test_the_compiled_controller_refuses_what_it_cannot_do(fmu_path, tmp_path, capsys):
    from cosim.cli import main

    assert main(["simulate", "--scenario", "nominal", "--controller", "pid-fnn", "--out", str(tmp_path / "r.csv"),
                 "--fmu", str(fmu_path), "--compiled-controller", "--log-parameters"]) == 2
    assert "--log-parameters: a compiled controller" in capsys.readouterr().err
