"""KneeTrack's knee-angle pipeline: pure numpy/scipy/numba, no web, never imports ``app``.

pipe = KneePipeline(PipelineParams(), rng=np.random.default_rng(0))
frame = pipe.update(sample)          # online, one Sample -> one Frame
result = process(recording)          # batch, same numbers
"""

from pipeline.knee import (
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
