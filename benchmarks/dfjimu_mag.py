"""The real hinge with magnetometers: 9D on real motion, clean and disturbed.

    .venv/bin/python benchmarks/dfjimu_mag.py

dfjimu has no magnetometer. Its optical reference gives each IMU's orientation in the optical frame,
so the readings a magnetometer fixed to the IMU would have given are m_n = R_nᵀ B (B: 49 µT at a 60°
dip, "up" taken from the first 50 rows' accelerometer through R_1; row k from optical row k − 1,
since the IMU lags the optics by a sample; 0.5 µT of white noise, ``default_rng(trial)``). The
gyroscope and accelerometer rows stay as recorded. Conditions:

- ``6D``: as recorded, no magnetometer (the baseline every other benchmark uses);
- ``9D``: the synthetic readings on both sensors;
- ``9D, field turned at sensor 2``: from 15 s to 35 s the field at sensor 2 is turned by 45° about
  the vertical (2 s ramps), its norm and dip unchanged (iron beside one segment: only the hinge can
  tell);
- ``9D, 20 µT offset on sensor 1``: a constant offset (41 % of the field; a magnet in the strap);
- ``9D, sensor 2 in AK8963 axes``: the shank's readings with x and y swapped and z reversed (an
  MPU-9250 whose magnetometer axes were not aligned).

Each trial as recorded and mounted at random (``Rotation.random(2, random_state=100·trial)``, all
three sensors of an IMU turned together), seed 0; same metric as ``benchmarks/accuracy.py`` (best
sign, lag ±3 samples and offset; glitch rows of trial 01 left out by its ``.gt.csv``). Prints one
line per run and a median per condition; nothing is written. Needs ../shared/data (or
KNEE_SHARED_DATA).
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.accuracy import remount
from benchmarks.machine import shared_data
from pipeline import process
from pipeline.recording import Recording, read_csv
from pipeline.validation import compare_angles

FIELD_UT = 49.0
DIP_DEG = 60.0
NOISE_UT = 0.5
#: AK8963 readings in MPU-9250 gyroscope axes: (y, x, −z)
AK8963 = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
CONDITIONS = (
    "6D",
    "9D",
    "9D, field turned at sensor 2",
    "9D, 20 µT offset on sensor 1",
    "9D, sensor 2 in AK8963 axes",
)


def with_magnetometers(rec: Recording, quat: np.ndarray, condition: str, seed: int) -> Recording:
    """The recording with synthetic magnetometer readings (see the module docstring).

    quat: (N, 8) optical q1, q2 (wxyz, IMU → optical frame), one row per recording row.
    """
    if condition == "6D":
        return rec
    r1 = Rotation.from_quat(quat[:, [1, 2, 3, 0]]).as_matrix()
    r2 = Rotation.from_quat(quat[:, [5, 6, 7, 4]]).as_matrix()
    up = np.einsum("nij,nj->ni", r1[:50], rec.acc1[:50]).mean(axis=0)
    up /= np.linalg.norm(up)
    north = np.cross(up, [0.0, 0.0, 1.0]) if abs(up[2]) < 0.9 else np.cross(up, [1.0, 0.0, 0.0])
    north /= np.linalg.norm(north)
    dip = np.radians(DIP_DEG)
    field = FIELD_UT * (np.cos(dip) * north - np.sin(dip) * up)
    # the IMU lags the optics by a sample: its row k saw the optical pose of row k − 1
    r1 = np.concatenate([r1[:1], r1[:-1]])
    r2 = np.concatenate([r2[:1], r2[:-1]])
    fields = np.tile(field, (len(rec), 1))
    if condition == "9D, field turned at sensor 2":
        w = np.clip(np.minimum(rec.t - 15.0, 35.0 - rec.t) / 2.0, 0.0, 1.0)
        turned = Rotation.from_rotvec(np.radians(45.0) * w[:, None] * up).apply(field)
        m2 = np.einsum("nji,nj->ni", r2, turned)
    else:
        m2 = np.einsum("nji,j->ni", r2, field)
    m1 = np.einsum("nji,nj->ni", r1, fields)
    rng = np.random.default_rng(seed)
    m1 = m1 + rng.normal(0.0, NOISE_UT, m1.shape)
    m2 = m2 + rng.normal(0.0, NOISE_UT, m2.shape)
    if condition == "9D, 20 µT offset on sensor 1":
        m1 = m1 + 20.0 * np.array([0.6, -0.64, 0.48])
    if condition == "9D, sensor 2 in AK8963 axes":
        m2 = m2 @ AK8963.T
    return replace(rec, mag1=m1, mag2=m2)


def main() -> None:
    base = shared_data() / "dfjimu_hinge"
    if not (base / "data_1D_01.csv").exists():
        sys.exit(f"skipped: {base} not found (set KNEE_SHARED_DATA)")
    scores: dict[str, list[tuple[float, float, float]]] = {c: [] for c in CONDITIONS}
    for k in range(1, 6):
        rec = read_csv(base / f"data_1D_0{k}.csv")
        gt = np.loadtxt(base / f"data_1D_0{k}.gt.csv", delimiter=",", skiprows=1)
        quat = np.loadtxt(base / f"data_1D_0{k}.gt_quat.csv", delimiter=",", skiprows=1)[:, 1:]
        assert quat.shape[0] == len(rec)
        early = np.where(gt[:, 0] < gt[0, 0] + 10.0, gt[:, 1], np.nan)
        rot = Rotation.random(2, random_state=100 * k).as_matrix()
        for condition in CONDITIONS:
            r9 = with_magnetometers(rec, quat, condition, seed=k)
            for mounted in (False, True):
                r = r9
                if mounted:
                    r = remount(r9, rot[0], rot[1])
                    if r9.mag1 is not None and r9.mag2 is not None:
                        r = replace(r, mag1=r9.mag1 @ rot[0].T, mag2=r9.mag2 @ rot[1].T)
                res = process(r, seed=0)
                whole = compare_angles(res.t, res.angle_deg, gt[:, 0], gt[:, 1]).rmse_deg
                first = compare_angles(res.t, res.angle_deg, gt[:, 0], early).rmse_deg
                late = compare_angles(res.t, res.angle_deg, gt[:, 0], gt[:, 1], t_min=10.0).rmse_deg
                scores[condition].append((whole, first, late))
                mags = res.summary.magnetometer or "-"
                print(
                    f"trial {k} {'mounted ' if mounted else 'recorded'} {condition:30s} whole {whole:5.2f} "
                    f"first 10 s {first:5.2f} t≥10 s {late:5.2f}  magnetometers: {mags}",
                    flush=True,
                )
    print("\n| condition | whole | first 10 s | t ≥ 10 s |\n|---|---|---|---|")
    for condition in CONDITIONS:
        med = np.median(np.asarray(scores[condition]), axis=0)
        print(f"| {condition} | {med[0]:.2f} | {med[1]:.2f} | {med[2]:.2f} |")


if __name__ == "__main__":
    main()
