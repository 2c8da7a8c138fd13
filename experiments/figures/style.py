"""The look shared by every figure: colour-blind-friendly colours, font sizes, titles, and saving as PNG and PDF.

Lines use the Okabe-Ito palette; disturbance kinds have fixed colours from Paul Tol's muted palette, so that a
kind looks the same in every figure of every run. :func:`styled` applies the project's matplotlib settings while a
figure is built; :func:`save_figure` writes it as a 150 dpi PNG and a PDF, each atomically.

matplotlib is imported inside the functions only (importing :mod:`experiments` never imports it).
"""

from __future__ import annotations

import functools
import io
import math

from experiments.results import write_atomically

TRUTH = "#0072B2"
"""Ground truth: Okabe-Ito blue."""
SERIES = "#0072B2"
"""The measured curve of a time-series figure (convergence, error): Okabe-Ito blue."""
ESTIMATE = "#E69F00"
"""The filter's estimate: Okabe-Ito orange."""
ODOMETRY = "#CC79A7"
"""Dead-reckoned odometry: Okabe-Ito reddish purple."""
PARTICLES = "#009E73"
"""Particles: Okabe-Ito bluish green."""
HIGHLIGHT = "#D55E00"
"""Slopes, collisions and other marks that must stand out: Okabe-Ito vermillion."""
BAND = "#56B4E9"
"""The filter's own uncertainty band: Okabe-Ito sky blue."""
LOST_FLAGGED = "#D55E00"
"""Spans the filter's lost detector flags the pose: Okabe-Ito vermillion, shaded."""
TRULY_LOST = "#000000"
"""Spans the position error is above :data:`experiments.metrics.LOST_ERROR_M` (the truth): black."""
CYCLE = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000")
"""Colours of the lines of one plot, in order: the Okabe-Ito palette."""
DISTURBANCE_COLOURS = {
    "accelerate": "#CC6677",
    "brake": "#332288",
    "sharp_turn": "#DDCC77",
    "swerve": "#117733",
    "kidnap": "#882255",
    "wheel_slip": "#44AA99",
    "odometry_bias": "#999933",
    "lidar_dropout": "#AA4499",
    "occlusion": "#88CCEE",
    "obstacle": "#4477AA",
    "reinitialize": "#EE6677",
}
"""Fixed colour per disturbance kind (Paul Tol's muted palette and two of his bright colours)."""
OTHER_DISTURBANCE = "#888888"
PNG_DPI = 150
RC = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.framealpha": 0.9,
    "pdf.fonttype": 42,
}
"""matplotlib settings of every figure (``pdf.fonttype`` 42 embeds TrueType fonts, editable in the PDF)."""


def disturbance_colour(kind):
    """The colour of a disturbance kind (grey for a kind this module does not know)."""
    return DISTURBANCE_COLOURS.get(kind, OTHER_DISTURBANCE)


def styled(function):
    """Decorator: build the figure under :data:`RC`."""

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        import matplotlib

        with matplotlib.rc_context(RC):
            return function(*args, **kwargs)

    return wrapper


def new_figure(width_in, height_in):
    """A constrained-layout Figure on an Agg canvas (no pyplot, no display needed)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def save_figure(figure, directory, stem):
    """Write ``figure`` as ``directory/stem.png`` (150 dpi) and ``directory/stem.pdf``; returns the two paths."""
    import matplotlib

    paths = []
    with matplotlib.rc_context(RC):
        for suffix, options in ((".png", {"dpi": PNG_DPI}), (".pdf", {"metadata": {"CreationDate": None}})):
            buffer = io.BytesIO()
            figure.savefig(buffer, format=suffix[1:], **options)
            path = directory / f"{stem}{suffix}"
            write_atomically(path, buffer.getvalue())
            paths.append(path)
    return paths


def figure_legend(figure, *axes, ncol=4):
    """One legend for the figure below its axes (outside them, so it hides no data), from the axes' labels.

    Scatter plots (particles drawn as dots of a pixel or two) get a readable marker in the legend. The entries go
    in up to ``ncol`` columns.
    """
    from matplotlib.collections import PathCollection

    handles, labels = [], []
    for item in axes:
        for handle, label in zip(*item.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(handle)
                labels.append(label)
    if handles:
        legend = figure.legend(handles, labels, loc="outside lower center", ncol=min(len(handles), ncol), frameon=False)
        for handle in legend.legend_handles:
            if isinstance(handle, PathCollection):
                handle.set_sizes([20.0])
                handle.set_alpha(1.0)


def run_label(run):
    """``"<scenario>, seed <n>"`` for titles, from the run's manifest (the folder's name if it has none)."""
    scenario = run.manifest.get("scenario") or run.path.name
    seed = run.manifest.get("seed")
    return f"{scenario}, seed {seed}" if seed is not None else scenario


def _decimals(value):
    """Decimals that give ``value`` three significant digits (none from 100 up)."""
    magnitude = abs(value)
    return 0 if magnitude >= 100 or magnitude == 0 else max(0, 2 - math.floor(math.log10(magnitude)))


def format_number(value, unit=""):
    """A number with three significant digits and no exponent for everyday magnitudes; ``"n/a"`` for NaN."""
    if value is None or not math.isfinite(value):
        return "n/a"
    text = f"{value:.{_decimals(value)}f}" if value == 0 or abs(value) >= 0.001 else f"{value:.2e}"
    return f"{text} {unit}".strip()


def format_like(value, reference):
    """``value`` with as many decimals as :func:`format_number` gives ``reference`` (a spread next to a mean)."""
    if not (math.isfinite(value) and math.isfinite(reference)) or 0 < abs(reference) < 0.001:
        return format_number(value)
    return f"{value:.{_decimals(reference)}f}"
