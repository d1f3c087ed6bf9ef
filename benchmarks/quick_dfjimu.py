"""Quick real-hinge check: default pipeline on the 5 dfjimu trials (whole-trial and t >= 10 s RMSE).

    .venv/bin/python benchmarks/quick_dfjimu.py [field=value ...]   e.g. model=thesis n_particles=500

Same metric as benchmarks/accuracy.py (``pipeline.validation.compare_angles``: best sign, lag ±3
samples and constant offset), seed 0, without the glitch-row removal of trial 01. Needs
../shared/data (or KNEE_SHARED_DATA).
"""

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.machine import shared_data
from pipeline import PipelineParams, process
from pipeline.recording import read_csv
from pipeline.validation import compare_angles

D = shared_data() / "dfjimu_hinge"
if not D.is_dir():
    sys.exit(f"skipped: {D} not found (set KNEE_SHARED_DATA)")
fields: dict[str, Any] = {
    k: (int(v) if v.isdigit() else v) for k, v in (a.split("=", 1) for a in sys.argv[1:])
}
params = PipelineParams(**fields)
res_all = []
for k in range(1, 6):
    rec = read_csv(D / f"data_1D_0{k}.csv")
    gt = np.loadtxt(D / f"data_1D_0{k}.gt.csv", delimiter=",", skiprows=1)
    t0 = time.perf_counter()
    r = process(rec, params, seed=0)
    el = time.perf_counter() - t0
    whole = compare_angles(r.t, r.angle_deg, gt[:, 0], gt[:, 1])
    late = compare_angles(r.t, r.angle_deg, gt[:, 0], gt[:, 1], t_min=10.0)
    conv = r.t[np.argmax(r.converged)] if r.converged.any() else np.nan
    res_all.append((whole.rmse_deg, late.rmse_deg))
    print(
        f"trial {k}: whole {whole.rmse_deg:.2f} (lag {whole.lag_samples}, sign {whole.sign}) "
        f"t>=10 {late.rmse_deg:.2f}  conv@{conv:.1f}s  j1 {np.round(r.j1[-1], 3)} j2 {np.round(r.j2[-1], 3)} "
        f"reinit {r.summary.reinitialisations} {el * 1e6 / len(rec):.1f}us/sample"
    )
med = np.median(np.array(res_all), axis=0)
print(f"median whole {med[0]:.2f}  t>=10 {med[1]:.2f}")
