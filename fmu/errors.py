"""The FMU package's error, importable without loading the build machinery."""


class BuildError(RuntimeError):
    """The FMU could not be built (no compiler, a compile error, an unwritable directory)."""

    exit_status = 1  # the CLI's "the run failed" (fmu sits below cosim and does not import its constants)
