"""Figures drawn from simulated trajectories (used by the experiments and by ``paper_figs``).

Every curve is a column of a simulation result; nothing here computes dynamics.  Helpers for
the panels: curves coloured by depth with their colorbar (:func:`depth_colours`,
:func:`depth_colorbar`), per-well curves that say when wells coincide (:func:`plot_wells`),
spiky curves on an axis fitted to their usual range with what lies beyond it marked
(:func:`plot_clipped`), a symmetric-log axis with readable ticks (:func:`symlog_axis`), a log
axis fitted to the positive data (:func:`plot_positive_log`) and the one-line note of the
verdicts a run did not confirm (:func:`unconfirmed_note`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colorbar import Colorbar
from matplotlib.colors import LinearSegmentedColormap, Normalize
from matplotlib.ticker import FixedLocator, NullLocator
from numpy.typing import NDArray

from passivity_cert.model.parameters import ParameterSet

__all__ = ["DAY", "DEPTH_CMAP", "depth_colorbar", "depth_colours", "fault_depth",
           "plot_clipped", "plot_positive_log", "plot_series", "plot_states", "plot_wells",
           "save", "symlog_axis", "unconfirmed_note"]

DAY = 86400.0
FORMATS = ("png", "pdf")
WELL_STYLES = ("-", "--", "-.", ":")
DEPTH_CMAP = LinearSegmentedColormap.from_list("depth", [(1.0, 0.0, 0.0), (0.0, 0.0, 0.0)])
"""Red (surface) to black (bottom of the fault), the map of :func:`depth_colours`."""
PLAIN_WORDS = {"friction_positive": "the fault opens (friction_positive)"}
"""What a verdict's name means, where the name alone would not say it (figure notes)."""
SAME_PANEL_TOL = 1e-3
"""Where the displacement x2 differs from the slip x1 by at most this fraction of max |x1|
(one pixel), :func:`plot_states` says so in the x2 panel instead of drawing a copy of the slip
panel."""


def fault_depth(params: ParameterSet) -> float:
    """Depth of the fault's bottom edge (m): deepest centre plus half a row spacing."""
    if params.element_z is None:
        return float(params.n)
    z = np.unique(np.round(params.element_z, 6))
    half = 0.5 * float(np.mean(np.diff(z))) if z.size > 1 else float(z[0])
    return float(z[-1] + half)


def depth_colours(params: ParameterSet) -> NDArray[np.float64]:
    """RGB per element, linear in depth from red (z = 0) to black (bottom of the fault).

    Without geometry the element index stands in for depth.
    """
    z = (np.asarray(params.element_z, dtype=float) if params.element_z is not None
         else np.arange(params.n) + 0.5)
    frac = np.clip(z / fault_depth(params), 0.0, 1.0)
    return np.column_stack([1.0 - frac, np.zeros_like(frac), np.zeros_like(frac)])


def depth_colorbar(fig: plt.Figure, ax: plt.Axes | Sequence[plt.Axes], params: ParameterSet
                   ) -> Colorbar:
    """The legend of :func:`depth_colours`: a colorbar beside ``ax``, surface at the top.

    Parameters
    ----------
    fig : Figure
    ax : Axes or sequence of Axes
        The panels whose curves are coloured by depth (the bar takes space from them).
    params : ParameterSet
        Depth in km from 0 to :func:`fault_depth`; without geometry, the element index.
    """
    if params.element_z is None:
        top, label = fault_depth(params), "element index (stands in for depth)"
    else:
        top, label = fault_depth(params) / 1e3, "element depth $z$ [km]"
    bar = fig.colorbar(ScalarMappable(Normalize(0.0, top), DEPTH_CMAP), ax=ax, label=label,
                       fraction=0.04, pad=0.01)
    bar.ax.invert_yaxis()
    return bar


def _well_names(wells: Sequence[int]) -> str:
    """"well 2", "wells 1-4" (consecutive) or "wells 1, 3"; ``wells`` are 0-based."""
    numbers = [w + 1 for w in wells]
    if len(numbers) == 1:
        return f"well {numbers[0]}"
    if numbers == list(range(numbers[0], numbers[-1] + 1)):
        return f"wells {numbers[0]}-{numbers[-1]}"
    return "wells " + ", ".join(map(str, numbers))


