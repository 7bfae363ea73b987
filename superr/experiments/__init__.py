"""Monte Carlo campaigns (:mod:`.campaign`) and their reports (:mod:`.report`).

Names are loaded lazily so ``import superr.experiments`` stays cheap.
"""

_CAMPAIGN = ("run_campaign", "trial_seeds", "rng_for", "to_jsonable", "load_results",
             "CampaignFileError", "CampaignMismatchError", "TrialError")
_REPORT = ("wilson_interval", "summarise", "format_table", "format_ci", "percentiles_ms")
__all__ = list(_CAMPAIGN + _REPORT)


def __getattr__(name):
    if name in _CAMPAIGN:
        from . import campaign

        return getattr(campaign, name)
    if name in _REPORT:
        from . import report

        return getattr(report, name)
    raise AttributeError(f"module 'superr.experiments' has no attribute {name!r}")
