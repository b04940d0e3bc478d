"""Spherical robot plant: parameters and the CasADi-derived equations of motion."""

from functools import cache

from .parameters import DEFAULT_PARAMETERS, PARAMETER_NAMES, ParameterError, RobotParameters

__all__ = ["DEFAULT_PARAMETERS", "PARAMETER_NAMES", "ParameterError", "RobotParameters", "equations"]


@cache
def equations():
    """The derived `EquationsOfMotion` (derived once per process; imports CasADi)."""
    from .derivation import derive

    return derive()
