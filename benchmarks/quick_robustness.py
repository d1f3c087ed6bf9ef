"""Walking under awkward conditions: rates, irregular time, short recordings, disturbed magnetometer.

    .venv/bin/python benchmarks/quick_robustness.py [exercise]

Seeds 0-2; RMSE over the whole recording after removing the mean offset, and for t >= 10 s with the
automatic zero pose (no offset removed). Rows with ``drop`` lose that share of their rows at random
(true times kept: dropped packets; with ``burst``, whole packets); ``stamp_jitter`` moves each timestamp by up to ± that share of
the period while the samples stay regular (stamped by a host or microcontroller as it reads them:
``pipeline.jitter_clock`` rebuilds the clock; ``irregular_dt`` is the other case, samples taken at
irregular times and stamped right); ``live`` feeds the samples one by one
to a pipeline left at the nominal 100 Hz (a serial bridge that does not say its rate); ``clock``
adds that many seconds to every timestamp (a file stamped with the Unix time); ``burst`` stamps the
samples as a host receiving them in packets of that many would (all of a packet within a millisecond,
at the time its last sample was taken). ``mag_axes`` passes the magnetometer readings of the sensors
it names ("2": the shank's, "12": both) in the axes of an MPU-9250's AK8963 (x and y swapped, z
reversed against the gyroscope's; ``pipeline.mag_frame``); ``mag_offset_ut`` adds a constant offset
of that many µT to each sensor's readings (the field is 49 µT). ``gyro_bias_rad_s=0.05`` gives each
gyroscope axis a constant offset of std 2.9°/s (uncalibrated consumer gyroscopes; the simulator's
default is 0.57°/s; ``pipeline.gyro_offset``). ``gyro_limit_dps`` reads both
gyroscopes as 16-bit ones of that range (±250°/s: the MPU-9250's default; the shank's swing reaches
437°/s in walking: ``pipeline.gyro_saturation``). Uncalibrated or unsynchronised sensors (the
pipeline does not estimate these; measured to say what a rig must provide): ``desync_ms`` reads
sensor 2 that many ms late (its rows linearly interpolated at t − desync; two IMUs on separate
clocks or links), ``gyro_scale_pct`` / ``acc_scale_pct`` give each axis of each sensor a
sensitivity error drawn uniformly within ± that share, ``acc_bias_m_s2`` a constant offset of that
size in a random direction per sensor (an uncalibrated MEMS accelerometer: the MPU-9250 allows
±0.8 m/s² on x and y; the stillness test follows each accelerometer's norm at rest, so the offset
no longer hides the standing start, but the tilt it gives the orientation stays). ``off_axis_deg=15`` is
a knee's screw-home rotation at its large end (15° at 90° flexion). ``heel_strike_g`` only
acts in walking (the other exercises have no foot contacts: their row repeats the soft-tissue one).
"""

import dataclasses
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from pipeline import KneePipeline, PipelineParams, process
from pipeline.recording import Recording
from pipeline.simulate import SimParams, simulate

