"""Trial functions for tests/test_campaign.py (importable by pool, Dask and subprocess workers)."""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from superr.experiments.campaign import rng_for, run_campaign, trial_seeds


def make_specs(n: int, seed: int = 7, **extra) -> list[dict]:
    """``n`` specs ``t000..`` with seeds spawned from ``seed`` and two methods."""
    return [{"key": f"t{i:03d}", "seed": s, "method": ("a", "b")[i % 2], **extra}
            for i, s in enumerate(trial_seeds(seed, n))]


def noisy_trial(spec: dict) -> dict:
    """A deterministic-from-the-spec trial returning numpy types."""
    rng = rng_for(spec)
    x = rng.normal(size=8)
    return {"method": spec["method"], "success": np.bool_(x.mean() < 0.3),
            "value": np.float64(x.sum()), "draws": x[:3], "n": np.int64(x.size)}


def slow_trial(spec: dict) -> dict:
    """``noisy_trial`` after sleeping ``$SUPERR_TEST_SLEEP`` seconds (0 by default)."""
    time.sleep(float(os.environ.get("SUPERR_TEST_SLEEP", "0")))
    return noisy_trial(spec)


def logging_trial(spec: dict) -> dict:
    """``noisy_trial`` that also appends its key to the file ``spec["log"]`` (counts calls)."""
    with open(spec["log"], "a") as f:
        f.write(spec["key"] + "\n")
    return noisy_trial(spec)


def failing_trial(spec: dict) -> dict:
    """``noisy_trial``, except that trial ``t003`` raises."""
    if spec["key"] == "t003":
        raise ValueError("trial t003 exploded")
    return noisy_trial(spec)


def main(argv: list[str]) -> None:
    """``main([RESULTS, N])``: the kill test's victim, a 2-worker campaign of slow trials."""
    run_campaign(slow_trial, make_specs(int(argv[1])), argv[0], workers=2, progress=False)


if __name__ == "__main__":
    main(sys.argv[1:])
