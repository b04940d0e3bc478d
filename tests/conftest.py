import pytest


@pytest.fixture(scope="session")
def eom():
    """The derived equations of motion (derived once per test session)."""
    from plant_model import equations

    return equations()


@pytest.fixture(scope="session")
def fmu_cache(tmp_path_factory):
    """A private build cache for the session, so tests never depend on a user's cache."""
    import os

    path = tmp_path_factory.mktemp("fmu-cache")
    old = os.environ.get("SPHEREBOT_CACHE_DIR")
    os.environ["SPHEREBOT_CACHE_DIR"] = str(path)
    yield path
    if old is None:
        os.environ.pop("SPHEREBOT_CACHE_DIR", None)
    else:
        os.environ["SPHEREBOT_CACHE_DIR"] = old


@pytest.fixture(scope="session")
def fmu_path(fmu_cache):
    """SphericalRobot.fmu built from the current sources with the system compiler."""
    from fmu import build_fmu

    return build_fmu()
