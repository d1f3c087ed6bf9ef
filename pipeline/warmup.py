"""Compile the pipeline's numba kernels ahead of use: ``python -m pipeline warmup``.

The first run of a version of the pipeline compiles its kernels (about 45 s on this project's 2-core
machine) and caches them on disk (``pipeline._numba_cache``); later processes load them in about a
second. ``make run`` calls this before it starts the server, so the demo session shows a live knee at
once instead of a blank page for the first minute; the CLI says when it is about to compile.
"""

from __future__ import annotations

import time

import numpy as np

from pipeline._numba_cache import compiled
from pipeline.knee import PipelineParams, process
from pipeline.orientation import FILTER_NAMES
from pipeline.simulate import SimParams, simulate

__all__ = ["compiled", "warm_up"]


def warm_up() -> float:
    """Run every orientation filter, with and without magnetometers, on 2 s of simulated squats.

    Returns the wall time, s (about 1 s once cached).
    """
    t0 = time.perf_counter()
    for magnetometer in (True, False):
        sim = simulate(SimParams(duration_s=2.0, magnetometer=magnetometer), np.random.default_rng(0))
        for name in FILTER_NAMES:
            process(sim.recording, PipelineParams(orientation=name), seed=0)
    return time.perf_counter() - t0
