"""KneeTrack's knee-angle pipeline: pure numpy/scipy/numba, no web, never imports ``app``.

pipe = KneePipeline(PipelineParams(), rng=np.random.default_rng(0))
frame = pipe.update(sample)          # online, one Sample -> one Frame
result = process(recording)          # batch, same numbers
"""

from pipeline._numba_cache import configure as _configure_numba_cache

_configure_numba_cache()

from pipeline.knee import (  # noqa: E402
    EVENT_NAMES,
    Frame,
    KneePipeline,
    ParticleCloud,
    PipelineParams,
    PipelineParamsError,
    Result,
    Summary,
    pipeline_for,
    process,
)

__all__ = [
    "EVENT_NAMES",
    "Frame",
    "KneePipeline",
    "ParticleCloud",
    "PipelineParams",
    "PipelineParamsError",
    "Result",
    "Summary",
    "pipeline_for",
    "process",
]
