"""BROAD benchmark: AQUA and VQF, 9D and 6D, against the optical reference of 8 BROAD trials.

Usage::

    .venv/bin/python benchmarks/broad.py [--out benchmarks/results/broad.md] [--trials N]

For each trial in ``<repo>/../shared/data/broad/*.csv.gz`` (or ``$KNEE_SHARED_DATA/broad``) it runs
AQUA 9D, AQUA 6D, VQF 9D and VQF 6D (default parameters, batch mode) and reports, as the BROAD README
asks, the RMSE of the total rotation error over the ``valid`` samples after removing one constant heading
offset per trial, the inclination-only RMSE, and the batch run time per sample of every filter measured in
the same run. Writes the markdown table to ``--out``. Exits 0 with a message when the data are absent.

Data: D. Laidig, M. Caruso, A. Cereatti, T. Seel, "BROAD—A Benchmark for Robust Inertial Orientation
Estimation", Data 6(7):72, 2021, doi:10.3390/data6070072 (CC-BY-4.0).
"""

from __future__ import annotations

import argparse
import datetime as dt
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from benchmarks.machine import machine, shared_data
from pipeline.orientation import DEFAULT_FILTER, make_orientation_filter
from pipeline.orientation.metrics import OrientationErrors, orientation_errors

#: BROAD README "Reference results to beat", total error deg, 9D, heading offset removed.
REFERENCE_VQF_9D = {
    "02_undisturbed_slow_rotation_B": 0.83,
    "07_undisturbed_fast_rotation_B": 1.75,
    "10_undisturbed_slow_translation_A": 0.70,
    "15_undisturbed_fast_translation_A": 1.24,
    "24_disturbed_tapping_A": 1.23,
    "27_disturbed_phone_vibration_B": 0.83,
    "30_disturbed_stationary_magnet_C": 1.96,
    "34_disturbed_attached_magnet_3cm": 2.67,
}
REFERENCE_AHRS_AQUA_9D = {
    "02_undisturbed_slow_rotation_B": 2.75,
    "07_undisturbed_fast_rotation_B": 3.66,
    "10_undisturbed_slow_translation_A": 0.96,
    "15_undisturbed_fast_translation_A": 10.99,
    "24_disturbed_tapping_A": 4.83,
    "27_disturbed_phone_vibration_B": 6.31,
    "30_disturbed_stationary_magnet_C": 11.51,
    "34_disturbed_attached_magnet_3cm": 2.55,
}
VARIANTS: tuple[tuple[str, bool], ...] = (("aqua", True), ("aqua", False), ("vqf", True), ("vqf", False))


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


@dataclass(frozen=True)
class Trial:
    name: str
    t: np.ndarray  # (N,) s
    gyr: np.ndarray  # (N, 3) rad/s
    acc: np.ndarray  # (N, 3) m/s²
    mag: np.ndarray  # (N, 3) µT
    q_ref: np.ndarray  # (N, 4) q_earth_sensor, NaN where tracking was lost
    valid: np.ndarray  # (N,) bool

    @property
    def rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t)))

    @property
    def dt(self) -> np.ndarray:
        return np.diff(self.t, prepend=self.t[0] - 1.0 / self.rate_hz)


def load_trial(path: Path) -> Trial:
    d = np.loadtxt(path, delimiter=",", skiprows=1)
    return Trial(
        name=path.name.removesuffix(".csv.gz"),
        t=d[:, 0],
        gyr=np.ascontiguousarray(d[:, 1:4]),
        acc=np.ascontiguousarray(d[:, 4:7]),
        mag=np.ascontiguousarray(d[:, 7:10]),
        q_ref=d[:, 10:14],
        valid=d[:, 14] > 0.5,
    )


def run_variant(trial: Trial, name: str, nine_d: bool) -> tuple[OrientationErrors, float]:
    """Errors and batch µs/sample of one filter on one trial."""
    f = make_orientation_filter(name, rate_hz=trial.rate_hz)
    mag = trial.mag if nine_d else None
    t0 = time.perf_counter()
    q = f.update_batch(trial.gyr, trial.acc, mag, trial.dt)
    elapsed = time.perf_counter() - t0
    return orientation_errors(q, trial.q_ref, trial.valid), elapsed / len(trial.t) * 1e6


def online_us_per_sample(trial: Trial, name: str, n: int = 5000) -> float:
    """Per-sample ``update`` cost (Python call included), µs, over the first n samples with magnetometer."""
    f = make_orientation_filter(name, rate_hz=trial.rate_hz)
    dt = trial.dt
    t0 = time.perf_counter()
    for k in range(min(n, len(dt))):
        f.update(trial.gyr[k], trial.acc[k], trial.mag[k], float(dt[k]))
    return (time.perf_counter() - t0) / min(n, len(dt)) * 1e6


def warm_up() -> None:
    """Compile/load the numba kernels before timing."""
    rng = np.random.default_rng(0)
    g = rng.normal(scale=0.1, size=(50, 3))
    a = np.tile([0.0, 0.0, 9.81], (50, 1))
    m = np.tile([0.0, 20.0, -40.0], (50, 1))
    for name, _ in VARIANTS:
        f = make_orientation_filter(name, rate_hz=100.0)
        f.update_batch(g, a, m, 0.01)
        f.update(g[0], a[0], None, 0.01)


