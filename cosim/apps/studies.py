"""Parameter studies on the co-simulation; first, the learning-rate sensitivity behind the default alpha."""

from __future__ import annotations

import dataclasses
import math

from ..master import run
from ..metrics import run_metrics
from ..metrics import takeover_ratios
from ..scenario import Scenario

__all__ = ["DEFAULT_LEARNING_RATES", "learning_rate_study", "STUDY_COLUMNS"]

DEFAULT_LEARNING_RATES = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 200.0, 500.0)
STUDY_COLUMNS = ("learning_rate", "controller", "worst_settling_time", "mean_settling_time",
                 "worst_abs_steady_state_error", "worst_overshoot", "worst_takeover_ratio")


def learning_rate_study(scenario: Scenario, fmu_path, rates=DEFAULT_LEARNING_RATES,
                        kinds=("pd-fnn", "pid-fnn"), mode: str = "cs") -> list[tuple]:
    """Settling time, steady-state error, overshoot and RMS(tau_c)/RMS(tau_n) against alpha.

    One row per (alpha, controller): worst and mean 2 % settling time over the reference
    segments (inf where a segment never settles), worst |steady-state error|, worst
    overshoot, and the worst takeover ratio over each segment's last second.
    """
    rows = []
    for rate in rates:
        varied = dataclasses.replace(scenario, controller={**scenario.controller, "learning_rate": float(rate)})
        for kind in kinds:
            result = run(varied, kind, fmu_path, mode)
            if not result.complete:
                rows.append((rate, kind, math.inf, math.inf, math.inf, math.inf, math.inf))
                continue
            ms = run_metrics(result.array("time"), result.array("reference"), result.array("omega"))
            settle = [math.inf if math.isnan(m["settling_time"]) else m["settling_time"] for m in ms]
            rows.append((rate, kind, max(settle), sum(settle) / len(settle),
                         max(abs(m["steady_state_error"]) for m in ms), max(m["overshoot"] for m in ms),
                         max(takeover_ratios(result))))
    return rows
