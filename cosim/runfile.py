"""Reading a run back: its CSV as columns and its JSON sidecar, with one-line errors that name the file."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ConfigurationError, read_user_text
from .results import sidecar_path

__all__ = ["RunFile", "read_run"]


@dataclass
class RunFile:
    """A run read from disk: `columns` (name -> array) and the sidecar's contents (empty if there is none)."""

    path: Path
    columns: dict
    sidecar: dict

    def has(self, *names) -> bool:
        return all(name in self.columns for name in names)

    def require(self, names, why: str) -> None:
        missing = [name for name in names if name not in self.columns]
        if missing:
            raise ConfigurationError(f"{self.path}: no column {', '.join(missing)}; {why}")

    @property
    def label(self) -> str:
        """'scenario, controller' from the sidecar; the file's stem without one."""
        if self.sidecar.get("scenario") and self.sidecar.get("controller"):
            name = self.sidecar["controller"].upper().replace("-FNN", " + FNN")
            delayed = ", delayed coupling" if self.sidecar.get("coupling") == "delayed" else ""
            return f"{self.sidecar['scenario'].get('name', self.path.stem)}, {name}{delayed}"
        return self.path.stem

    def parameter(self, name: str) -> float:
        """A resolved plant parameter from the sidecar [SI units]."""
        try:
            return float(self.sidecar["parameters"][name])
        except (KeyError, TypeError, ValueError):
            raise ConfigurationError(f"{sidecar_path(self.path)}: no plant parameter '{name}' (the sidecar written "
                                     "beside the CSV by 'spherebot simulate' holds it)") from None


def read_run(path, need_sidecar: bool = False) -> RunFile:
    """The CSV's columns as float arrays, and its sidecar. Raises ConfigurationError with a one-line message."""
    path = Path(path)
    lines = read_user_text(path, "run file").splitlines()
    if not lines or not lines[0].startswith("time,"):
        raise ConfigurationError(f"{path}: not a run's CSV (its first line must be the header 'time,...', as "
                                 "'spherebot simulate' writes it)")
    names = lines[0].split(",")
    try:
        values = np.array([[float(v) for v in line.split(",")] for line in lines[1:] if line], dtype=float)
    except ValueError as exc:
        raise ConfigurationError(f"{path}: not a run's CSV ({exc})") from None
    if values.size == 0 or values.ndim != 2 or values.shape[1] != len(names):
        raise ConfigurationError(f"{path}: not a run's CSV (no rows, or rows of other widths than its "
                                 f"{len(names)} header columns)")
    columns = {name: values[:, k] for k, name in enumerate(names)}
    sidecar = {}
    side = sidecar_path(path)
    if side.is_file():
        try:
            sidecar = json.loads(side.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ConfigurationError(f"{side}: the sidecar cannot be read ({exc})") from None
        if not isinstance(sidecar, dict):
            raise ConfigurationError(f"{side}: the sidecar is not a JSON object")
    elif need_sidecar:
        raise ConfigurationError(f"{side}: no such sidecar; it holds the run's geometry (R, l) and is written "
                                 "beside the CSV by 'spherebot simulate'")
    return RunFile(path, columns, sidecar)
