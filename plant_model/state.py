"""The state vector's order, shared by the derivation, the FMU and the master (no CasADi import)."""

STATE_NAMES = ("theta", "alpha", "theta_dot", "alpha_dot")  # [rad, rad, rad/s, rad/s]