def report(trials: list[Trial], command: str) -> str:
    warm_up()
    rows = []
    res: dict[tuple[str, bool], list[OrientationErrors]] = {v: [] for v in VARIANTS}
    times: dict[tuple[str, bool], list[float]] = {v: [] for v in VARIANTS}
    for trial in trials:
        for v in VARIANTS:
            err, us = run_variant(trial, *v)
            res[v].append(err)
            times[v].append(us)
        print(f"  {trial.name}: done", file=sys.stderr, flush=True)

    def cell(v: tuple[str, bool], i: int, incl: bool = False) -> str:
        e = res[v][i]
        return f"{e.inclination_deg:.2f}" if incl else f"{e.total_deg:.2f}"

    head = (
        "| trial | AQUA 9D | VQF 9D | AQUA 6D | VQF 6D | AQUA 6D incl. | VQF 6D incl. "
        "| ref. VQF 9D | ref. ahrs-AQUA 9D |"
    )
    rows.append(head)
    rows.append("|---|---|---|---|---|---|---|---|---|")
    a9, a6, v9, v6 = ("aqua", True), ("aqua", False), ("vqf", True), ("vqf", False)
    for i, trial in enumerate(trials):
        rows.append(
            f"| {trial.name} | {cell(a9, i)} | {cell(v9, i)} | {cell(a6, i)} | {cell(v6, i)} "
            f"| {cell(a6, i, True)} | {cell(v6, i, True)} "
            f"| {REFERENCE_VQF_9D.get(trial.name, float('nan')):.2f} "
            f"| {REFERENCE_AHRS_AQUA_9D.get(trial.name, float('nan')):.2f} |"
        )

    def mean(v: tuple[str, bool], incl: bool = False) -> str:
        vals = [e.inclination_deg if incl else e.total_deg for e in res[v]]
        return f"**{np.mean(vals):.2f}**"

    ref_v = np.mean([REFERENCE_VQF_9D.get(t.name, np.nan) for t in trials])
    ref_a = np.mean([REFERENCE_AHRS_AQUA_9D.get(t.name, np.nan) for t in trials])
    rows.append(
        f"| mean | {mean(a9)} | {mean(v9)} | {mean(a6)} | {mean(v6)} | {mean(a6, True)} | {mean(v6, True)} "
        f"| {ref_v:.2f} | {ref_a:.2f} |"
    )
    incl9 = {v: np.mean([e.inclination_deg for e in res[v]]) for v in (a9, v9)}
    online = {name: online_us_per_sample(trials[0], name) for name in ("aqua", "vqf")}
    speed = ["| filter | batch µs/sample (median over trials) | batch µs/sample (max) | online µs/sample |"]
    speed.append("|---|---|---|---|")
    for v in VARIANTS:
        label = f"{v[0].upper()} {'9D' if v[1] else '6D'}"
        on = f"{online[v[0]]:.2f}" if v[1] else "—"
        speed.append(f"| {label} | {np.median(times[v]):.2f} | {np.max(times[v]):.2f} | {on} |")
    lines = [
        "# BROAD orientation benchmark",
        "",
        f"- command: `{command}`",
        f"- date: {dt.datetime.now().isoformat(timespec='seconds')}, git commit `{git_commit()}`",
        f"- machine: {machine()}; Python {platform.python_version()}",
        f"- data: {len(trials)} BROAD trials (285.714 Hz), CC-BY-4.0, doi:10.3390/data6070072",
        "- metric: RMSE (deg) of the total rotation angle of q_est ⊗ q_ref* over `valid` samples, after"
        " removing one constant heading offset per trial (circular mean); 'incl.' = inclination-only RMSE",
        "- filters: default parameters (`AquaParams()`, `VqfParams()` = vqf defaults), batch mode, each"
        " filter initialised from the first sample of the trial",
        "",
        *rows,
        "",
        f"9D inclination-only mean: AQUA {incl9[a9]:.2f}°, VQF {incl9[v9]:.2f}°.",
        "",
        "Run time (same run; batch = one `update_batch` call over the whole trial; online = Python loop of"
        f" `update` over the first 5000 samples of {trials[0].name}, 9D):",
        "",
        *speed,
        "",
        f"Default filter (`pipeline.orientation.DEFAULT_FILTER`): **{DEFAULT_FILTER}**.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "broad.md")
    parser.add_argument("--trials", type=int, default=0, help="only the first N trials (0 = all)")
    args = parser.parse_args(argv)
    base = shared_data() / "broad"
    files = sorted(base.glob("*.csv.gz"))
    if not files:
        print(f"BROAD data not found at {base} (set KNEE_SHARED_DATA); nothing to do.")
        return 0
    if args.trials > 0:
        files = files[: args.trials]
    trials = [load_trial(p) for p in files]
    command = shlex.join(
        [".venv/bin/python", "benchmarks/broad.py", *(argv if argv is not None else sys.argv[1:])]
    )
    text = report(trials, command)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
