"""Uncertainty-source plugins (each one source of error, registered by name)."""

from .base import (
    SOURCES,
    Contribution,
    PropagationContext,
    UncertaintySource,
    available_sources,
    get_source,
    register_source,
)
from .sources import Parameters, ProcessNoise, StateEstimate

__all__ = [
    "Contribution",
    "ObstacleEstimate",
    "Parameters",
    "ProcessNoise",
    "PropagationContext",
    "SOURCES",
    "StateEstimate",
    "UncertaintySource",
    "available_sources",
    "get_source",
    "register_source",
]


def __getattr__(name):
    if name == "ObstacleEstimate":
        from .obstacle import ObstacleEstimate

        return ObstacleEstimate
    raise AttributeError(f"module 'superr.uncertainty' has no attribute {name!r}")
