"""Short recordings: the axis must converge within seconds, and the whole recording is scored.

    .venv/bin/python benchmarks/short_recordings.py [--seeds 10] [--mountings 4]

1. Simulator, 12 s (2 s standing still, then 10 s of motion): 12 cases (walking, squats, seated knee
   extensions, free leg motion; 9D and 6D; soft tissue + 4° off-axis or ideal), seeds 0..N-1 (the same
   seed for the recording and the pipeline). Whole-recording angle RMSE after removing the mean
   offset, deg: mean over seeds, then every seed.
2. Simulator, 10 s recorded from the first step (no standing still, so the zero is the first
   pose): walking, squats and free motion, 6D with soft tissue + 3° off-axis, 9D with it, and 6D
   ideal; seeds 0..N-1. Same metric. (Not the seated extensions: from the first sample their
   protocol stands, sits down and rests seated, and the automatic zero takes that first still
   period, by design: the zero button exists.)
3. The real hinge (dfjimu, 6D), first 10 s of each trial, as a 10 s recording would score: 5 trials ×
   N seeds as recorded, and 5 trials × M random sensor mountings × 2 seeds
   (``benchmarks.accuracy.remount``). Same metric as ``benchmarks/accuracy.py`` (best sign, lag and
   offset). Skipped when ../shared/data is absent (or set KNEE_SHARED_DATA).

Prints one line per case and the summary; nothing is written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.accuracy import remount
from benchmarks.machine import shared_data
from pipeline import process
from pipeline.recording import read_csv
from pipeline.simulate import SimParams, simulate
from pipeline.validation import compare_angles, load_reference, validate

SOFT = dict(soft_tissue=True, off_axis_deg=4.0)
CASES: list[tuple[str, dict[str, Any]]] = [
    (f"{name} {'9D' if mag else '6D'}{' soft tissue' if soft else ''}", dict(exercise=ex, magnetometer=mag, **(SOFT if soft else {})))
    for soft in (True, False)
    for ex, name in (("walking", "walking"), ("squats", "squats"), ("knee_extension", "extension"), ("free", "free"))
    for mag in ((True, False) if soft else (False,))
]  # fmt: skip


def simulator(seeds: int) -> float:
    means = []
    for name, kw in CASES:
        rmse = []
        for seed in range(seeds):
            sim = simulate(SimParams(duration_s=12.0, **kw), np.random.default_rng(seed))
            r = process(sim.recording, seed=seed)
            e = r.angle_deg - sim.truth.angle_deg
            rmse.append(float(np.sqrt(np.mean((e - e.mean()) ** 2))))
        means.append(float(np.mean(rmse)))
        print(f"{name:28s} {means[-1]:6.2f}  [{' '.join(f'{x:.1f}' for x in rmse)}]", flush=True)
    print(f"simulator, mean over cases: {np.mean(means):.2f}°")
    return float(np.mean(means))


FIRST_STEP_SOFT = dict(soft_tissue=True, off_axis_deg=3.0)
FIRST_STEP: list[tuple[str, dict[str, Any]]] = [
    (f"{name} {setup}", dict(exercise=ex, stand_still_s=0.0, duration_s=10.0, **kw))
    for ex, name in (("walking", "walking"), ("squats", "squats"), ("free", "free"))
    for setup, kw in (
        ("6D soft tissue", dict(magnetometer=False, **FIRST_STEP_SOFT)),
        ("9D soft tissue", FIRST_STEP_SOFT),
        ("6D", dict(magnetometer=False)),
    )
]  # fmt: skip


def from_the_first_step(seeds: int) -> None:
    for name, kw in FIRST_STEP:
        rmse = []
        for seed in range(seeds):
            sim = simulate(SimParams(**kw), np.random.default_rng(seed))
            r = process(sim.recording, seed=seed)
            e = r.angle_deg - sim.truth.angle_deg
            rmse.append(float(np.sqrt(np.mean((e - e.mean()) ** 2))))
        print(
            f"from the first step, {name:24s} {np.mean(rmse):6.2f}  [{' '.join(f'{x:.1f}' for x in rmse)}]",
            flush=True,
        )


def _first10(rec: Any, ref: Any, seed: int) -> float:
    r = process(rec, seed=seed)
    rep = validate(rec, ref, r, name="x", t_settle_s=10.0)
    first = np.where(rep.truth.t < rep.truth.t[0] + 10.0, rep.truth.angle_deg, np.nan)
    return float(compare_angles(r.t, r.angle_deg, rep.truth.t, first).rmse_deg)


def _summary(x: list[float]) -> str:
    a = np.array(x)
    return f"median {np.median(a):.2f} mean {a.mean():.2f} p90 {np.percentile(a, 90):.2f} max {a.max():.2f}"


def hinge(seeds: int, mountings: int) -> None:
    d = shared_data() / "dfjimu_hinge"
    if not d.is_dir():
        print(f"dfjimu skipped: {d} not found (set KNEE_SHARED_DATA)")
        return
    as_recorded, mounted = [], []
    for k in range(1, 6):
        rec = read_csv(d / f"data_1D_0{k}.csv")
        ref = load_reference(d / f"data_1D_0{k}.gt_quat.csv")
        as_recorded += [_first10(rec, ref, s) for s in range(seeds)]
        for m in range(mountings):
            rots = Rotation.random(2, random_state=100 * k + m).as_matrix()
            moved = remount(rec, rots[0], rots[1])
            mounted += [_first10(moved, ref, s) for s in range(2)]
    print(f"dfjimu first 10 s, as recorded ({len(as_recorded)} runs): {_summary(as_recorded)}")
    print(f"dfjimu first 10 s, mounted at random ({len(mounted)} runs): {_summary(mounted)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--mountings", type=int, default=4)
    args = parser.parse_args()
    simulator(args.seeds)
    from_the_first_step(args.seeds)
    hinge(args.seeds, args.mountings)


if __name__ == "__main__":
    main()
