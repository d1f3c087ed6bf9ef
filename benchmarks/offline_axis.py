"""Offline least-squares knee axes against the online particle filter, on simulated soft tissue.

    .venv/bin/python benchmarks/offline_axis.py [exercise] [seeds]

A diagnostic, not a target: how far each measurement model's own optimum lies from the true axis
when the sensors wobble on their segments (the simulator's soft tissue, no off-axis coupling), and
where the online filter ends. Each least-squares fit runs over all moving samples after 3 s, from
12 random starts (the best is kept), with residuals weighted by 1/σ of the filter's rate model:

- `Seel`: ‖g1 × j1‖ − ‖g2 × j2‖ (heading-free);
- `thesis, 9D heading`: eq. 3.5 with the 9D VQF orientations (the magnetometer gives the relative heading);
- `own heading`: eq. 3.5 with the heading that lines up R1 j1 and R2 j2 (what the hybrid filter uses);
- `relative orientation`: R1 j1 = Rz(ψ) R2 j2 with one ψ for all samples (pipeline.axis.relative's
  fit, on the pipeline's orientations; heading-free like the two above, but with one nuisance
  parameter instead of one per sample).

Cells: the worse of the j1 / j2 errors against the true axis, degrees.
"""

import sys
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from pipeline import process
from pipeline import quaternion as quat
from pipeline.axis.filter_state import AxisParams
from pipeline.axis.relative import accumulate_relative, fit_relative, new_relative
from pipeline.simulate import SimParams, simulate

Arr = np.ndarray[Any, np.dtype[np.float64]]


def axes(x: Arr) -> tuple[Arr, Arr]:
    """(θ1, φ1, θ2, φ2) → two unit vectors (3,)."""
    t1, p1, t2, p2 = x
    return (
        np.array([np.cos(p1) * np.sin(t1), np.sin(p1) * np.sin(t1), np.cos(t1)]),
        np.array([np.cos(p2) * np.sin(t2), np.sin(p2) * np.sin(t2), np.cos(t2)]),
    )


def seel(x: Arr, g1: Arr, g2: Arr, w: Arr) -> Arr:
    j1, j2 = axes(x)
    return np.asarray(
        w * (np.linalg.norm(np.cross(g1, j1), axis=1) - np.linalg.norm(np.cross(g2, j2), axis=1))
    )


def thesis(x: Arr, d1: Arr, d2: Arr, w: Arr) -> Arr:
    j1, j2 = axes(x)
    return np.concatenate(
        [w * np.linalg.norm(np.cross(d1, j1), axis=1), w * np.linalg.norm(np.cross(d2, j2), axis=1)]
    )


def own_heading(x: Arr, r1: Arr, r2: Arr, g1: Arr, g2: Arr, w: Arr) -> Arr:
    """Eq. 3.5 in sensor 1's earth frame with sensor 2 turned by each sample's hinge heading (mod π)."""
    j1, j2 = axes(x)
    e1, e2 = r1 @ j1, r2 @ j2
    u1 = np.einsum("nij,nj->ni", r1, g1)
    u2 = np.einsum("nij,nj->ni", r2, g2)
    d = np.arctan2(e1[:, 1], e1[:, 0]) - np.arctan2(e2[:, 1], e2[:, 0])
    best = np.full(len(w), np.inf)
    for b in (0.0, np.pi):
        c, s = np.cos(d + b), np.sin(d + b)
        v = np.stack([c * u2[:, 0] - s * u2[:, 1], s * u2[:, 0] + c * u2[:, 1], u2[:, 2]], 1)
        f = np.stack([c * e2[:, 0] - s * e2[:, 1], s * e2[:, 0] + c * e2[:, 1], e2[:, 2]], 1)
        rel = u1 - v
        best = np.minimum(
            best,
            np.linalg.norm(np.cross(rel, e1), axis=1) ** 2 + np.linalg.norm(np.cross(rel, f), axis=1) ** 2,
        )
    return np.asarray(w * np.sqrt(best))


def error_deg(j1: Arr, j2: Arr, t1: Arr, t2: Arr) -> float:
    """The worse of the two axis errors (deg), either sign of each axis."""
    worse_cos = min(abs(float(j1 @ t1)), abs(float(j2 @ t2)), 1.0)
    return float(np.degrees(np.arccos(worse_cos)))


def main() -> None:
    exercise: Any = sys.argv[1] if len(sys.argv) > 1 else "squats"
    n_seeds = int(sys.argv[2]) if len(sys.argv) > 2 else 4
    ap = AxisParams()
    starts = np.random.default_rng(0)
    print(f"# Offline axes, {exercise}, soft tissue, 9D (worse of j1/j2 error, deg)\n")
    print(
        "| seed | Seel LS | thesis LS, 9D heading | own-heading LS | relative orientation | particle filter, end |"
    )
    print("|---|---|---|---|---|---|")
    for seed in range(n_seeds):
        sim = simulate(SimParams(exercise=exercise, soft_tissue=True), np.random.default_rng(seed))
        rec, tr = sim.recording, sim.truth
        result = process(rec, seed=seed)
        r1, r2 = quat.to_matrix(result.q1), quat.to_matrix(result.q2)
        g1, g2 = rec.gyr1, rec.gyr2
        d1 = g1 - np.einsum("nji,njk,nk->ni", r1, r2, g2)
        d2 = g2 - np.einsum("nji,njk,nk->ni", r2, r1, g1)
        m = tr.moving & (rec.t > 3.0)
        rate = 0.5 * (np.linalg.norm(g1, axis=1) + np.linalg.norm(g2, axis=1))
        w = 1.0 / np.sqrt(ap.sigma0_rad_s**2 + (ap.kappa * rate[m]) ** 2)
        cells = []
        for fun, args in (
            (seel, (g1[m], g2[m], w)),
            (thesis, (d1[m], d2[m], w)),
            (own_heading, (r1[m], r2[m], g1[m], g2[m], w)),
        ):
            best = None
            for _ in range(12):
                x0 = starts.uniform([0, -np.pi, 0, -np.pi], [np.pi, np.pi, np.pi, np.pi])
                fit = least_squares(fun, x0, args=args)
                if best is None or fit.cost < best.cost:
                    best = fit
            assert best is not None
            j1, j2 = axes(best.x)
            cells.append(error_deg(j1, j2, tr.j1[-1], tr.j2[-1]))
        rel = new_relative()
        for k in np.flatnonzero(m):
            accumulate_relative(rel, r1[k], r2[k], 1.0, 0.0)
        f1, f2 = np.zeros(3), np.zeros(3)
        fit_relative(rel, f1, f2, np.zeros(3))
        cells.append(error_deg(f1, f2, tr.j1[-1], tr.j2[-1]))
        cells.append(error_deg(result.j1[-1], result.j2[-1], tr.j1[-1], tr.j2[-1]))
        print(f"| {seed} | " + " | ".join(f"{c:.1f}" for c in cells) + " |", flush=True)


if __name__ == "__main__":
    main()
