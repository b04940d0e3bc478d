"""`spherebot plot RUN.csv [RUN2.csv ...] --out FILE.png|.svg|.pdf [--what response,error,torque,fnn]`.

One panel per quantity, the runs overlaid and labelled from their sidecars:
response (omega and the reference), error (omega_d - omega, on the true omega), torque
(tau solid, tau_c dashed, tau_n dotted) and fnn (the network's parameters over time, where
the run logged them with --log-parameters).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import ConfigurationError
from ..runfile import RunFile, read_run
from .style import REFERENCE_STYLE, pyplot, save_figure

__all__ = ["PANELS", "FORMATS", "plot_runs", "write_plot"]

PANELS = ("response", "error", "torque", "fnn")
FORMATS = (".png", ".svg", ".pdf")
_NEEDS = {"response": ("reference", "omega"), "error": ("reference", "omega"), "torque": ("tau", "tau_c", "tau_n")}


def parse_panels(text: str) -> tuple[str, ...]:
    panels = tuple(p.strip() for p in text.split(",") if p.strip())
    unknown = [p for p in panels if p not in PANELS]
    if not panels or unknown:
        raise ConfigurationError(f"--what: '{text}' is not allowed; allowed: a comma-separated list of "
                                 f"{', '.join(PANELS)}")
    return panels


def _labels(runs: list[RunFile]) -> list[str]:
    """Each run's sidecar label, with the file name added where two runs would share one."""
    labels = [r.label for r in runs]
    return [f"{label} ({r.path.name})" if labels.count(label) > 1 else label for label, r in zip(labels, runs)]


def plot_runs(runs: list[RunFile], panels=("response", "error", "torque")):
    """The figure object: one axis per panel, in order, sharing the time axis."""
    for run in runs:
        for panel in panels:
            if panel in _NEEDS:
                run.require(("time",) + _NEEDS[panel], f"the '{panel}' panel needs it")
    if "fnn" in panels and not any(r.has("f_1_1") for r in runs):
        raise ConfigurationError(f"{runs[0].path}: no column f_1_1 in any run; the 'fnn' panel needs the FNN's "
                                 "parameters (simulate with --log-parameters)")
    plt = pyplot()
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.6 * len(panels) + 0.6), sharex=True, squeeze=False)
    axes = axes[:, 0]
    labels = _labels(runs)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, panel in zip(axes, panels):
        for k, (run, label) in enumerate(zip(runs, labels)):
            c, t, colour = run.columns, run.columns["time"], colours[k % len(colours)]
            if panel == "response":
                if k == 0:
                    ax.plot(t, c["reference"], label="reference", **REFERENCE_STYLE)
                ax.plot(t, c["omega"], color=colour, label=label)
                ax.set_ylabel("omega [rad/s]")
            elif panel == "error":
                ax.plot(t, c["reference"] - c["omega"], color=colour, label=label)
                ax.set_ylabel("error omega_d - omega [rad/s]")
            elif panel == "torque":
                ax.plot(t, c["tau"], color=colour, label=f"tau, {label}")
                ax.plot(t, c["tau_c"], color=colour, linestyle="--", label=f"tau_c, {label}")
                ax.plot(t, c["tau_n"], color=colour, linestyle=":", label=f"tau_n, {label}")
                ax.set_ylabel("torque [N.m]")
            elif panel == "fnn" and run.has("f_1_1"):
                names = [n for n in c if n.startswith("f_")]
                for j, name in enumerate(names):
                    ax.plot(t, c[name], color=colour, linewidth=0.8, label=label if j == 0 else None)
                ax.set_ylabel("FNN consequents f_ij [N.m]")
        ax.legend(loc="best")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(", ".join(labels) if len(labels) <= 3 else f"{len(labels)} runs")
    fig.tight_layout()
    return fig


def write_plot(paths, out, panels) -> Path:
    out = Path(out)
    if out.suffix.lower() not in FORMATS:
        raise ConfigurationError(f"--out: {out} has no known format; allowed: a file ending in {', '.join(FORMATS)}")
    runs = [read_run(p) for p in paths]
    return save_figure(plot_runs(runs, panels), out)
