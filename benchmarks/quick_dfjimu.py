"""Quick real-hinge check: default pipeline on the 5 dfjimu trials (whole-trial and t >= 10 s RMSE).

    .venv/bin/python benchmarks/quick_dfjimu.py [field=value ...]   e.g. model=thesis n_particles=500

RMSE after the best constant offset (mean), sign and lag (±3 samples). Needs ../shared/data
(or KNEE_SHARED_DATA); the full harness is benchmarks/accuracy.py.
"""

import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from pipeline import PipelineParams, process
from pipeline.recording import read_csv

D = str(Path(os.environ.get("KNEE_SHARED_DATA", ROOT.parent / "shared" / "data")) / "dfjimu_hinge") + "/"
if not Path(D).is_dir():
    sys.exit(f"skipped: {D} not found (set KNEE_SHARED_DATA)")


def rmse_best(est: Any, t: Any, gt_t: Any, gt: Any, tmin: float = 0.0) -> tuple[float, int, int]:
    best: tuple[float, int, int] | None = None
    for lag in range(-3, 4):
        idx = np.searchsorted(t, gt_t) + lag
        ok = (idx >= 0) & (idx < len(t)) & (gt_t >= tmin)
        for sgn in (1, -1):
            e = sgn * est[idx[ok]] - gt[ok]
            e = (e + 180) % 360 - 180
            e = e - np.mean(e)  # offset
            r = np.sqrt(np.mean(e**2))
            if best is None or r < best[0]:
                best = (float(r), lag, sgn)
    assert best is not None
    return best


kw = dict(a.split("=") for a in sys.argv[1:])
fields: dict[str, Any] = {k: (int(v) if v.isdigit() else v) for k, v in kw.items()}
params = PipelineParams(**fields)
res_all = []
for k in range(1, 6):
    rec = read_csv(D + f"data_1D_0{k}.csv")
    gt = np.loadtxt(D + f"data_1D_0{k}.gt.csv", delimiter=",", skiprows=1)
    t0 = time.perf_counter()
    r = process(rec, params, seed=0)
    el = time.perf_counter() - t0
    a = rmse_best(r.angle_deg, r.t, gt[:, 0], gt[:, 1])
    b = rmse_best(r.angle_deg, r.t, gt[:, 0], gt[:, 1], 10.0)
    conv = r.t[np.argmax(r.converged)] if r.converged.any() else np.nan
    res_all.append((a[0], b[0]))
    print(
        f"trial {k}: whole {a[0]:.2f} (lag {a[1]}, sign {a[2]}) t>=10 {b[0]:.2f}  conv@{conv:.1f}s"
        f"  j1 {np.round(r.j1[-1], 3)} j2 {np.round(r.j2[-1], 3)} reinit {r.summary.reinitialisations}"
        f" {el * 1e6 / len(rec):.1f}us/sample"
    )
print("median whole {:.2f}  t>=10 {:.2f}".format(*tuple(np.median(np.array(res_all), axis=0))))
