"""Off-axis knee rotation (a screw-home rotation coupled to flexion) over many seeds.

    .venv/bin/python benchmarks/off_axis_sweep.py [--seeds 12] [exercise ...]

A human knee is no ideal hinge: the tibia turns and tilts a little as the knee flexes (in the
simulator ``off_axis_deg``: ab/adduction and internal/external rotation, that many degrees at 90°
flexion). For each exercise (walking, squats, seated knee extensions by default) and each condition
(ideal; soft tissue + 8° off-axis; soft tissue + 15° off-axis), 9D and 6D, seeds 0..N-1 (the same
seed for the recording and the pipeline): RMSE for t >= 10 s with the automatic zero pose, no offset
removed, deg, every seed and the mean. A mirrored or wrong-branch reading shows as a value far above
the others.

Prints one line per case; nothing is written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, cast, get_args

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline import process
from pipeline.sim.params import Exercise
from pipeline.simulate import SimParams, simulate

CONDITIONS: dict[str, dict[str, Any]] = {
    "ideal": {},
    "soft tissue + 8° off-axis": dict(soft_tissue=True, off_axis_deg=8.0),
    "soft tissue + 15° off-axis": dict(soft_tissue=True, off_axis_deg=15.0),
}


def late_rmse(exercise: str, condition: dict[str, Any], magnetometer: bool, seed: int) -> float:
    """RMSE (deg) for t >= 10 s of one simulated recording, automatic zero, nothing removed."""
    params = SimParams(exercise=cast(Exercise, exercise), magnetometer=magnetometer, **condition)
    sim = simulate(params, np.random.default_rng(seed))
    err = process(sim.recording, seed=seed).angle_deg - sim.truth.angle_deg
    return float(np.sqrt(np.mean(err[sim.truth.t >= 10.0] ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("exercises", nargs="*", default=["walking", "squats", "knee_extension"])
    args = ap.parse_args()
    unknown = set(args.exercises) - set(get_args(Exercise))
    if unknown:
        ap.error(f"unknown exercise(s) {sorted(unknown)}; choose from {get_args(Exercise)}")
    for exercise in args.exercises:
        for name, condition in CONDITIONS.items():
            for magnetometer in (True, False):
                row = [late_rmse(exercise, condition, magnetometer, s) for s in range(args.seeds)]
                label = f"{exercise} {'9D' if magnetometer else '6D'} {name}"
                cells = " ".join(f"{v:.2f}" for v in row)
                print(f"{label:45s} mean {np.mean(row):6.2f}  [{cells}]", flush=True)


if __name__ == "__main__":
    main()
