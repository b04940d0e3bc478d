"""The build cache's private build folders: a build killed mid-compile leaves nothing in the machine's temporary
folder, and the next build removes what it left in the cache, but never a build that is still running."""

import ctypes
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TINY_C = "double twice(double x) { return 2.0 * x; }\n"
FLAGS = ("-O2", "-fPIC", "-shared")

# a build whose write_sources announces itself and then hangs, as a compile does when its process is killed
HANGING_BUILD = """
import sys, time
from pathlib import Path
from fmu.cache import shared_library

def write_sources(folder):
    (folder / "tiny.c").write_text("double f(double x) { return x; }\\n")
    Path(sys.argv[1]).write_text("started")
    time.sleep(600)
    return folder / "tiny.c"

shared_library(sys.argv[2], ["hanging"], write_sources, ("-O2", "-fPIC", "-shared"))
"""


def _start_hanging_build(tmp_path: Path, env: dict, name: str) -> subprocess.Popen:
    marker = tmp_path / f"{name}.started"
    proc = subprocess.Popen([sys.executable, "-c", HANGING_BUILD, str(marker), name], cwd=ROOT, env=env)
    deadline = time.monotonic() + 120
    while not marker.exists():
        assert proc.poll() is None and time.monotonic() < deadline, "the build did not start"
        time.sleep(0.05)
    return proc


def test_a_killed_build_is_removed_by_the_next_and_a_running_one_is_not(tmp_path, monkeypatch):
    from fmu import cache

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = dict(os.environ, SPHEREBOT_CACHE_DIR=str(tmp_path / "cache"), TMPDIR=str(scratch))
    monkeypatch.setenv("SPHEREBOT_CACHE_DIR", env["SPHEREBOT_CACHE_DIR"])
    killed = _start_hanging_build(tmp_path, env, "killed")
    running = _start_hanging_build(tmp_path, env, "running")
    try:
        killed.send_signal(signal.SIGKILL)  # no chance to clean up
        killed.wait(timeout=60)
        building = tmp_path / "cache" / "building"
        (killed_folder,) = building.glob("killed-*")
        (running_folder,) = building.glob("running-*")
        assert not list(scratch.iterdir())  # nothing in the machine's temporary folder
        old = time.time() - 2 * cache.ABANDONED_AFTER_S
        for folder in (killed_folder, running_folder):  # both old enough to be abandoned, were nobody building
            os.utime(folder, (old, old))

        def write_sources(folder: Path) -> Path:
            (folder / "tiny.c").write_text(TINY_C)
            return folder / "tiny.c"

        library = cache.shared_library("tiny", [TINY_C], write_sources, FLAGS)
        twice = ctypes.CDLL(str(library)).twice
        twice.restype, twice.argtypes = ctypes.c_double, [ctypes.c_double]
        assert twice(1.5) == 3.0 and cache.intact(library)
        assert not killed_folder.exists()  # the killed build's folder, removed by this build
        assert running_folder.is_dir()  # the running build holds its lock: left alone
        assert [p.name for p in building.iterdir()] == [running_folder.name]  # this build's own folder is gone
        assert not list(library.parent.glob(".*partial*"))  # nothing staged beside the entries
    finally:
        running.kill()
        running.wait(timeout=60)
