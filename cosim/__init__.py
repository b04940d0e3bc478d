"""Co-simulation master: drives the plant FMU with the Python controller."""

__version__ = "0.1.0"  # the one place of the version; pyproject.toml reads it
