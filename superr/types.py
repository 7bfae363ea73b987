"""Transitional alias of :mod:`superr.validation` (removed before 0.2.0 ships)."""

from .estimate import Estimate  # noqa: F401
from .validation import *  # noqa: F401,F403
from .validation import _finite  # noqa: F401
