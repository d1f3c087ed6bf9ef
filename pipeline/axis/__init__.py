"""Knee flexion/extension axis j1, j2 by a particle filter on the hinge-joint constraint (thesis 3.3-3.4).

Layers, kept apart as in ``particles`` (Chopin): ``model`` describes the hinge constraint and its
log-likelihood, ``resampling`` holds the resampling schemes (one contract: ``ancestors = scheme(w, u)``),
``particle_filter`` runs the loop (log-weights, ESS, roughening, divergence, estimate) on the arrays
and tuning of ``filter_state``.
"""

from pipeline.axis.filter_state import AxisParams
from pipeline.axis.model import MODEL_NAMES, SEEL, THESIS
from pipeline.axis.resampling import RESAMPLING_SCHEMES, effective_sample_size

__all__ = ["MODEL_NAMES", "RESAMPLING_SCHEMES", "SEEL", "THESIS", "AxisParams", "effective_sample_size"]
