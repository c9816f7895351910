"""One colour code and one look for every figure, map and recording of the project.

The same meaning has the same colour everywhere (matplotlib figures and Rerun recordings):

* green  ``STABLE``      stable (exact Routh–Hurwitz region, converged run, the goal s*)
* dark green ``SUFFICIENT`` the sufficient condition Σμ|δ| < 1 holds (a subset of stable)
* red    ``UNSTABLE``    unstable (a positive eigenvalue, a diverged run)
* grey   ``DISCARDED``   not a physical choice (Ẑ ≤ 0, δ ≤ −1)
* magenta ``CURRENT``    the current camera / current image points s(t)
* blue / orange / purple ``XYZ``: the x, y, z components of a vector series

:func:`region_legend` draws the legend of a map, :func:`style` sets the text sizes (readable at
the dpi the scripts save with, :data:`DPI`), :func:`save` writes a figure and returns its path.
Importing this module does not import matplotlib.
"""

from __future__ import annotations

from pathlib import Path

STABLE = "#2ca02c"
SUFFICIENT = "#0b4f1c"
UNSTABLE = "#d62728"
DISCARDED = "#b0b0b0"
CURRENT = "#d81b9c"
NEUTRAL = "#404040"
XYZ = ("#1f77b4", "#ff7f0e", "#9467bd")
#: one colour per image point (1-based point k uses POINTS[(k − 1) % len]); avoids red/green
POINTS = ("#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#17becf", "#bcbd22", "#7f7f7f", "#e377c2")

#: the dpi every figure is saved with; :func:`style` sizes the text for it
DPI = 90

LABELS = {
    "stable": "stable (Routh–Hurwitz, eq. 8)",
    "sufficient": "sufficient Σμ|δ| < 1 (eq. 12)",
    "unstable": "unstable (an eigenvalue of Q > 0)",
    "discarded": "not physical (Ẑ ≤ 0 or δ ≤ −1)",
}
COLOURS = {
    "stable": STABLE,
    "sufficient": SUFFICIENT,
    "unstable": UNSTABLE,
    "discarded": DISCARDED,
}


def rgb(hex_colour: str) -> tuple[int, int, int]:
    """'#rrggbb' → (r, g, b) in 0…255 (for Rerun)."""
    h = hex_colour.lstrip("#")
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


def style() -> None:
    """Text sizes readable at :data:`DPI` (titles 12 pt, labels 11 pt, ticks and legends 10)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update(
        {
            "font.size": 11,
            "axes.titlesize": 12,
            "axes.labelsize": 11,
            "xtick.labelsize": 10,
            "ytick.labelsize": 10,
            "legend.fontsize": 10,
            "figure.titlesize": 13,
            "axes.prop_cycle": matplotlib.cycler(color=list(XYZ)),
        }
    )


def region_cmap(kinds: tuple[str, ...]):
    """A ListedColormap of the region kinds, in order (value i ↦ kinds[i])."""
    from matplotlib.colors import ListedColormap

    return ListedColormap([COLOURS[k] for k in kinds])


def region_legend(ax, kinds: tuple[str, ...], extra=(), **kw):
    """The legend of a map: one patch per region kind (in the project's colours) + ``extra``
    handles (e.g. markers); placed outside the axes below unless ``loc`` is given."""
    from matplotlib.patches import Patch

    handles = [Patch(color=COLOURS[k], label=LABELS[k]) for k in kinds] + list(extra)
    kw.setdefault("fontsize", 10)
    return ax.legend(handles=handles, **kw)


def save(fig, path: Path, dpi: int = DPI) -> Path:
    """Lay out, write and close a figure; return its path."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
