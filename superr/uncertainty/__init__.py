"""Uncertainty-source plugins (each one source of error, registered by name)."""

from .base import (
    SOURCES,
    BatchKernel,
    Contribution,
    Factor,
    PropagationContext,
    UncertaintySource,
    available_sources,
    get_source,
    register_source,
)
from .obstacle import ObstacleEstimate  # registers "obstacle_estimate"
from .sources import JointEstimate, Parameters, ProcessNoise, StateEstimate

__all__ = [
    "BatchKernel",
    "Contribution",
    "Factor",
    "JointEstimate",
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

