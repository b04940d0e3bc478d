"""Worker processes for the applications: spawned clean, deaf to a terminal's Ctrl-C, stopped at once.

Ctrl-C on a terminal signals the whole foreground process group. Workers that took it too would
each print a traceback and die mid-task; instead they start with SIGINT blocked (the signal mask
survives fork and exec), and the application's own process, which alone takes the Ctrl-C, stops
them and keeps what is finished.
"""

from __future__ import annotations

import contextlib
import functools
import os
import signal

# Set by `one_blas_thread` where it chose OPENBLAS_NUM_THREADS (not the user), for `users_environment`.
_BLAS_DEFAULTED = "SPHEREBOT_DEFAULTED_OPENBLAS_THREADS"


def one_blas_thread() -> None:
    """This process and the ones it starts (pools, a LocalCluster's workers) get NumPy's OpenBLAS with one thread,
    unless the user set OPENBLAS_NUM_THREADS: its thread per core spins for about 0.13 s of CPU when NumPy loads,
    on the cores a study's workers need, and nothing here multiplies matrices big enough to use them. Call it
    before NumPy is imported (the command line does)."""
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


@contextlib.contextmanager
def children_deaf_to_ctrl_c():
    """Threads and processes started in here begin with SIGINT blocked; a Ctrl-C that came meanwhile
    reaches this process when the block is lifted."""
    if not hasattr(signal, "pthread_sigmask"):  # Windows: no process groups to signal
        yield
        return
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()  # started later, it would unblock SIGINT in the thread that starts it
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


@functools.lru_cache(maxsize=None)
def _deaf_spawn_context():
    """A spawn context whose processes start deaf to Ctrl-C (multiprocessing imported only where pools start)."""
    import multiprocessing.context

    class DeafSpawnProcess(multiprocessing.context.SpawnProcess):
        def start(self):
            with children_deaf_to_ctrl_c():
                super().start()

    class DeafSpawnContext(multiprocessing.context.SpawnContext):
        Process = DeafSpawnProcess

    return DeafSpawnContext()


def _exit_on_terminate(signum, frame):
    # Being stopped, a worker has nothing to say: the traceback of wherever the signal landed (inside an
    # import, say) would only be noise on the terminal. SystemExit unwinds: a figure half-saved removes its
    # temporary file.
    os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
    raise SystemExit(128 + signum)


def _worker_start():
    signal.signal(signal.SIGTERM, _exit_on_terminate)


def spawn_pool(workers: int):
    """A process pool of clean interpreters (no inherited FMU instances or signal handlers), deaf to Ctrl-C."""
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(workers, mp_context=_deaf_spawn_context(), initializer=_worker_start)


def stop_pool(pool) -> None:
    """Stop a pool at once: queued work cancelled, running workers terminated (they hear no Ctrl-C)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # shutdown() forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5)
        if process.is_alive():  # stuck in a C call that does not return to Python
            process.kill()
