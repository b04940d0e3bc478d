"""The paper's adaptive neuro-fuzzy controller (Kayacan et al. 2013, Section III).

A zeroth-order TSK fuzzy neural network learns online by sliding-mode laws, in
parallel with a PD or PID controller: tau = tau_c - tau_n. Pure Python; knows nothing
of plants or FMUs.

Choices where the paper is silent
---------------------------------
* PID: the PD law in series with a PI block a + b/s (see `conventional.PIDLaw`).
* Learning rate alpha = 1 N.m/s by default. Theorem 1 needs alpha > B_tau_dot. In the
  paper's scenarios the torque settles at zeta * omega_d <= 0.4 N.m (nominal) to
  1.6 N.m (zeta = 0.8, omega_d = 2) and moves between such levels within about a
  second once the step's derivative kick has passed, so |tau_dot| of order 1 N.m/s
  outside the steps themselves; alpha = 1 meets the condition there. At a reference
  step the backward-difference derivative kicks tau by about k_d * delta_omega / h
  (50 N.m at 1 ms), which no finite alpha dominates: the condition is reported as
  not held over a whole run with steps, and that is a fact of the paper's set-up.
* Initial FNN parameters: see `FuzzyNeuralNetwork.from_config`.
"""

from .adaptive import Controller, StepResult, make_controller
from .config import CONTROLLER_KINDS, ControllerConfig, ControllerConfigError
from .fnn import FuzzyNeuralNetwork

__all__ = ["CONTROLLER_KINDS", "Controller", "ControllerConfig", "ControllerConfigError",
           "FuzzyNeuralNetwork", "StepResult", "make_controller"]
