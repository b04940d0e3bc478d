import pytest


@pytest.fixture(scope="session")
def eom():
    """The derived equations of motion (derived once per test session)."""
    from plant_model import equations

    return equations()
