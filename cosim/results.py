"""Writing results: one CSV (full precision) and a JSON sidecar, both atomically."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import tempfile
from pathlib import Path

from .errors import ConfigurationError

__all__ = ["check_output_path", "atomic_write", "write_csv", "write_run", "sidecar_path", "file_sha256"]


def check_output_path(path) -> Path:
    """Fail before any work if `path` cannot be written: its directory must exist and be writable."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise ConfigurationError(f"{path}: is a directory; allowed: a file path such as {path / 'run.csv'}")
    if not directory.is_dir():
        raise ConfigurationError(f"{path}: directory {directory} does not exist")
    try:  # a real probe: access() says yes to root even on read-only file systems
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=directory)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigurationError(f"{path}: directory {directory} is not writable ({exc.strerror})") from None
    return path


def atomic_write(path, data: bytes) -> None:
    """Write to a temporary file beside `path`, then rename over it: readers never see half a file."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def csv_bytes(columns, rows) -> bytes:
    """CSV text; floats as repr, the shortest string that reads back to the same double."""
    lines = [",".join(columns)]
    lines.extend(",".join(map(repr, row)) for row in rows)
    return ("\n".join(lines) + "\n").encode()


def write_csv(path, columns, rows) -> None:
    atomic_write(path, csv_bytes(columns, rows))


def sidecar_path(csv_path) -> Path:
    csv_path = Path(csv_path)
    return csv_path.with_name(csv_path.stem + ".json")


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _versions() -> dict[str, str]:
    """Versions of what the run used, read without importing anything new."""
    import fmpy
    import numpy

    from cosim import __version__
    from fmu.build import installed_version

    return {"python": platform.python_version(), "spherebot-cosim": __version__, "fmpy": fmpy.__version__,
            "numpy": numpy.__version__, "casadi (generated the FMU)": installed_version("casadi")}


def sidecar(result, fmu_path) -> dict:
    """What a reader needs to trust and repeat the run (the rows themselves are in the CSV)."""
    from fmu.variables import PARAMETERS

    defaults = {v.name: v.start for v in PARAMETERS}
    resolved = {**defaults, **result.scenario.plant}
    return {
        "scenario": result.scenario.to_dict(),
        "controller": result.kind,
        "controller_settings": result.controller_settings,
        "mode": result.mode,
        "parameters": resolved,
        "noise_std": result.noise_std,
        "noise": {"snr_db": result.scenario.snr_db, "seed": result.scenario.seed,
                  "where": result.scenario.noise_where, "snr_of": result.scenario.noise_snr_of,
                  "hold_s": result.scenario.noise_hold or result.scenario.step, "std": result.noise_std,
                  "signal_power": result.noise_signal_power},
        "fmu": {"path": str(fmu_path), "guid": result.fmu_guid, "sha256": file_sha256(fmu_path)},
        "versions": _versions(),
        "wall_time_s": result.wall_time,
        "rows": len(result.rows),
        "complete": result.complete,
        "diverged": result.diverged,
        "interrupted": result.interrupted,
        "failed": result.failed,
        "message": result.message,
        "theorem1": {"condition_held": result.theorem1_condition_held,
                     "max_abs_tau_rate": result.max_abs_tau_rate,
                     "learning_rate": result.controller_settings.get("learning_rate")},
    }


def write_run(csv_path, result, fmu_path) -> None:
    """The run's CSV and its sidecar; each replaced atomically."""
    write_csv(csv_path, result.columns, result.rows)
    atomic_write(sidecar_path(csv_path), (json.dumps(sidecar(result, fmu_path), indent=2) + "\n").encode())
