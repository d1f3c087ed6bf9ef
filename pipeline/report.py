"""Validation plots as PNG files (matplotlib's Agg canvas; no pyplot, no global backend state).

Figures follow the thesis: knee angle against the optical reference over time (Figures 4.4-4.6), and
knee-axis tracking in both sensor frames, component by component (Figures 4.1-4.3).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_COMPONENT_COLOURS = ("tab:red", "tab:green", "tab:blue")


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)
    return path


def plot_angle(
    path: str | Path,
    t_ref: FloatArray,
    angle_ref_deg: FloatArray,
    angle_est_deg: FloatArray,
    *,
    title: str = "Knee angle",
    t_settle_s: float | None = None,
    reference_label: str = "optical reference",
) -> Path:
    """Estimate over the reference (top) and their difference (bottom), one PNG.

    Args:
        path: output PNG.
        t_ref: (M,) s.
        angle_ref_deg: (M,) deg, reference angle (NaN rows are gaps).
        angle_est_deg: (M,) deg, estimate already aligned to the reference rows (sign, lag, offset
            applied); NaN where there is no estimate.
        title: figure title (e.g. trial name and RMSE).
        t_settle_s: draw a vertical line here (start of the settled window).
        reference_label: legend label of the reference (e.g. "simulator truth").
    """
    fig = Figure(figsize=(11, 6))
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    top.plot(t_ref, angle_ref_deg, color="black", lw=1.2, label=reference_label)
    top.plot(t_ref, angle_est_deg, color="tab:orange", lw=1.0, label="IMU estimate")
    top.set_ylabel("knee angle (deg)")
    top.set_title(title)
    top.legend(loc="upper right")
    err = angle_est_deg - angle_ref_deg
    bottom.plot(t_ref, err, color="tab:red", lw=0.8)
    bottom.axhline(0.0, color="grey", lw=0.6)
    # scale the error panel to the settled window so a bad start does not flatten it; say so if clipped
    window = np.isfinite(err) & (t_ref >= (t_settle_s if t_settle_s is not None else -np.inf))
    finite = err[window] if window.any() else err[np.isfinite(err)]
    label = "error (deg)"
    if finite.size:
        lim = max(2.0, float(np.percentile(np.abs(finite), 99.5)) * 1.3)
        bottom.set_ylim(-lim, lim)
        worst = float(np.nanmax(np.abs(err)))
        if worst > lim:
            label = f"error (deg)\nclipped, max {worst:.0f}°"
    bottom.set_ylabel(label)
    bottom.set_xlabel("t (s)")
    if t_settle_s is not None:
        for ax in (top, bottom):
            ax.axvline(t_settle_s, color="grey", ls="--", lw=0.8)
    fig.tight_layout()
    return _save(fig, Path(path))


def plot_axes(
    path: str | Path,
    t: FloatArray,
    j1: FloatArray,
    j2: FloatArray,
    j1_ref: FloatArray,
    j2_ref: FloatArray,
    *,
    err1_deg: FloatArray | None = None,
    err2_deg: FloatArray | None = None,
    converged: BoolArray | None = None,
    title: str = "Knee axis",
    reference_label: str = "optical reference",
) -> Path:
    """Axis components over time in both sensor frames, with the reference as dashed lines.

    The estimate's sign is flipped, row by row, to agree with the reference, because the axis is
    sign-free; that keeps the plot readable across sign switches.

    Args:
        path: output PNG.
        t: (N,) s.
        j1, j2: (N, 3) estimated axis in sensor-1 / sensor-2 coordinates (NaN rows allowed).
        j1_ref, j2_ref: (3,) reference axis in the same frames.
        err1_deg, err2_deg: (N,) axis errors to plot in a third panel (log scale), deg.
        converged: (N,) bool, shaded where the pipeline reports convergence.
        title: figure title.
        reference_label: what the dashed lines are (e.g. "simulator truth").
    """
    with_err = err1_deg is not None or err2_deg is not None
    fig = Figure(figsize=(11, 8 if with_err else 6))
    axes = fig.subplots(3 if with_err else 2, 1, sharex=True)
    for ax, j, jr, name in ((axes[0], j1, j1_ref, "sensor 1"), (axes[1], j2, j2_ref, "sensor 2")):
        flip = np.where((j @ jr < 0.0)[:, None], -1.0, 1.0)
        js = j * flip
        for c, colour in enumerate(_COMPONENT_COLOURS):
            ax.plot(t, js[:, c], color=colour, lw=1.0, label="xyz"[c])
            ax.axhline(jr[c], color=colour, ls="--", lw=0.8)
        ax.set_ylim(-1.05, 1.05)
        ax.set_ylabel(f"axis in {name}")
        ax.legend(loc="upper right", ncols=3)
        if converged is not None and converged.any():
            ax.fill_between(t, -1.05, 1.05, where=converged, color="grey", alpha=0.08, lw=0)
    axes[0].set_title(f"{title} (dashed: {reference_label}; shaded: converged)")
    if with_err:
        ax = axes[2]
        for err, name, colour in ((err1_deg, "sensor 1", "tab:purple"), (err2_deg, "sensor 2", "tab:olive")):
            if err is not None:
                ax.semilogy(t, np.clip(err, 1e-2, None), color=colour, lw=0.9, label=name)
        for level in (2.0, 5.0):
            ax.axhline(level, color="grey", ls=":", lw=0.8)
        ax.set_ylabel("axis error (deg)")
        ax.legend(loc="upper right")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    return _save(fig, Path(path))
