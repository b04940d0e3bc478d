"""One look for every figure: matplotlib off-screen, the same sizes, colours per controller, atomic saving."""

from __future__ import annotations

from pathlib import Path

__all__ = ["CONTROLLER_COLOURS", "REFERENCE_STYLE", "controller_label", "pyplot", "save_figure"]

# One colour per controller kind in every figure; the reference is a thin dashed black line.
CONTROLLER_COLOURS = {"pd": "tab:blue", "pd-fnn": "tab:orange", "pid": "tab:blue", "pid-fnn": "tab:orange"}
REFERENCE_STYLE = {"color": "black", "linestyle": "--", "linewidth": 1.0}
_RC = {"figure.dpi": 100, "savefig.dpi": 110, "font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9,
       "legend.fontsize": 8, "xtick.labelsize": 8, "ytick.labelsize": 8, "axes.grid": True, "grid.alpha": 0.3,
       "lines.linewidth": 1.2, "legend.framealpha": 0.85}


def pyplot():
    """matplotlib.pyplot on the Agg back-end with the project's style (imported only where figures are drawn)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update(_RC)
    return plt


def controller_label(kind: str) -> str:
    """'pid-fnn' -> 'PID + FNN'."""
    return kind.upper().replace("-FNN", " + FNN")


def save_figure(fig, path, close: bool = True) -> Path:
    """Write the figure in the format its suffix names (.png, .svg, .pdf), to a temporary file first."""
    from fmu.files import atomic_path

    path = Path(path)
    try:
        with atomic_path(path) as staged:
            fig.savefig(staged, format=path.suffix.lstrip(".").lower())
    finally:
        if close:
            pyplot().close(fig)
    return path
