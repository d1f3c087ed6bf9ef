"""The pipeline's online == batch contract, as several pipeline tests check it.

``process`` (batch, optionally in chunks) and ``KneePipeline.update`` fed one sample at a time, as a
live session feeds it, must give the same numbers bit for bit for the same seed.
"""

from __future__ import annotations

import numpy as np

from pipeline import Frame, KneePipeline, PipelineParams, Result, pipeline_for, process
from pipeline.recording import Recording


def run_online(pipe: KneePipeline, rec: Recording) -> list[Frame]:
    """Feed every row of ``rec`` to ``pipe`` in turn; one Frame per row."""
    return [pipe.update(rec.sample(k)) for k in range(len(rec))]


def check_online_equals_batch(
    rec: Recording, *, seed: int, params: PipelineParams | None = None, chunk_size: int | None = None
) -> tuple[KneePipeline, list[Frame], Result]:
    """Assert that the online pipeline ``process`` would use (``pipeline_for``), fed row by row, reads
    the batch angles exactly, and so does ``process`` in chunks of ``chunk_size`` rows when given.

    Returns the online pipeline (after the last row), its frames and the batch Result, for the
    caller's own checks.
    """
    batch = process(rec, params, seed=seed)
    pipe = pipeline_for(rec, params, seed=seed)
    frames = run_online(pipe, rec)
    np.testing.assert_array_equal(np.array([f.angle_deg for f in frames]), batch.angle_deg)
    if chunk_size is not None:
        chunked = process(rec, params, seed=seed, chunk_size=chunk_size)
        np.testing.assert_array_equal(chunked.angle_deg, batch.angle_deg)
    return pipe, frames, batch
