"""Warning categories of superr (filter them with ``warnings.filterwarnings``)."""

from __future__ import annotations


class SuperrWarning(UserWarning):
    """Base category of superr warnings."""


class PluginWarning(SuperrWarning):
    """An entry-point plugin could not be loaded and was skipped."""


class ConvergenceWarning(SuperrWarning):
    """An iterative method stopped at its iteration limit before converging.

    :meth:`superr.Solver.solve` warns so when its SQP stops at ``max_iter`` (the plan's
    ``status`` is "max_iter"). The MPC's real-time iterations stop at their cap by design
    and do not warn: each step's record says how its SQP ended."""
