"""Errors of the co-simulation, each with the exit status the CLI gives it."""

from __future__ import annotations

__all__ = ["ConfigurationError", "FMUError", "FMIStatusError", "RunFailed", "SimulationDiverged", "EXIT_USAGE",
           "EXIT_RUNTIME"]

EXIT_USAGE = 2  # bad command line, scenario file, FMU or output path
EXIT_RUNTIME = 1  # the run itself failed


class ConfigurationError(ValueError):
    """A scenario, option, FMU or path is not usable; the message names file, key, value and what is allowed."""

    exit_status = EXIT_USAGE


class FMUError(ConfigurationError):
    """The FMU is missing, not an FMU, or not a SphericalRobot FMU."""


class FMIStatusError(RuntimeError):
    """An FMI call returned a status other than fmi2OK."""

    exit_status = EXIT_RUNTIME
    LABELS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

    def __init__(self, function: str, status: int, t: float | None = None, fmu_message: str = ""):
        label = self.LABELS[status] if 0 <= status < len(self.LABELS) else f"unknown status {status}"
        where = f" at t = {t:.6g} s" if t is not None else ""
        said = f" (the FMU says: {fmu_message})" if fmu_message else ""
        super().__init__(f"{function} returned fmi2{label}{where}{said}")
        self.function, self.status, self.time, self.fmu_message = function, status, t, fmu_message


class SimulationDiverged(RuntimeError):
    """The closed loop left the sane range (non-finite values or |omega| beyond the bound)."""

    exit_status = EXIT_RUNTIME


class RunFailed(RuntimeError):
    """A run of a multi-run command (reproduce, study) did not complete."""

    exit_status = EXIT_RUNTIME
