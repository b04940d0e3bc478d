"""FMI 2.0 export of the plant: `SphericalRobot.fmu`, Model Exchange and Co-Simulation.

`build_fmu()` returns a current FMU from the cache, building it from CasADi-generated C
when the model or the wrapper changed.
"""

from .build import FMU_FILENAME, BuildError, build_fmu, cache_directory, fmu_key

__all__ = ["FMU_FILENAME", "BuildError", "build_fmu", "cache_directory", "fmu_key"]