def plot_wells(ax: plt.Axes, t: NDArray[np.float64], values: NDArray[np.float64], *,
               unit: str, rel_tol: float = 1e-3, lw: float = 1.2) -> list[list[int]]:
    """One curve per well (column of ``values``), coincident wells drawn once and said so.

    Wells whose curves differ by at most ``rel_tol`` of the largest ``|values|`` everywhere
    (less than a pixel: plotting precision) form a group drawn as one line labelled, e.g.,
    "wells 1-4 (coincide within 1.5e-06 m)"; groups get distinct colours and line styles, the
    first drawn widest so that a later one on top of it stays visible.

    Parameters
    ----------
    ax : Axes
    t : (T,) array
    values : (T, wells) array
    unit : str
        Unit of ``values`` in the labels ("" for none).
    rel_tol : float
        Largest difference, relative to max ``|values|``, at which two wells coincide.
    lw : float
        Line width of the last group drawn (earlier ones are wider).

    Returns
    -------
    list of list of int
        The groups of (0-based) wells, in the order drawn.
    """
    finite = np.where(np.isfinite(values), values, 0.0)
    tol = rel_tol * max(float(np.max(np.abs(finite))), np.finfo(float).tiny)
    groups: list[list[int]] = []
    for j in range(values.shape[1]):
        for group in groups:
            if np.max(np.abs(finite[:, j] - finite[:, group[0]])) <= tol:
                group.append(j)
                break
        else:
            groups.append([j])
    for k, group in enumerate(groups):
        label = _well_names(group)
        if len(group) > 1:
            spread = float(np.max(np.ptp(finite[:, group], axis=1)))
            label += (" (identical)" if spread == 0 else
                      f" (coincide within {spread:.1e} {unit}".rstrip() + ")")
        ax.plot(t, values[:, group[0]], WELL_STYLES[k % len(WELL_STYLES)],
                color=f"C{k}", lw=lw * (1.0 + 0.6 * (len(groups) - 1 - k)), label=label)
    return groups


def _duration(seconds: float) -> str:
    """"3.2 s", "1.5 h" or "2 days"."""
    for unit, size in (("days", DAY), ("h", 3600.0)):
        if seconds >= size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.3g} s"


def plot_clipped(ax: plt.Axes, t: NDArray[np.float64], values: NDArray[np.float64],
                 hold: NDArray[np.float64], keep: NDArray[np.float64], *, unit: str,
                 t_unit: str = "", color: str = "k", lw: float = 0.9, label: str | None = None,
                 quantile: float = 0.005) -> str:
    """Draw spiky curves on an axis that fits their usual range; mark what lies beyond it.

    The axis covers ``keep`` entirely and ``values`` except the ``quantile`` of the time (each
    sample weighted by ``hold``, the time it is held) at either end.  Samples beyond it are
    not drawn as lines running off the axis (a burst of them reads as a solid bar) but as
    triangles on the edge they cross (up at the top, down at the bottom), and the line is
    interrupted there.

    Parameters
    ----------
    ax : Axes
    t : (T,) array
        Abscissa of the samples.
    values : (T, k) array
        One curve per column (NaN: no value).
    hold : (T,) array
        Time in s over which each sample applies (its weight; the note sums it).
    keep : array
        Values the axis must show whole (e.g. the other curves of the panel).
    unit, t_unit : str
        Units of ``values`` and of ``t`` for the returned note (``t_unit`` with its space).
    color, lw, label :
        Line style (``label`` on the first curve only).
    quantile : float
        Time fraction admitted beyond the axis at each end.

    Returns
    -------
    str
        "" when nothing is beyond the axis, else a two-line note for the title: how many
        samples, for how long in all, and the extremes with when they occur.
    """
    finite = np.isfinite(values)
    weights = np.broadcast_to(np.asarray(hold, dtype=float)[:, None], values.shape)[finite]
    flat = values[finite]
    if flat.size == 0:
        return ""
    order = np.argsort(flat)
    cum = np.cumsum(weights[order]) / max(float(weights.sum()), np.finfo(float).tiny)
    lo_q = flat[order][min(np.searchsorted(cum, quantile), flat.size - 1)]
    hi_q = flat[order][min(np.searchsorted(cum, 1.0 - quantile), flat.size - 1)]
    lo, hi = min(float(np.nanmin(keep)), lo_q), max(float(np.nanmax(keep)), hi_q)
    pad = 0.05 * (hi - lo) if hi > lo else 1.0
    lo, hi = lo - pad, hi + pad
    ax.set_ylim(lo, hi)
    below, above = finite & (values < lo), finite & (values > hi)
    for j in range(values.shape[1]):
        ax.plot(t, np.where(below[:, j] | above[:, j], np.nan, values[:, j]), color=color,
                lw=lw, label=label if j == 0 else None)
    for mask, edge, marker in ((above, hi, "^"), (below, lo, "v")):
        rows = np.any(mask, axis=1)
        if rows.any():   # an empty unclipped line would collapse the constrained layout
            ax.plot(t[rows], np.full(int(rows.sum()), edge), ls="none", marker=marker, ms=5,
                    color=color, clip_on=False, zorder=5)
    rows = np.any(below | above, axis=1)
    if not rows.any():
        return ""
    extremes = []
    for mask, sign, name in ((below, 1.0, "min"), (above, -1.0, "max")):
        if mask.any():
            k = np.unravel_index(np.argmin(np.where(mask, sign * values, np.inf)), values.shape)
            extremes.append(f"{name} {values[k]:.3g} {unit} at t = {t[k[0]]:.4g}{t_unit}")
    count = int(rows.sum())
    return (f"{count} sample{'' if count == 1 else 's'} "
            f"({_duration(float(np.sum(hold[rows])))} in all) beyond the axis (triangles)\n"
            + ", ".join(extremes))


