"""Speed of the whole pipeline per sample pair, against particle count and the vqf C++ filter.

    .venv/bin/python benchmarks/speed.py [--repeats 7]

Whole pipeline = both orientation filters + particle filter + heading/angle + ROM, batch ``process``
on a simulated 60 s, 100 Hz squat recording (compile time excluded: one warm-up run). Medians of
``--repeats`` runs in one process; this machine is shared, so compare ratios within one run.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.machine import cpu_model
from pipeline import PipelineParams, process
from pipeline.simulate import SimParams, simulate


def median_time(fn: object, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    sim = simulate(SimParams(exercise="walking", duration_s=60.0), np.random.default_rng(0))
    rec = sim.recording
    n = len(rec)
    print("# Speed benchmark")
    print(f"command: `.venv/bin/python benchmarks/speed.py --repeats {args.repeats}`  ")
    print(f"machine: {os.cpu_count()} cores, {cpu_model()}; recording {n} samples (60 s at 100 Hz, 9D)\n")
    print("| configuration | s per 60 s recording (median) | µs per sample pair |")
    print("|---|---|---|")
    for filt in ("vqf", "aqua"):
        for n_particles in (100, 200, 300, 500, 1000):
            params = PipelineParams(orientation=filt, n_particles=n_particles)
            process(rec, params, seed=0)  # compile / warm caches
            dt = median_time(lambda p=params: process(rec, p, seed=0), args.repeats)
            print(f"| {filt}, N = {n_particles} | {dt:.3f} | {dt / n * 1e6:.1f} |")
    import vqf

    def vqf_both() -> None:
        for g, a, m in ((rec.gyr1, rec.acc1, rec.mag1), (rec.gyr2, rec.acc2, rec.mag2)):
            f = vqf.VQF(0.01)
            f.updateBatch(np.ascontiguousarray(g), np.ascontiguousarray(a), np.ascontiguousarray(m))

    dt = median_time(vqf_both, args.repeats)
    print(f"| vqf C++ alone (both sensors, 9D, updateBatch) | {dt:.3f} | {dt / n * 1e6:.1f} |")


if __name__ == "__main__":
    main()
