"""The models by name, on top of their definitions (`fmu.plant`, `fmu.controller_model`)."""

from __future__ import annotations

from .controller_model import controller_model
from .models import Model
from .plant import PLANT

__all__ = ["MODEL_NAMES", "model_named"]

MODEL_NAMES = ("plant", "controller")


def model_named(name: str) -> Model:
    """'plant' or 'controller' (with the default network shape)."""
    if name == "plant":
        return PLANT
    if name == "controller":
        return controller_model()
    raise ValueError(f"unknown model {name!r}; allowed: {', '.join(MODEL_NAMES)}")