TRANSFORMS = (
    "drop", "stamp_jitter", "live", "clock", "burst", "mag_axes", "mag_offset_ut", "gyro_limit_dps",
    "desync_ms", "gyro_scale_pct", "acc_scale_pct", "acc_bias_m_s2",
)  # fmt: skip
#: AK8963 readings in MPU-9250 gyroscope axes: (y, x, −z)
AK8963 = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def perturbed(rec: Recording, c: dict[str, Any], seed: int) -> tuple[Recording, np.ndarray]:
    """The recording as the pipeline gets it, and which of the simulated rows it keeps."""
    rng = np.random.default_rng(1000 + seed)
    keep = np.ones(len(rec), dtype=bool)
    b = int(c.get("burst", 1))
    packet = np.arange(len(rec)) // b
    if "drop" in c:
        # samples are lost one by one, or with ``burst`` whole packets at a time
        keep = (rng.random(int(packet[-1]) + 1) >= c["drop"])[packet]
        keep[0] = True
    out = rec.rows(keep)
    if "stamp_jitter" in c:
        period = float(np.median(np.diff(out.t)))
        t = out.t + rng.uniform(-c["stamp_jitter"], c["stamp_jitter"], len(out)) * period
        out = dataclasses.replace(out, t=t)
    if "burst" in c:
        # host arrival stamps: the ``burst`` samples of a packet arrive together, stamped 0.1 ms
        # apart, when its last sample was taken (a BLE or USB link that packs samples into packets)
        ends = np.minimum(packet * b + b - 1, len(rec) - 1)[keep]
        out = dataclasses.replace(out, t=rec.t[ends] + (np.arange(len(rec)) % b)[keep] * 1e-4)
    if "clock" in c:
        out = dataclasses.replace(out, t=out.t + c["clock"])
    if "mag_axes" in c:
        assert out.mag1 is not None and out.mag2 is not None
        m1 = out.mag1 @ AK8963.T if "1" in c["mag_axes"] else out.mag1
        m2 = out.mag2 @ AK8963.T if "2" in c["mag_axes"] else out.mag2
        out = dataclasses.replace(out, mag1=m1, mag2=m2)
    if "mag_offset_ut" in c:
        # a constant offset in each sensor's readings (a magnet in the strap, an uncalibrated hard
        # iron), in a fixed direction per sensor, |offset| = mag_offset_ut (the field is 49 µT)
        assert out.mag1 is not None and out.mag2 is not None
        u = np.array([[-0.7, 0.55, 0.45], [0.85, -0.35, 0.4]])
        u = c["mag_offset_ut"] * u / np.linalg.norm(u, axis=1, keepdims=True)
        out = dataclasses.replace(out, mag1=out.mag1 + u[0], mag2=out.mag2 + u[1])
    if "gyro_limit_dps" in c:
        lim = c["gyro_limit_dps"]
        out = dataclasses.replace(out, gyr1=int16_gyro(out.gyr1, lim), gyr2=int16_gyro(out.gyr2, lim))
    if "desync_ms" in c:
        late = c["desync_ms"] * 1e-3
        out = dataclasses.replace(
            out, gyr2=late_rows(out.t, out.gyr2, late), acc2=late_rows(out.t, out.acc2, late),
            mag2=None if out.mag2 is None else late_rows(out.t, out.mag2, late),
        )  # fmt: skip
    cal = np.random.default_rng(500 + seed)
    for key, field in (("gyro_scale_pct", "gyr"), ("acc_scale_pct", "acc")):
        if key in c:
            s = 1.0 + cal.uniform(-1.0, 1.0, (2, 3)) * c[key] / 100.0
            out = dataclasses.replace(
                out,
                **{
                    f"{field}1": getattr(out, f"{field}1") * s[0],
                    f"{field}2": getattr(out, f"{field}2") * s[1],
                },
            )
    if "acc_bias_m_s2" in c:
        u = cal.normal(size=(2, 3))
        b = c["acc_bias_m_s2"] * u / np.linalg.norm(u, axis=1, keepdims=True)
        out = dataclasses.replace(out, acc1=out.acc1 + b[0], acc2=out.acc2 + b[1])
    return out, keep


def late_rows(t: np.ndarray, x: np.ndarray, late_s: float) -> np.ndarray:
    """Readings x (N, 3) at times t (N,) as a sensor reads them ``late_s`` late: row k holds the
    value at t_k − late_s (linear interpolation; the first rows repeat the first reading)."""
    return np.stack([np.interp(t - late_s, t, x[:, i]) for i in range(3)], axis=1)


def int16_gyro(g: np.ndarray, limit_dps: float) -> np.ndarray:
    """Rates g (N, 3) rad/s as a 16-bit gyroscope of range ±limit_dps °/s reads them: quantised to
    its counts and stuck at −32768 and 32767 beyond the range."""
    lsb = np.radians(limit_dps) / 32768.0
    counts: np.ndarray = np.clip(np.round(g / lsb), -32768, 32767)
    read: np.ndarray = counts * lsb
    return read


