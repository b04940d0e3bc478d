"""The plant as an FMU model: the spherical robot's variable table (`fmu.variables`) and its CasADi functions.

Beside the controller's (`fmu.controller_model`); `fmu.registry` names both.
"""

from __future__ import annotations

from .models import Model
from .variables import BY_NAME, DERIVATIVES, INPUTS, MODEL_NAME, OUTPUT_NAMES, OUTPUTS, STATES, VARIABLES

__all__ = ["PLANT", "plant_functions"]


def plant_functions() -> dict:
    """The four Functions the C wrapper calls, all over (x, u, p) with p in PARAMETER_NAMES order.

    model_ode(x, u, p) -> dx; model_outputs(x, u, p) -> y (OUTPUT_NAMES order);
    model_jacobian(x, u, p) -> d[dx; y]/d[x; u], dense; model_validity(x, p) -> det M.
    """
    import casadi as ca

    from plant_model import PARAMETER_NAMES, equations

    eom = equations()
    x = ca.SX.sym("x", len(STATES))
    u = ca.SX.sym("u", len(INPUTS))
    p = ca.SX.sym("p", len(PARAMETER_NAMES))
    dx = eom.ode(x, u, p)
    R = p[PARAMETER_NAMES.index("R")]
    outputs = {"omega": eom.output(x, u, p), "pendulum_angle": x[1] - x[0], "linear_speed": R * x[2],
               "energy": eom.energy(x, p)}
    y = ca.vertcat(*(outputs[name] for name in OUTPUT_NAMES))
    jac = ca.densify(ca.jacobian(ca.vertcat(dx, y), ca.vertcat(x, u)))
    det_m = ca.det(eom.M(x[:2], p))
    return {
        "model_ode": ca.Function("model_ode", [x, u, p], [dx], ["x", "u", "p"], ["dx"]),
        "model_outputs": ca.Function("model_outputs", [x, u, p], [y], ["x", "u", "p"], ["y"]),
        "model_jacobian": ca.Function("model_jacobian", [x, u, p], [jac], ["x", "u", "p"], ["jac"]),
        "model_validity": ca.Function("model_validity", [x, p], [det_m], ["x", "p"], ["validity"]),
    }




def _defines() -> dict:
    return {"SOLVER_STEP_INDEX": BY_NAME["solver_step"].index, "SOLVER_TOLERANCE_INDEX": BY_NAME["solver_tolerance"].index,
            "JAC_ROWS": len(DERIVATIVES) + len(OUTPUTS), "JAC_COLS": len(STATES) + len(INPUTS)}


PLANT = Model(MODEL_NAME, VARIABLES, "Spherical rolling robot with a pendulum drive, rolling about one axis "
              "(Kayacan et al. 2013); equations of motion derived by CasADi", plant_functions, len(STATES), _defines,
              packages=("plant_model",))
