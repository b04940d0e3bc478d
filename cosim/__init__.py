"""Co-simulation master: drives the plant FMU with the Python controller."""
