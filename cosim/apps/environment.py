"""The environment the command line's processes run in, and the user's as it was.

NumPy's OpenBLAS starts a thread per core that spins for about 0.13 s of CPU when NumPy loads, on the
cores a study's or sweep's workers need; nothing here multiplies matrices big enough to use them. The
command line therefore sets OPENBLAS_NUM_THREADS=1 for itself and the processes it starts (pools, a
LocalCluster's workers), unless the user chose a value. Imported before NumPy: nothing heavy here.
"""

from __future__ import annotations

import os

__all__ = ["one_blas_thread", "users_environment"]

_BLAS_DEFAULTED = "SPHEREBOT_DEFAULTED_OPENBLAS_THREADS"  # set where `one_blas_thread` chose the value


def one_blas_thread() -> None:
    """OPENBLAS_NUM_THREADS=1 for this process and its children, unless the user set it; before NumPy loads."""
    if "OPENBLAS_NUM_THREADS" not in os.environ:
        os.environ["OPENBLAS_NUM_THREADS"] = "1"
        os.environ[_BLAS_DEFAULTED] = "1"


def users_environment() -> dict[str, str]:
    """The environment without what `one_blas_thread` chose: for processes that must run as a user's own script
    would (the bench's yardsticks)."""
    env = dict(os.environ)
    if env.pop(_BLAS_DEFAULTED, None):
        env.pop("OPENBLAS_NUM_THREADS", None)
    return env