def symlog_axis(ax: plt.Axes, values: NDArray[np.float64], *, decades: int = 6,
                max_labels: int = 6) -> float:
    """Symmetric-log y axis over ``decades`` decades below the peak, with readable ticks.

    ``linthresh`` is the power of ten ``decades`` decades below the peak of ``|values|``; the
    negative side is shown only as far as the values go (down to ``-linthresh`` when none is
    below it), and the major ticks are 0 and every n-th decade so that at most ``max_labels``
    are labelled on each side (no crowding around 0).

    Parameters
    ----------
    ax : Axes
    values : array
        The data drawn on ``ax`` (sets the peak and which sides are shown).
    decades : int
        Decades between ``linthresh`` and the peak.
    max_labels : int
        Most decade labels on each side of 0.

    Returns
    -------
    float
        ``linthresh``.
    """
    finite = np.asarray(values, dtype=float)[np.isfinite(values)]
    peak = float(np.max(np.abs(finite))) if finite.size and np.any(finite) else 1.0
    top = math.ceil(math.log10(peak))
    linthresh = 10.0 ** (top - decades)
    ax.set_yscale("symlog", linthresh=linthresh, linscale=1.0)
    negative = finite.size > 0 and float(finite.min()) < -linthresh
    positive = finite.size > 0 and float(finite.max()) > linthresh
    step = math.ceil((decades + 1) / max_labels)
    exponents = range(top, top - decades - 1, -step)
    ticks = [0.0]
    if positive or not negative:
        ticks += [10.0 ** e for e in exponents]
    if negative:
        ticks += [-(10.0 ** e) for e in exponents]
    low = -(10.0 ** top) if negative else -linthresh
    high = 10.0 ** top if positive or not negative else linthresh
    ax.set_ylim(low, high)
    ax.yaxis.set_major_locator(FixedLocator(sorted(ticks)))
    ax.yaxis.set_minor_locator(NullLocator())
    return linthresh


def plot_positive_log(ax: plt.Axes, t: NDArray[np.float64], values: NDArray[np.float64], *,
                      name: str, color: str = "k") -> str:
    """One curve on a log axis whose limits are the data's: the positive values are drawn as
    they are (no floor: a spike does not flatten the rest), the others left out.

    Parameters
    ----------
    ax : Axes
    t, values : (T,) arrays
    name : str
        The quantity's name for the note.
    color : str

    Returns
    -------
    str
        "" when every value is positive, else a note for the panel: how many samples are not
        drawn (a log axis has no 0) and the first time.
    """
    values = np.asarray(values, dtype=float)
    positive = values > 0
    ax.plot(t, np.where(positive, values, np.nan), color=color, marker=".", ms=3)
    ax.set_yscale("log")
    if positive.any():
        low, high = float(values[positive].min()), float(values[positive].max())
        ax.set_ylim(low / 2.0, high * 2.0)
    hidden = np.flatnonzero(~positive)
    if not hidden.size:
        return ""
    return (f"{name} <= 0 at {hidden.size} of {values.size} samples (first t = "
            f"{t[hidden[0]]:.4g}), not drawn on the log axis")


