"""Step-response metrics per reference segment, on the true omega.

For the segment [t_s, t_e) with reference omega_d, the change D = omega_d - omega(t_s):
- steady_state_error: mean of omega_d - omega over the segment's last 10 % [rad/s];
- rise_time: from t_s until omega first crosses 90 % of the change, minus the time it
  first crossed 10 % [s] (NaN if it never reaches 90 %);
- overshoot: largest excursion beyond omega_d in the direction of the change, in % of |D|;
- settling_time: from t_s until omega last enters, and then stays in, the band
  |omega - omega_d| <= 2 % of |D| [s] (NaN if it is outside the band at the segment's end);
- iae: integral of |omega_d - omega| over the segment [rad].
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["METRIC_NAMES", "SETTLING_BAND", "run_metrics", "segment_metrics", "segments", "takeover_ratios"]

METRIC_NAMES = ("steady_state_error", "rise_time", "overshoot", "settling_time", "iae")
SETTLING_BAND = 0.02


def segments(time: np.ndarray, reference: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [start, end) over which the reference is constant."""
    changes = np.flatnonzero(np.diff(reference) != 0) + 1
    bounds = [0, *changes.tolist(), len(time)]
    return [(bounds[i], bounds[i + 1]) for i in range(len(bounds) - 1) if bounds[i + 1] > bounds[i]]


def segment_metrics(time, reference, omega, start, end, omega_before=0.0) -> dict[str, float]:
    t = time[start:end] - time[start]
    w = omega[start:end]
    target = float(reference[start])
    change = target - omega_before
    e = target - w
    tail = max(1, int(round(0.1 * len(w))))
    result = {"t_start": float(time[start]), "t_end": float(time[end - 1]), "reference": target,
              "steady_state_error": float(np.mean(e[-tail:])), "iae": float(np.trapezoid(np.abs(e), t))}
    if change == 0:
        return {**result, "rise_time": math.nan, "overshoot": 0.0, "settling_time": 0.0}
    progress = (w - omega_before) / change  # 0 at the old value, 1 at the target
    reached10 = np.flatnonzero(progress >= 0.1)
    reached90 = np.flatnonzero(progress >= 0.9)
    result["rise_time"] = float(t[reached90[0]] - t[reached10[0]]) if len(reached90) else math.nan
    result["overshoot"] = float(max(0.0, np.max(progress) - 1.0) * 100.0)
    outside = np.flatnonzero(np.abs(e) > SETTLING_BAND * abs(change))
    if len(outside) == 0:
        result["settling_time"] = 0.0
    elif outside[-1] == len(w) - 1:
        result["settling_time"] = math.nan
    else:
        result["settling_time"] = float(t[outside[-1] + 1])
    return result


def run_metrics(time, reference, omega) -> list[dict[str, float]]:
    """Metrics of every reference segment of a run, each change measured from omega at its start."""
    return [segment_metrics(time, reference, omega, start, end, float(omega[start]))
            for start, end in segments(time, reference)]


def takeover_ratios(result) -> list[float]:
    """RMS(tau_c)/RMS(tau_n) over the last second of each reference segment."""
    t, tau_c, tau_n = result.array("time"), result.array("tau_c"), result.array("tau_n")
    reference = result.array("reference")
    ends = [t[k] for k in np.flatnonzero(np.diff(reference) != 0)] + [t[-1]]
    ratios = []
    for end in ends:
        window = (t > end - 1.0) & (t <= end)
        rms_n = math.sqrt(float(np.mean(tau_n[window] ** 2)))
        ratios.append(math.sqrt(float(np.mean(tau_c[window] ** 2))) / rms_n if rms_n > 0 else math.inf)
    return ratios
