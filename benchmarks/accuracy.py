"""Accuracy benchmark: the pipeline against optical capture (dfjimu) and against simulator truth.

Usage::

    .venv/bin/python benchmarks/accuracy.py [--quick] [--out FILE] [--filter vqf|aqua]
        [--particles N] [--model seel|thesis] [--seeds K] [--only dfjimu|sim]

Prints a markdown report (and writes it to ``--out``) that starts with the command line, date, machine
and git commit. The dfjimu part needs ``<repo>/../shared/data`` (or ``KNEE_SHARED_DATA``) and is
skipped with a message when it is absent.
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from benchmarks.machine import machine, shared_data
from pipeline import PipelineParams, process
from pipeline.recording import read_csv
from pipeline.simulate import Exercise, SimParams, simulate
from pipeline.validation import (
    AngleComparison,
    axis_error_deg,
    compare_angles,
    load_reference,
    reference_angle,
    reference_axis,
    relative_rate,
    rmse_table,
    settling_time,
    validate,
)

#: dfjimu README, "Reference results to beat": whole-trial RMSE, deg.
REFERENCE_VQF_HC = {1: 2.02, 2: 0.93, 3: 1.23, 4: 1.19, 5: 1.31}
REFERENCE_AQUA = {1: 1.94, 2: 1.32, 3: 1.57, 4: 1.39, 5: 1.62}
REFERENCE_MEDIAN_VQF_HC = 1.23

SETTLE_S = 10.0
FIRST_S = 10.0  # the hidden test set holds 10 s recordings: the first 10 s are scored on their own


def fmt(x: float, digits: int = 2, unit: str = "") -> str:
    return "—" if not math.isfinite(x) else f"{x:.{digits}f}{unit}"


def fmt_s(x: float) -> str:
    return "never" if not math.isfinite(x) else f"{x:.1f} s"


def git_commit() -> str:
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"], cwd=REPO, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", "pipeline"],
            cwd=REPO,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.rstrip()  # not strip(): the first status column may be a space
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    if not dirty:
        return head
    changed = [line[3:] for line in dirty.splitlines()]
    shown = ", ".join(changed[:6]) + (f" and {len(changed) - 6} more" if len(changed) > 6 else "")
    return f"{head}, plus uncommitted changes in {shown}"


# --------------------------------------------------------------------------------------------- dfjimu


@dataclass
class TrialRow:
    trial: int
    seed: int
    rows: int
    whole: float
    first: float
    settled: float
    settled_raw: float
    conv_only: float
    conv_hidden_pct: float
    sign: int
    lag: int
    nan_pct: float
    axis5: float
    axis2: float
    axis_settled: float
    converged_pct: float
    glitches: list[int]
    seconds: float


#: sub-sample shifts of the reference searched by ``subsample_timing`` (s)
SHIFTS_S = np.arange(-0.03, 0.0301, 0.0025)


def subsample_timing(
    t_est: np.ndarray, est: np.ndarray, t_ref: np.ndarray, ref: np.ndarray, sign: int
) -> tuple[float, float]:
    """(RMSE after offset, shift in s) at the best sub-sample shift of the reference, t ≥ SETTLE_S.

    t_est, est: (N,) s and deg (the pipeline's rows); t_ref, ref: (M,) s and deg, NaN where dropped.

    The scorer's lag search moves the estimate by whole samples only; a lag of a fraction of a sample
    (sensor timing against the optics, the integration rule) stays in its RMSE. Here the reference is
    interpolated at t − shift (shift > 0: the estimate lags the reference), one offset per shift.
    The mean offset is not circular: fine for errors of a few degrees.
    """
    ok = np.isfinite(ref)
    rows = (
        np.isfinite(est)
        & (t_est >= SETTLE_S)
        & (t_est >= t_ref[ok][0] + 0.05)
        & (t_est <= t_ref[ok][-1] - 0.05)
    )
    e = sign * est[rows]
    best = (math.inf, math.nan)
    for shift in SHIFTS_S:
        # the reference (which does not wrap) interpolated, at the estimate's own rows
        d = np.interp(t_est[rows] - shift, t_ref[ok], ref[ok]) - e
        d = (d + 180.0) % 360.0 - 180.0
        d = (d - np.mean(d) + 180.0) % 360.0 - 180.0
        best = min(best, (float(np.sqrt(np.mean(d**2))), float(shift)))
    return best


def run_dfjimu(params: PipelineParams, seeds: Sequence[int], log: Callable[[str], None]) -> list[str]:
    base = shared_data() / "dfjimu_hinge"
    out = ["## dfjimu_hinge: real 1-DoF hinge, optical reference, 6D (no magnetometer)", ""]
    if not (base / "data_1D_01.csv").exists():
        out += [f"*Skipped: shared data set not found at `{base}` (set KNEE_SHARED_DATA).*", ""]
        return out
    rows: list[TrialRow] = []
    timing: list[tuple[int, float, float, float]] = []  # trial, t ≥ 10 s RMSE, at the best shift, shift
    for k in range(1, 6):
        rec = read_csv(base / f"data_1D_0{k}.csv")
        ref = load_reference(base / f"data_1D_0{k}.gt_quat.csv")
        for seed in seeds:
            t0 = time.perf_counter()
            result = process(rec, params, seed=seed)
            secs = time.perf_counter() - t0
            rep = validate(rec, ref, result, name=f"data_1D_0{k}", t_settle_s=SETTLE_S)
            # the output is causal: its first 10 s are what a 10 s recording would give
            first_ref = np.where(rep.truth.t < rep.truth.t[0] + FIRST_S, rep.truth.angle_deg, np.nan)
            first_rmse = compare_angles(result.t, result.angle_deg, rep.truth.t, first_ref).rmse_deg
            row = TrialRow(
                trial=k,
                seed=seed,
                rows=len(rec),
                whole=rep.whole.rmse_deg,
                first=first_rmse,
                settled=rep.settled.rmse_deg,
                settled_raw=rep.settled.rmse_no_offset_deg,
                conv_only=rep.converged_only.rmse_deg,
                conv_hidden_pct=100.0 * rep.converged_only.nan_fraction,
                sign=rep.whole.sign,
                lag=rep.whole.lag_samples,
                nan_pct=100.0 * rep.whole.nan_fraction,
                axis5=rep.axis_settle_5_s,
                axis2=rep.axis_settle_2_s,
                axis_settled=rep.axis_err_settled_deg,
                converged_pct=100.0 * rep.converged_fraction,
                glitches=rep.truth.glitch_rows,
                seconds=secs,
            )
            rows.append(row)
            if seed == seeds[0]:
                shifted = subsample_timing(
                    result.t, result.angle_deg, rep.truth.t, rep.truth.angle_deg, rep.settled.sign
                )
                timing.append((k, row.settled, *shifted))
            log(
                f"dfjimu trial {k} seed {seed}: whole {row.whole:.2f}°, "
                f"first 10 s {row.first:.2f}°, t≥10 s {row.settled:.2f}° ({secs:.1f} s)"
            )
    glitch_note = "; ".join(
        f"trial {r.trial}: rows {r.glitches}" for r in rows if r.glitches and r.seed == seeds[0]
    )
    out += [
        "Angle RMSE after the best constant offset, best sign and a lag search of ±3 samples (the IMU lags",
        "the optics by about one sample); `t ≥ 10 s` refits the offset on that window; `raw` is the",
        "`t ≥ 10 s` RMSE without offset removal (the pipeline's automatic zero pose against the optical",
        "zero, which is only roughly the same pose). Reference glitch rows are detected by the README's",
        f"rule and dropped ({glitch_note or 'none found'}). Axis columns: time from the start until the",
        "worse of the j1/j2 errors against the optical reference axis (thesis §3.2.1) stays below 5° / 2°",
        "to the end of the trial; `axis t≥10` is the median of that error after 10 s. `converged only`:",
        "whole trial with the output hidden where the pipeline does not flag convergence (share hidden).",
        "`first 10 s`: the first 10 s with their own offset, start-up included (the output is causal, so",
        "this is what a 10 s recording of the same motion would score).",
        "",
    ]
    first = [r for r in rows if r.seed == seeds[0]]
    head = (
        "| trial | rows | **whole RMSE** | reference (VQF+HC) | reference (AQUA) | first 10 s | t ≥ 10 s "
        "| raw t ≥ 10 s | converged only (hidden) | sign | lag | NaN | axis < 5° | axis < 2° | axis t≥10 |"
    )
    out += [head, "|" + "---|" * 15]
    for r in first:
        out.append(
            f"| data_1D_0{r.trial} | {r.rows} | **{fmt(r.whole)}** | {REFERENCE_VQF_HC[r.trial]:.2f} "
            f"| {REFERENCE_AQUA[r.trial]:.2f} | {fmt(r.first)} | {fmt(r.settled)} | {fmt(r.settled_raw)} "
            f"| {fmt(r.conv_only)} ({r.conv_hidden_pct:.0f}%) | {r.sign:+d} "
            f"| {r.lag:+d} | {r.nan_pct:.1f}% | {fmt_s(r.axis5)} | {fmt_s(r.axis2)} "
            f"| {fmt(r.axis_settled)}° |"
        )

    def med(xs: list[float]) -> float:
        a = np.asarray(xs, dtype=float)
        return float(np.median(a)) if a.size else math.nan

    out.append(
        f"| **median** | | **{fmt(med([r.whole for r in first]))}** | {REFERENCE_MEDIAN_VQF_HC:.2f} "
        f"| {np.median(list(REFERENCE_AQUA.values())):.2f} | {fmt(med([r.first for r in first]))} "
        f"| {fmt(med([r.settled for r in first]))} "
        f"| {fmt(med([r.settled_raw for r in first]))} | {fmt(med([r.conv_only for r in first]))} "
        f"| | | | {fmt_s(med([r.axis5 for r in first]))} "
        f"| {fmt_s(med([r.axis2 for r in first]))} | {fmt(med([r.axis_settled for r in first]))}° |"
    )
    out.append("")
    if len(seeds) > 1:
        by_seed = [{"trial": f"data_1D_0{r.trial}", "seed": str(r.seed), "rmse_deg": r.whole} for r in rows]
        by_seed_late = [
            {"trial": f"data_1D_0{r.trial}", "seed": str(r.seed), "rmse_deg": r.settled} for r in rows
        ]
        by_seed_first = [
            {"trial": f"data_1D_0{r.trial}", "seed": str(r.seed), "rmse_deg": r.first} for r in rows
        ]
        medians = [med([r.whole for r in rows if r.seed == s]) for s in seeds]
        out += [
            "Whole-trial RMSE by seed (deg):",
            "",
            rmse_table(by_seed, ["trial", "seed"]),
            "",
            "First 10 s RMSE by seed (deg):",
            "",
            rmse_table(by_seed_first, ["trial", "seed"]),
            "",
            "t ≥ 10 s RMSE by seed (deg):",
            "",
            rmse_table(by_seed_late, ["trial", "seed"]),
            "",
            "Median over trials, per seed: "
            + ", ".join(f"seed {s}: {m:.2f}°" for s, m in zip(seeds, medians, strict=True)),
            "",
        ]
    out += [
        f"Timing (seed {seeds[0]}): `t ≥ 10 s` RMSE with the reference shifted by the best sub-sample lag",
        "(±30 ms in 2.5 ms steps, linear interpolation; > 0: the estimate lags the reference). The lag",
        "search above moves by whole samples (20 ms) only; what a fraction of a sample costs stays in",
        "its RMSE. Diagnostic only: the sub-sample timing of an IMU against an optical system is the",
        "rig's, not the pipeline's to tune.",
        "",
        "| trial | t ≥ 10 s | at the best sub-sample lag | lag |",
        "|---|---|---|---|",
        *[f"| data_1D_0{k} | {fmt(a)} | {fmt(b)} | {1000 * c:+.1f} ms |" for k, a, b, c in timing],
        "",
    ]
    out.append(f"Pipeline time for all dfjimu runs: {sum(r.seconds for r in rows):.1f} s.")
    out.append("")
    return out


#: random sensor mountings per dfjimu trial in run_dfjimu_mounted (fixed seeds: 100·trial + m)
MOUNTINGS = 3


def remount(rec: Any, rot1: np.ndarray, rot2: np.ndarray) -> Any:
    """The same recording with sensor n turned on its segment by rot_n (3, 3): v' = rot_n v."""
    return replace(
        rec, gyr1=rec.gyr1 @ rot1.T, acc1=rec.acc1 @ rot1.T, gyr2=rec.gyr2 @ rot2.T, acc2=rec.acc2 @ rot2.T
    )


def run_dfjimu_mounted(params: PipelineParams, log: Callable[[str], None]) -> list[str]:
    """dfjimu with each IMU turned by a fixed random rotation: the rig with sensors mounted anyhow.

    The rig's IMU frames are nearly aligned with each other, so both 6D orientation filters start
    with the same heading (δ = 0 is right from the first sample); people and other rigs mount their
    sensors at arbitrary orientations. The hinge angle is the twist of the relative orientation, which
    a fixed mounting rotation only offsets: the reference angle stands, up to the offset the RMSE removes.
    """
    from scipy.spatial.transform import Rotation

    base = shared_data() / "dfjimu_hinge"
    out = [f"## dfjimu_hinge with random sensor mountings ({MOUNTINGS} per trial, seed 0)", ""]
    if not (base / "data_1D_01.csv").exists():
        out += [f"*Skipped: shared data set not found at `{base}` (set KNEE_SHARED_DATA).*", ""]
        return out
    out += [
        "Each IMU's gyro and accelerometer rows turned by a fixed random rotation (scipy",
        "`Rotation.random(2, random_state=100·trial + m)`), as if strapped on at another orientation.",
        "Reference: `data_1D_0k.gt.csv` (glitch rows removed); same metric as above.",
        "",
        "| trial | mounting | whole | first 10 s | t ≥ 10 s |",
        "|---|---|---|---|---|",
    ]
    vals = []
    for k in range(1, 6):
        rec = read_csv(base / f"data_1D_0{k}.csv")
        gt = np.loadtxt(base / f"data_1D_0{k}.gt.csv", delimiter=",", skiprows=1)
        early = gt[:, 0] < gt[0, 0] + FIRST_S
        for m in range(MOUNTINGS):
            rot = Rotation.random(2, random_state=100 * k + m).as_matrix()
            result = process(remount(rec, rot[0], rot[1]), params, seed=0)
            whole = compare_angles(result.t, result.angle_deg, gt[:, 0], gt[:, 1]).rmse_deg
            first = compare_angles(
                result.t, result.angle_deg, gt[:, 0], np.where(early, gt[:, 1], np.nan)
            ).rmse_deg
            late = compare_angles(result.t, result.angle_deg, gt[:, 0], gt[:, 1], t_min=SETTLE_S).rmse_deg
            vals.append((whole, first, late))
            out.append(f"| data_1D_0{k} | {m} | {fmt(whole)} | {fmt(first)} | {fmt(late)} |")
            log(f"dfjimu mounted {k}.{m}: whole {whole:.2f}°, first 10 s {first:.2f}°, t≥10 s {late:.2f}°")
    a = np.asarray(vals)
    med = np.median(a, axis=0)
    out += [
        f"| **median** | | **{fmt(float(med[0]))}** | {fmt(float(med[1]))} | {fmt(float(med[2]))} |",
        f"| mean (worst) | | {fmt(float(a[:, 0].mean()))} ({fmt(float(a[:, 0].max()))}) "
        f"| {fmt(float(a[:, 1].mean()))} ({fmt(float(a[:, 1].max()))}) "
        f"| {fmt(float(a[:, 2].mean()))} ({fmt(float(a[:, 2].max()))}) |",
        "",
    ]
    return out


#: shares of dfjimu's rows lost at random in run_dfjimu_lost (a radio's lost packets)
LOST_SHARES = (0.05, 0.2)


def run_dfjimu_lost(params: PipelineParams, log: Callable[[str], None]) -> list[str]:
    """dfjimu with a share of its rows lost at random, the kept rows' times as recorded.

    A radio link loses samples; the recording then has irregular intervals of 2-4 periods or more
    (at 20 %, 4 % of the intervals are 3 periods long or longer). Scored on the kept rows only: the
    lost ones have no estimate of their own.
    """
    base = shared_data() / "dfjimu_hinge"
    out = ["## dfjimu_hinge with lost rows (seed 0)", ""]
    if not (base / "data_1D_01.csv").exists():
        out += [f"*Skipped: shared data set not found at `{base}` (set KNEE_SHARED_DATA).*", ""]
        return out
    out += [
        "Each row after the first lost with the given probability (`numpy.random.default_rng(10·trial)`),",
        "as recorded (no remounting). Reference rows of lost samples are not scored; same metric as above.",
        "",
        "| trial | " + " | ".join(f"{s:.0%} lost: whole | t ≥ 10 s" for s in LOST_SHARES) + " |",
        "|---|" + "---|---|" * len(LOST_SHARES),
    ]
    vals = []
    for k in range(1, 6):
        rec = read_csv(base / f"data_1D_0{k}.csv")
        gt = np.loadtxt(base / f"data_1D_0{k}.gt.csv", delimiter=",", skiprows=1)
        row = []
        for share in LOST_SHARES:
            keep = np.random.default_rng(10 * k).random(len(rec)) >= share
            keep[0] = True
            result = process(rec.rows(keep), params, seed=0)
            kept = np.isin(np.round(gt[:, 0], 6), np.round(result.t, 6))
            ref = np.where(kept, gt[:, 1], np.nan)
            whole = compare_angles(result.t, result.angle_deg, gt[:, 0], ref).rmse_deg
            late = compare_angles(result.t, result.angle_deg, gt[:, 0], ref, t_min=SETTLE_S).rmse_deg
            row += [whole, late]
            log(f"dfjimu {share:.0%} lost {k}: whole {whole:.2f}°, t≥10 s {late:.2f}°")
        vals.append(row)
        out.append(f"| data_1D_0{k} | " + " | ".join(fmt(v) for v in row) + " |")
    med = np.median(np.asarray(vals), axis=0)
    out += ["| **median** | " + " | ".join(fmt(float(v)) for v in med) + " |", ""]
    return out


# ------------------------------------------------------------------------------------------ simulator


@dataclass(frozen=True)
class SimCase:
    exercise: Exercise
    sensors: str  # "9D" | "6D"
    condition: str  # "ideal" | "soft tissue + off-axis" | "slip"
    overrides: dict[str, Any] = field(default_factory=dict)


@dataclass
class SimRow:
    case: SimCase
    seed: int
    whole: float
    settled: float
    settled_raw: float
    sign: int
    nan_pct: float
    axis_at_10: float
    axis_settled: float
    axis_settled_ref: float
    seconds: float
    axis_at_10_ref: float = math.nan  # the same against the §3.2.1 reference axis
    # slip cases only (NaN otherwise)
    pre_slip: float = math.nan
    reconverge: float = math.nan
    post_slip: float = math.nan
    offset_jump: float = math.nan


def target_for(case: SimCase) -> tuple[float, float, str]:
    """(angle RMSE target, axis error target, description) for a case."""
    if case.condition == "ideal" and case.sensors == "9D":
        return 1.0, 1.0, "angle < 1°, axis < 1° at 10 s"
    if case.condition == "ideal":
        return 1.5, 1.5, "angle < 1.5°, axis < 1.5° at 10 s"
    if case.condition == "slip":
        return 3.0, 3.0, "axis back < 3° within 10 s of the slip"
    return 3.0, 3.0, "angle < 3°, axis < 3° at 10 s"


#: soft tissue + off-axis: wobble of each sensor on its bone and 4° of coupled ab/adduction and rotation
SOFT_TISSUE: dict[str, Any] = {"soft_tissue": True, "off_axis_deg": 4.0}
#: sensor 2 re-mounted at a new random orientation half-way through a 60 s walk
SLIP: dict[str, Any] = {"slip_at_s": 30.0, "duration_s": 60.0}


def sim_cases(quick: bool) -> list[SimCase]:
    exercises: tuple[Exercise, ...] = (
        ("walking", "squats") if quick else ("walking", "squats", "knee_extension", "free")
    )
    cases: list[SimCase] = []
    for ex in exercises:
        for sensors in ("9D", "6D"):
            mag = {"magnetometer": sensors == "9D"}
            cases.append(SimCase(ex, sensors, "ideal", mag))
            if not quick or ex == "walking":
                cases.append(SimCase(ex, sensors, "soft tissue + off-axis", {**mag, **SOFT_TISSUE}))
    for sensors in ("9D",) if quick else ("9D", "6D"):
        cases.append(SimCase("walking", sensors, "slip", {"magnetometer": sensors == "9D", **SLIP}))
    return cases


def window_comparison(result: Any, truth: Any, start: float, stop: float) -> AngleComparison:
    """Angle comparison on start ≤ t < stop only (its own offset, sign and lag)."""
    sel = (truth.t >= start) & (truth.t < stop)
    return compare_angles(result.t, result.angle_deg, truth.t, np.where(sel, truth.angle_deg, np.nan))


def run_one(case: SimCase, seed: int, params: PipelineParams) -> SimRow:
    sim = simulate(SimParams(exercise=case.exercise, **case.overrides), np.random.default_rng(seed))
    rec, truth = sim.recording, sim.truth
    t0 = time.perf_counter()
    result = process(rec, params, seed=seed)
    secs = time.perf_counter() - t0
    whole = compare_angles(result.t, result.angle_deg, truth.t, truth.angle_deg)
    late = compare_angles(result.t, result.angle_deg, truth.t, truth.angle_deg, t_min=truth.t[0] + SETTLE_S)
    err = np.fmax(axis_error_deg(result.j1, truth.j1), axis_error_deg(result.j2, truth.j2))
    # the thesis §3.2.1 axis from the true orientations: what an optical reference would call the axis
    # (it differs from the nominal flexion axis when off-axis motion is coupled to flexion)
    if case.overrides.get("slip_at_s") is None:
        r1, r2 = reference_axis(truth.q1, truth.q2, rec.rate_hz)
        err_ref = np.fmax(axis_error_deg(result.j1, r1), axis_error_deg(result.j2, r2))
    else:
        err_ref = np.full_like(err, np.nan)
    moving = np.flatnonzero(truth.moving)
    t_motion = float(truth.t[moving[0]]) if moving.size else float(truth.t[0])
    k10 = int(np.searchsorted(result.t, t_motion + SETTLE_S))
    row = SimRow(
        case=case,
        seed=seed,
        whole=whole.rmse_deg,
        settled=late.rmse_deg,
        settled_raw=late.rmse_no_offset_deg,
        sign=late.sign,
        nan_pct=100.0 * whole.nan_fraction,
        axis_at_10=float(err[min(k10, err.size - 1)]),
        axis_settled=float(np.nanmedian(err[result.t >= truth.t[0] + SETTLE_S])),
        axis_settled_ref=float(np.nanmedian(err_ref[result.t >= truth.t[0] + SETTLE_S])),
        seconds=secs,
        axis_at_10_ref=float(err_ref[min(k10, err_ref.size - 1)]),
    )
    t_slip = case.overrides.get("slip_at_s")
    if t_slip is not None:
        end = float(truth.t[-1]) + 1.0
        pre = window_comparison(result, truth, truth.t[0] + SETTLE_S, t_slip)
        post = window_comparison(result, truth, t_slip + SETTLE_S, end)
        row.pre_slip = pre.rmse_deg
        row.post_slip = post.rmse_deg
        row.offset_jump = abs((post.offset_deg - pre.offset_deg + 180.0) % 360.0 - 180.0)
        row.reconverge = settling_time(result.t, err, 3.0, t_start=t_slip)
    return row


def run_sim(
    params: PipelineParams, seeds: Sequence[int], quick: bool, log: Callable[[str], None]
) -> list[str]:
    rows: list[SimRow] = []
    for case in sim_cases(quick):
        for seed in seeds:
            row = run_one(case, seed, params)
            rows.append(row)
            log(
                f"sim {case.exercise} {case.sensors} {case.condition} seed {seed}: t≥10 {row.settled:.2f}°, "
                f"axis@10 {row.axis_at_10:.2f}° ({row.seconds:.1f} s)"
            )
    return ["## Simulator: truth known exactly", "", *sim_tables(rows, seeds), *sim_truth_check(quick)]


def sim_truth_check(quick: bool) -> list[str]:
    """How far the simulator's truth is from what the validation methods recover from it (seed 0).

    Independent of the pipeline: the thesis reference axis and the twist angle computed from the true
    orientations, against the true axis and angle; and the gyroscopes' relative rate j2·ω2 − j1·ω1
    against dθ/dt of the true angle (how much the sensors' rates depart from the hinge).
    """
    out = [
        "### Simulator truth self-check (no pipeline involved; seed 0)",
        "",
        "`axis (§3.2.1)`: the thesis reference axis from the true orientations against the true axis (worse",
        "of j1/j2); `twist angle`: swing-twist angle of the true q1⁻¹q2 about the true j1 against the true",
        "angle (RMSE after offset); `gyro − dθ/dt`: RMS of the gyroscopes' hinge rate j2·ω2 − j1·ω1 minus",
        "the true angle rate, next to the RMS true angle rate.",
        "",
        "| exercise | condition | axis (§3.2.1) | twist angle | gyro − dθ/dt | RMS dθ/dt |",
        "|---|---|---|---|---|---|",
    ]
    exercises: tuple[Exercise, ...] = ("walking", "squats", "knee_extension", "free")
    conditions: list[tuple[str, dict[str, Any]]] = [
        ("ideal", {}),
        ("off-axis 4°", {"off_axis_deg": 4.0}),
        ("soft tissue", {"soft_tissue": True}),
    ]
    for ex in exercises[:2] if quick else exercises:
        for label, kw in conditions:
            sim = simulate(SimParams(exercise=ex, **kw), np.random.default_rng(0))
            tr, rec = sim.truth, sim.recording
            r1, r2 = reference_axis(tr.q1, tr.q2, rec.rate_hz)
            ax = max(axis_error_deg(r1[None], tr.j1[0])[0], axis_error_deg(r2[None], tr.j2[0])[0])
            tw = compare_angles(tr.t, reference_angle(tr.q1, tr.q2, tr.j1[0]), tr.t, tr.angle_deg).rmse_deg
            rate = np.degrees(relative_rate(rec.gyr1, rec.gyr2, tr.j1[0], tr.j2[0]))
            d_true = np.gradient(tr.angle_deg, tr.t)
            gap = float(np.sqrt(np.mean((rate - d_true) ** 2)))
            out.append(
                f"| {ex} | {label} | {ax:.2f}° | {tw:.2f}° | {gap:.1f}°/s | {np.sqrt(np.mean(d_true**2)):.0f}°/s |"
            )
    out.append("")
    return out


def mean_worst(vals: Sequence[float]) -> tuple[float, float]:
    """Mean and maximum; NaN for both if any value is NaN (a failed run is not averaged away)."""
    a = np.asarray(vals, dtype=float)
    if a.size == 0 or not np.isfinite(a).all():
        return math.nan, math.nan
    return float(np.mean(a)), float(np.max(a))


def cell(vals: Sequence[float], unit: str = "°") -> str:
    m, w = mean_worst(vals)
    if not math.isfinite(m):
        return "never" if unit == " s" else "—"
    return f"{m:.2f}{unit} ({w:.2f})" if len(vals) > 1 else f"{m:.2f}{unit}"


def sim_tables(rows: list[SimRow], seeds: Sequence[int]) -> list[str]:
    cases: list[SimCase] = []
    for r in rows:
        if r.case not in cases:
            cases.append(r.case)
    grid = [c for c in cases if c.condition != "slip"]
    slips = [c for c in cases if c.condition == "slip"]
    out = [
        f"Cells: mean over {len(seeds)} seed(s), worst seed in brackets. Angle RMSE after the best constant",
        "offset and sign (lag ±3 samples); `raw` = no offset removed (the simulator's zero is the standing",
        "pose the pipeline zeroes on); axis error = worse of j1/j2 against the true axis, at 10 s after the",
        "true motion starts, and its median over t ≥ 10 s. Soft tissue = wobble of each sensor on its bone",
        "(1-3° and 2-6 mm at 0.5-3 Hz, 0.2-0.4° at 5-15 Hz; full while the leg moves, a tenth in a held",
        "pose); off-axis = 4° ab/adduction + rotation coupled to flexion. `vs §3.2.1`: the",
        "same errors against the thesis's reference axis computed from the true orientations (what an",
        "optical reference would report; it differs from the nominal axis under off-axis coupling). `met`",
        "judges the worst seed against the nominal axis.",
        "",
        "| exercise | sensors | condition | **t ≥ 10 s RMSE** | whole RMSE | raw t ≥ 10 s | axis @10 s "
        "| (vs §3.2.1) | axis median t ≥ 10 s | (vs §3.2.1 axis) | target | met |",
        "|" + "---|" * 12,
    ]
    for c in grid:
        rs = [r for r in rows if r.case == c]
        angle_t, axis_t, desc = target_for(c)
        _, s_worst = mean_worst([r.settled for r in rs])
        _, a_worst = mean_worst([r.axis_at_10 for r in rs])
        met = math.isfinite(s_worst) and s_worst < angle_t and math.isfinite(a_worst) and a_worst < axis_t
        out.append(
            f"| {c.exercise} | {c.sensors} | {c.condition} | **{cell([r.settled for r in rs])}** "
            f"| {cell([r.whole for r in rs])} | {cell([r.settled_raw for r in rs])} "
            f"| {cell([r.axis_at_10 for r in rs])} | {cell([r.axis_at_10_ref for r in rs])} "
            f"| {cell([r.axis_settled for r in rs])} "
            f"| {cell([r.axis_settled_ref for r in rs])} "
            f"| {desc} | {'yes' if met else '**no**'} |"
        )
    out.append("")
    if slips:
        out += [
            f"Slip: sensor 2 re-mounted at a new random orientation at t = {SLIP['slip_at_s']:g} s of a "
            f"{SLIP['duration_s']:g} s walk. Re-convergence = time after the slip until the axis error stays",
            "under 3°. Angle RMSE before (10 s … slip) and after (slip + 10 s … end), each with its own",
            "offset;",
            "`offset jump` = how far the angle's zero moved at the slip (no new zero pose is taken).",
            "",
            "| sensors | re-convergence (axis < 3°) | RMSE before slip | RMSE after slip | offset jump "
            "| target | met |",
            "|" + "---|" * 7,
        ]
        for c in slips:
            rs = [r for r in rows if r.case == c]
            _, rc_worst = mean_worst([r.reconverge for r in rs])
            met = math.isfinite(rc_worst) and rc_worst <= 10.0
            out.append(
                f"| {c.sensors} | {cell([r.reconverge for r in rs], ' s')} "
                f"| {cell([r.pre_slip for r in rs])} "
                f"| {cell([r.post_slip for r in rs])} | {cell([r.offset_jump for r in rs])} "
                f"| {target_for(c)[2]} | {'yes' if met else '**no**'} |"
            )
        out.append("")
    late = [
        {"exercise": r.case.exercise, "setup": f"{r.case.sensors} {r.case.condition}", "rmse_deg": r.settled}
        for r in rows
        if r.case.condition != "slip"
    ]
    out += ["t ≥ 10 s angle RMSE (deg), exercise × setup, mean over seeds (thesis Table 4.2 layout):", ""]
    out += [rmse_table(late, ["exercise", "setup"]), ""]
    out.append(f"Pipeline time for all simulator runs: {sum(r.seconds for r in rows):.1f} s.")
    out.append("")
    return out


# ----------------------------------------------------------------------------------------------- main


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--quick", action="store_true", help="a subset for iteration (< 2 min)")
    ap.add_argument("--out", type=Path, help="also write the markdown report here")
    ap.add_argument("--filter", choices=("vqf", "aqua"), default=None, help="orientation filter")
    ap.add_argument("--particles", type=int, default=None, help="particles of the axis filter")
    ap.add_argument("--model", choices=("seel", "thesis"), default=None, help="axis constraint model")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per case (default 3, --quick 1)")
    ap.add_argument("--only", choices=("dfjimu", "sim"), default=None, help="run one part only")
    args = ap.parse_args(argv)

    overrides: dict[str, Any] = {}
    if args.filter:
        overrides["orientation"] = args.filter
    if args.particles:
        overrides["n_particles"] = args.particles
    if args.model:
        overrides["model"] = args.model
    params = replace(PipelineParams(), **overrides)
    n_seeds = args.seeds if args.seeds else (1 if args.quick else 3)
    seeds = list(range(n_seeds))

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    started = time.perf_counter()
    argv_shown = sys.argv if argv is None else ["benchmarks/accuracy.py", *argv]
    lines = [
        "# Accuracy benchmark",
        "",
        f"- command: `.venv/bin/python {shlex.join(argv_shown)}`",
        f"- date: {dt.datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"- machine: {machine()}",
        f"- git commit: {git_commit()}",
        f"- pipeline: orientation={params.orientation}, n_particles={params.n_particles}, "
        f"model={params.model}; seeds {seeds}{' (quick subset)' if args.quick else ''}",
        "",
    ]
    if args.only in (None, "dfjimu"):
        lines += run_dfjimu(params, seeds[:1] if args.quick else seeds, log)
        lines += run_dfjimu_mounted(params, log)
        lines += run_dfjimu_lost(params, log)
    if args.only in (None, "sim"):
        lines += run_sim(params, seeds, args.quick, log)
    lines.append(f"Benchmark wall time: {time.perf_counter() - started:.0f} s.")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