def unconfirmed_note(summary: dict[str, object]) -> str:
    """One line naming the verdicts of ``summary`` that are not confirmed, with the day of the
    first violation where the verdict has one ("" when all are confirmed)."""
    out = []
    for name, v in summary.get("verdicts", {}).items():
        if v.get("verdict") != "confirmed":
            day = v.get("first_violation_day")
            short = name.removeprefix("assumption_")
            out.append(PLAIN_WORDS.get(short, short)
                       + (f" (day {day:.4g})" if isinstance(day, float) else ""))
    if not out:
        return ""
    return f"NOT confirmed on this run ({len(out)}): " + ", ".join(out)


def save(fig: plt.Figure, out_dir: Path, stem: str) -> list[Path]:
    """Write ``stem.png`` and ``stem.pdf`` into ``out_dir`` and close the figure."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in FORMATS:
        path = out_dir / f"{stem}.{ext}"
        fig.savefig(path, dpi=150 if ext == "png" else None, bbox_inches="tight")
        paths.append(path)
    plt.close(fig)
    return paths


def _time_axis(t: NDArray[np.float64], unit: str) -> tuple[NDArray[np.float64], str]:
    if unit == "days":
        return t / DAY, "t [days]"
    return t, "t [s]"


RASTER_VERTICES = 1_000_000
"""Vertices of one panel's curves above which :func:`plot_series` rasterises them in vector
output (a 50 x 50 fault's 2500 curves of ~2000 points made a 33 MB PDF panel that took longer
to write than to draw; the axes, labels and text stay vector)."""


def plot_series(ax: plt.Axes, t: NDArray[np.float64], values: NDArray[np.float64],
                colours: NDArray[np.float64] | Sequence[str], lw: float = 0.8) -> None:
    """One curve per column of ``values`` (time along rows), deepest drawn first; rasterised
    in vector output above ``RASTER_VERTICES`` vertices."""
    raster = values.size > RASTER_VERTICES
    for i in range(values.shape[1] - 1, -1, -1):
        ax.plot(t, values[:, i], color=colours[i], lw=lw, rasterized=raster)


def plot_states(params: ParameterSet, res, out_dir: Path, stem: str, *, unit: str = "s",
                reference: tuple[NDArray[np.float64], NDArray[np.float64],
                                 NDArray[np.float64]] | None = None,
                title: str | None = None) -> list[Path]:
    """Slip, displacement and slip rate per element against time (Figs. x_no and x).

    The curves are coloured by depth (:func:`depth_colours`), with the depth colorbar beside
    the row.

    Parameters
    ----------
    params : ParameterSet
        Gives the depth colours and the equilibrium used for the displacement x2 = u - u*.
    res : SimulationResult
    out_dir, stem : where to write ``stem.png`` / ``stem.pdf``.
    unit : {"s", "days"}
    reference : (t, r, r_dot) or None
        The reference r(t) of eq. (ref) and its rate, drawn dashed in blue on the slip and
        slip-rate panels.
    """
    from experiments.analysis import shifted_state

    t, label = _time_axis(res.t, unit)
    colours = depth_colours(params)
    x1, x2, x3 = shifted_state(params, res.slip, res.displacement, res.velocity)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), constrained_layout=True)
    scale = float(np.max(np.abs(x1), initial=0.0))
    gap = float(np.max(np.abs(x2 - x1), initial=0.0))
    repeats = scale > 0 and gap <= SAME_PANEL_TOL * scale
    for ax, values, name in zip(axes, (x1, x2, x3),
                                ("slip $x_1$ [m]", "displacement $x_2$ [m]",
                                 "slip rate $x_3$ [m/s]"), strict=True):
        if repeats and values is x2:
            ax.text(0.5, 0.5, f"$x_2 = x_1$ to {gap:.2g} m\n(the slip panel, not drawn twice)",
                    ha="center", va="center", transform=ax.transAxes)
            ax.set_xticks([])
            ax.set_yticks([])
        else:
            plot_series(ax, t, values, colours)
        ax.set_xlabel(label)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    depth_colorbar(fig, axes, params)
    if reference is not None:
        tr, r, rdot = reference
        tr, _ = _time_axis(tr, unit)
        axes[0].plot(tr, r, "--", color="tab:blue", lw=1.5, label="$r(t)$")
        axes[2].plot(tr, rdot, "--", color="tab:blue", lw=1.5, label=r"$\dot r(t)$")
        axes[0].legend(loc="upper left")
        axes[2].legend(loc="upper right")
    if title:
        fig.suptitle(title, wrap=True)
    return save(fig, out_dir, stem)
