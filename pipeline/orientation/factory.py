"""Build an orientation filter by name."""

from __future__ import annotations

from typing import Final

from pipeline.orientation.aqua import AquaFilter, AquaParams
from pipeline.orientation.base import OrientationFilter
from pipeline.orientation.vqf_filter import VqfFilter, VqfParams

#: Names ``make_orientation_filter`` accepts.
FILTER_NAMES: Final[tuple[str, ...]] = ("aqua", "vqf")

#: The filter to use unless told otherwise: the more accurate one on BROAD (benchmarks/results/broad.md).
DEFAULT_FILTER: Final[str] = "vqf"


class UnknownFilterError(ValueError):
    """The filter name is not one of FILTER_NAMES, or params do not belong to it."""


def make_orientation_filter(
    name: str, *, rate_hz: float, params: AquaParams | VqfParams | None = None
) -> OrientationFilter:
    """A fresh filter.

    Args:
        name: one of ``FILTER_NAMES`` ("aqua", "vqf").
        rate_hz: nominal sample rate, Hz (VQF needs it; AQUA uses each sample's dt).
        params: ``AquaParams`` for "aqua", ``VqfParams`` for "vqf", or None for the defaults.
    """
    if name == "aqua":
        if params is not None and not isinstance(params, AquaParams):
            raise UnknownFilterError(f"params for 'aqua' must be AquaParams, got {type(params).__name__}")
        return AquaFilter(params, rate_hz=rate_hz)
    if name == "vqf":
        if params is not None and not isinstance(params, VqfParams):
            raise UnknownFilterError(f"params for 'vqf' must be VqfParams, got {type(params).__name__}")
        return VqfFilter(params, rate_hz=rate_hz)
    raise UnknownFilterError(f"unknown orientation filter name {name!r}; expected one of {FILTER_NAMES}")
