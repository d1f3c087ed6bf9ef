"""Quick simulator grid: default pipeline, seeds 0 and 1, angle RMSE t >= 10 s and axis error at 12 s.

.venv/bin/python benchmarks/quick_simulator.py [field=value ...]
"""

import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from pipeline import PipelineParams, process
from pipeline.simulate import SimParams, simulate


def axerr(j: Any, jt: Any) -> Any:
    return np.degrees(np.arccos(np.clip(np.abs(np.sum(j * jt, axis=1)), 0, 1)))


cases: list[dict[str, Any]] = [
    dict(exercise=e, magnetometer=m)
    for e in ("squats", "walking", "knee_extension", "free")
    for m in (True, False)
]
cases += [
    dict(exercise="walking", soft_tissue=True, off_axis_deg=4.0),
    dict(exercise="walking", slip_at_s=30.0, duration_s=60.0),
]
extra: dict[str, Any] = dict(a.split("=") for a in sys.argv[1:])
pp = PipelineParams(**extra)
for c in cases:
    out = []
    for seed in range(2):
        sim = simulate(SimParams(**c), np.random.default_rng(seed))
        r = process(sim.recording, pp, seed=seed)
        tr = sim.truth
        e = r.angle_deg - tr.angle_deg
        late = tr.t >= tr.t[0] + 10
        rm_late = np.sqrt(np.mean((e[late] - np.mean(e[late])) ** 2))
        rm_late0 = np.sqrt(np.mean(e[late] ** 2))
        a1 = axerr(r.j1, tr.j1)
        a2 = axerr(r.j2, tr.j2)
        i10 = np.searchsorted(tr.t, tr.t[0] + 12)
        out.append((rm_late, rm_late0, a1[i10], a2[i10], r.summary.reinitialisations, len(tr.t) / 100))
    o = np.array(out)
    print(
        c,
        "rmse(t>=10, offset removed) {}  no-offset {}  ax1@12s {} ax2@12s {} reinit {} dur {:.0f}".format(
            *tuple([np.round(o[:, i], 2) for i in range(5)] + [o[0, 5]])
        ),
    )
