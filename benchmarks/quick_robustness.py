"""Walking under awkward conditions: rates, irregular time, short recordings, disturbed magnetometer.

    .venv/bin/python benchmarks/quick_robustness.py [exercise]

Seeds 0-2; RMSE over the whole recording after removing the mean offset, and for t >= 10 s with the
automatic zero pose (no offset removed).
"""

import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from pipeline import process
from pipeline.simulate import SimParams, simulate

cases: list[dict[str, Any]] = [
    dict(),
    dict(rate_hz=40.0),
    dict(rate_hz=125.0),
    dict(irregular_dt=True),
    dict(mag_disturbance=True),
    dict(mag_heading_offset_deg=40.0),
    dict(mag_heading_offset_deg=150.0),
    dict(duration_s=12.0),
    dict(duration_s=12.0, magnetometer=False),
    dict(rate_hz=40.0, magnetometer=False, irregular_dt=True),
    dict(soft_tissue=True, off_axis_deg=3.0, magnetometer=False),
    dict(mag_rate_hz=25.0),
]
ex: Any = sys.argv[1] if len(sys.argv) > 1 else "walking"
for c in cases:
    out = []
    for seed in range(3):
        sim = simulate(SimParams(exercise=ex, **c), np.random.default_rng(seed))
        tr = sim.truth
        r = process(sim.recording, seed=seed)
        e = r.angle_deg - tr.angle_deg
        out.append(
            (
                np.sqrt(np.mean((e - e.mean()) ** 2)),
                np.sqrt(np.mean(e[tr.t >= 10] ** 2)) if (tr.t >= 10).any() else np.nan,
            )
        )
    o = np.array(out)
    print(f"{c!s:70s} whole(offset removed) {np.round(o[:, 0], 2)}  raw t>=10 {np.round(o[:, 1], 2)}")
