"""KneeTrack's knee-angle pipeline: pure numpy/scipy/numba, no web, never imports ``app``."""
