"""Simulation: the "true" plant the controllers are judged on."""

from .plant import Plant

__all__ = ["Plant"]
