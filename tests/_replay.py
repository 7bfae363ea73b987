"""Helpers of the truth-leak tests (tests/test_truth_leak.py, tests/test_arm.py): record every
measurement of a closed-loop trial, replay it on another truth, compare the commands."""

from __future__ import annotations

import numpy as np


class Tape:
    """Records what measurement functions return on the first pass and hands the same values
    back, in order, on the replay. The real function still runs on the replay, so both passes
    draw the same random numbers."""

    def __init__(self):
        self.replay = False
        self.seen: dict[str, list] = {}  # stream -> the values recorded
        self.used: dict[str, int] = {}  # stream -> how many the replay has handed back

    def wrap(self, name: str, real):
        """``real`` (a measurement function) recorded, and replayed, as stream ``name``."""
        seen = self.seen.setdefault(name, [])
        self.used[name] = 0

        def measured(*args):
            z = real(*args)
            if self.replay:
                self.used[name] += 1
                return seen[self.used[name] - 1].copy()
            seen.append(np.array(z, copy=True))
            return z

        return measured


class Commands:
    """Hook: the command and the true state of every step."""

    def __init__(self):
        self.u, self.x = [], []

    def step(self, loop, info):
        self.u.append(info.u.copy())
        self.x.append(info.x_true.copy())
