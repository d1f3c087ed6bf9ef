"""``python -m pipeline process|simulate|validate``: the pipeline from the command line.

Bad input exits with status 2 and one line naming the column, row and value.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline.knee import TIMESTAMP_KINDS, PipelineParams, PipelineParamsError, Result, process
from pipeline.orientation import DEFAULT_FILTER, FILTER_NAMES
from pipeline.recording import GyrUnit

EXIT_BAD_INPUT = 2
OUTPUT_COLUMNS = (
    "t",
    "angle_deg",
    "j1_x",
    "j1_y",
    "j1_z",
    "j2_x",
    "j2_y",
    "j2_z",
    "axis_spread_deg",
    "converged",
    "zero_pose_bias_deg",
    "zero_pending",
)


def _params(args: argparse.Namespace) -> PipelineParams:
    return PipelineParams(
        orientation=args.filter,
        n_particles=args.particles,
        model=args.model,
        zero_pose_window_s=args.zero_pose_window,
        auto_zero_pose=not args.no_auto_zero,
        timestamps=args.timestamps,
    )


def _progress_printer() -> object | None:
    if not sys.stderr.isatty():
        return None

    def show(done: int, total: int) -> None:
        width = 40
        filled = int(width * done / total)
        sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {100 * done / total:5.1f} %")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return show


def write_result_csv(result: Result, path: Path) -> None:
    """One row per input row: OUTPUT_COLUMNS."""
    cols = np.column_stack(
        [
            result.t,
            result.angle_deg,
            result.j1,
            result.j2,
            result.axis_spread_deg,
            result.converged.astype(np.float64),
            result.zero_pose_bias_deg,
            result.zero_pending.astype(np.float64),
        ]
    )
    fmt = ["%.6f", "%.4f"] + ["%.6f"] * 6 + ["%.3f", "%d", "%.4f", "%d"]
    np.savetxt(path, cols, delimiter=",", header=",".join(OUTPUT_COLUMNS), comments="", fmt=fmt)


def _say_if_compiling() -> None:
    """One stderr line before the first run of this pipeline version compiles its kernels."""
    from pipeline.warmup import compiled

    if not compiled():
        print(
            "compiling the pipeline's kernels (first run of this version, about a minute; cached for "
            "later runs)",
            file=sys.stderr,
            flush=True,
        )


def cmd_process(args: argparse.Namespace) -> int:
    from pipeline.recording import read_csv

    rec = read_csv(args.input, gyr_unit=_gyr_unit(args), allow_extra=args.allow_extra_columns)
    _say_if_compiling()
    progress = _progress_printer()
    chunk = 0 if progress is None else max(1000, len(rec) // 50)
    result = process(rec, _params(args), seed=args.seed, chunk_size=chunk, progress=progress)  # type: ignore[arg-type]
    if args.out:
        write_result_csv(result, Path(args.out))
    conv = result.converged
    print(f"KneeTrack: {args.input}")
    if conv.any():
        print(f"axis converged     at t = {result.t[int(np.argmax(conv))] - result.t[0]:.2f} s")
    else:
        print("axis converged     never (not enough knee motion?)")
    for line in result.summary.lines():
        print(line)
    if args.out:
        print(f"wrote              {args.out} ({len(result.t)} rows)")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from pipeline.recording import write_csv
    from pipeline.simulate import SimParams, simulate, write_truth_csv

    sim = simulate(
        SimParams(
            exercise=args.exercise,
            duration_s=args.duration,
            rate_hz=args.rate,
            magnetometer=not args.no_mag,
            soft_tissue=args.soft_tissue,
            off_axis_deg=args.off_axis,
            slip_at_s=args.slip_at,
            heel_strike_g=args.heel_strike,
        ),
        np.random.default_rng(args.seed),
    )
    write_csv(sim.recording, args.out)
    if args.truth:
        write_truth_csv(sim.truth, args.truth)
    print(f"simulated {args.exercise}: {len(sim.recording)} rows at {args.rate:g} Hz -> {args.out}")
    return 0


def cmd_warmup(args: argparse.Namespace) -> int:
    from pipeline.warmup import compiled, warm_up

    if compiled():
        print("pipeline kernels: already compiled for this version")
    else:
        print("compiling the pipeline's kernels once for this version (about a minute)...", flush=True)
    print(f"pipeline kernels ready ({warm_up():.1f} s)")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from pipeline.validation import run_validate

    report = run_validate(
        args.recording,
        args.reference,
        args.report,
        _params(args),
        seed=args.seed,
        gyr_unit=_gyr_unit(args),
        allow_extra=args.allow_extra_columns,
    )
    for line in report.summary_lines():
        print(line)
    return 0


def _add_pipeline_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--filter", choices=FILTER_NAMES, default=DEFAULT_FILTER, help="orientation filter")
    p.add_argument("--particles", type=int, default=PipelineParams().n_particles, help="axis particles")
    p.add_argument(
        "--model",
        choices=("seel", "thesis", "hybrid"),
        default=PipelineParams().model,
        help="hinge constraint model",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the particle filter")
    p.add_argument("--zero-pose-window", type=float, default=1.0, help="still seconds for the auto zero pose")
    p.add_argument("--no-auto-zero", action="store_true", help="do not take the zero pose at the start")
    p.add_argument(
        "--timestamps",
        choices=TIMESTAMP_KINDS,
        default="auto",
        help=(
            "t is each sample's time, a host's arrival time of packets of samples, or a regular "
            "clock's read with jitter (auto: detected)"
        ),
    )


def _add_input_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gyr-deg", action="store_true", help="the gyro columns are in deg/s")
    p.add_argument(
        "--allow-extra-columns",
        action="store_true",
        help="ignore extra columns after the recognised ones (a device's counter, temperature, ...)",
    )


def _gyr_unit(args: argparse.Namespace) -> GyrUnit:
    return "deg/s" if args.gyr_deg else "rad/s"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m pipeline", description="KneeTrack knee-angle pipeline")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("process", help="recording CSV -> angle CSV and a summary")
    p.add_argument("input", help="recording CSV (see README for the columns)")
    p.add_argument("--out", help="output CSV: " + ",".join(OUTPUT_COLUMNS))
    _add_input_options(p)
    _add_pipeline_options(p)
    p.set_defaults(func=cmd_process)

    s = sub.add_parser("simulate", help="synthetic recording with ground truth")
    s.add_argument("--exercise", choices=("walking", "squats", "knee_extension", "free"), default="squats")
    s.add_argument("--out", required=True, help="recording CSV to write")
    s.add_argument("--truth", help="ground-truth CSV to write")
    s.add_argument("--duration", type=float, default=None, help="s (default: the exercise's protocol)")
    s.add_argument("--rate", type=float, default=100.0, help="Hz")
    s.add_argument("--no-mag", action="store_true", help="no magnetometer columns")
    s.add_argument("--soft-tissue", action="store_true", help="add soft-tissue wobble")
    s.add_argument("--off-axis", type=float, default=0.0, help="deg of non-hinge knee rotation")
    s.add_argument("--slip-at", type=float, default=None, help="s: re-mount sensor 2 at this time")
    s.add_argument("--heel-strike", type=float, default=0.0, help="g: heel-strike shock (walking)")
    s.add_argument("--seed", type=int, default=0)
    s.set_defaults(func=cmd_simulate)

    v = sub.add_parser("validate", help="compare against an optical reference")
    v.add_argument("recording", help="recording CSV")
    v.add_argument("--reference", required=True, help="t,q1_w..q1_z,q2_w..q2_z optical orientations")
    v.add_argument("--report", default=None, help="directory for the report plots (PNG)")
    _add_input_options(v)
    _add_pipeline_options(v)
    v.set_defaults(func=cmd_validate)

    w = sub.add_parser("warmup", help="compile the numba kernels now (else the first run does)")
    w.set_defaults(func=cmd_warmup)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, OSError, PipelineParamsError) as err:
        # RecordingError, ReferenceError and friends are ValueErrors whose message names row/column/value
        message = str(err).splitlines()[0] if str(err) else type(err).__name__
        print(f"error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    raise SystemExit(main())
