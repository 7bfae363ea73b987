"""Warning categories of superr (filter them with ``warnings.filterwarnings``)."""

from __future__ import annotations


class SuperrWarning(UserWarning):
    """Base category of superr warnings."""


class PluginWarning(SuperrWarning):
    """An entry-point plugin could not be loaded and was skipped."""


class ConvergenceWarning(SuperrWarning):
    """An iterative method stopped at its iteration limit before converging."""