def run(rec: Recording, c: dict[str, Any], seed: int) -> np.ndarray:
    if c.get("live"):
        pipe = KneePipeline(PipelineParams(), rng=np.random.default_rng(seed))
        return np.array([pipe.update(rec.sample(k)).angle_deg for k in range(len(rec))])
    return process(rec, seed=seed).angle_deg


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
    dict(drop=0.05),
    dict(drop=0.05, magnetometer=False),
    dict(stamp_jitter=0.15, rate_hz=40.0),
    dict(stamp_jitter=0.15, rate_hz=40.0, magnetometer=False),
    dict(stamp_jitter=0.3),
    dict(irregular_dt=True, rate_hz=40.0),
    dict(live=True, rate_hz=40.0),
    dict(live=True, rate_hz=40.0, magnetometer=False),
    dict(clock=1.7e9),
    dict(stand_still_s=0.0),
    dict(stand_still_s=0.0, magnetometer=False),
    dict(heel_strike_g=4.0, soft_tissue=True, off_axis_deg=3.0, magnetometer=False),
    dict(burst=4),
    dict(burst=8, magnetometer=False),
    dict(burst=4, drop=0.05, magnetometer=False),
    dict(burst=2, rate_hz=40.0, live=True),
    dict(mag_axes="2", soft_tissue=True, off_axis_deg=3.0),
    dict(mag_axes="12", soft_tissue=True, off_axis_deg=3.0),
    dict(mag_offset_ut=30.0, soft_tissue=True, off_axis_deg=3.0),
    dict(gyro_bias_rad_s=0.05, soft_tissue=True, off_axis_deg=3.0),
    dict(gyro_bias_rad_s=0.05, soft_tissue=True, off_axis_deg=3.0, magnetometer=False),
    dict(gyro_limit_dps=250.0),
    dict(gyro_limit_dps=250.0, magnetometer=False),
    dict(gyro_limit_dps=250.0, rate_hz=40.0, magnetometer=False),
    dict(gyro_limit_dps=250.0, live=True, magnetometer=False),
    dict(gyro_limit_dps=250.0, heel_strike_g=4.0, soft_tissue=True, off_axis_deg=3.0, magnetometer=False),
    dict(gyro_limit_dps=500.0, soft_tissue=True, off_axis_deg=3.0, magnetometer=False),
    dict(soft_tissue=True, off_axis_deg=15.0),
    dict(soft_tissue=True, off_axis_deg=15.0, magnetometer=False),
    dict(desync_ms=10.0),
    dict(desync_ms=20.0, magnetometer=False),
    dict(desync_ms=20.0, soft_tissue=True, off_axis_deg=3.0),
    dict(gyro_scale_pct=3.0, soft_tissue=True, off_axis_deg=3.0, magnetometer=False),
    dict(acc_scale_pct=3.0, soft_tissue=True, off_axis_deg=3.0, magnetometer=False),
    dict(acc_bias_m_s2=0.3, soft_tissue=True, off_axis_deg=3.0),
    dict(acc_bias_m_s2=1.0, soft_tissue=True, off_axis_deg=3.0, magnetometer=False),
]
ex: Any = sys.argv[1] if len(sys.argv) > 1 else "walking"
for c in cases:
    out = []
    for seed in range(3):
        sim_kw = {k: v for k, v in c.items() if k not in TRANSFORMS}
        sim = simulate(SimParams(exercise=ex, **sim_kw), np.random.default_rng(seed))
        rec, keep = perturbed(sim.recording, c, seed)
        t, truth = sim.truth.t[keep], sim.truth.angle_deg[keep]
        e = run(rec, c, seed) - truth
        out.append(
            (
                np.sqrt(np.mean((e - e.mean()) ** 2)),
                np.sqrt(np.mean(e[t >= 10] ** 2)) if (t >= 10).any() else np.nan,
            )
        )
    o = np.array(out)
    print(f"{c!s:70s} whole(offset removed) {np.round(o[:, 0], 2)}  raw t>=10 {np.round(o[:, 1], 2)}")
