"""No controller or estimator of the closed-loop experiments reads the truth (issue 24, item 6).

A trial is run once and every measurement it takes is recorded (the robot's sensor, through
``sample_measurement``, and the obstacle's motion capture, ``ObstacleScene._measure``). It is
then run again with a *different truth* (other true parameters, another obstacle centre)
while the measurements are replayed from the recording: the commands sent must be the same,
bit for bit, although the true trajectory differs. Any path from the truth to a command
other than through a measurement would break the equality (D- and PS-MPC plan around the
scene's prediction, SuperR-MPC around its obstacle source's: both paths are run). Moving
the obstacle without replaying changes the commands from the first step on.
"""

from __future__ import annotations

import numpy as np
import pytest
from _replay import Commands, Tape

import superr.estimation
import superr.experiments.closed_loop as ecl
import superr.sim.closed_loop as scl
from superr.experiments import crossing, obstacle, racetrack
from superr.experiments.closed_loop import ADAPTIVE, TUNED


def _twice(monkeypatch, first, second):
    """Commands of ``first(hooks)`` and of ``second(hooks)`` on the replayed measurements."""
    tape = Tape()
    robot = tape.wrap("robot", superr.estimation.sample_measurement)
    monkeypatch.setattr(scl, "sample_measurement", robot)
    monkeypatch.setattr(ecl, "sample_measurement", robot)
    monkeypatch.setattr(obstacle.ObstacleScene, "_measure",
                        tape.wrap("obstacle", obstacle.ObstacleScene._measure))
    a, b = Commands(), Commands()
    first((a,))
    tape.replay = True
    second((b,))
    # the replay runs open loop on the new truth, which may end it early (lost control)
    assert 0 < tape.used["robot"] <= len(tape.seen["robot"])
    assert tape.used["obstacle"] <= len(tape.seen["obstacle"])
    return a, b


def _same_commands(a, b, min_steps):
    n = min(len(a.u), len(b.u))
    assert n >= min_steps, (len(a.u), len(b.u))
    np.testing.assert_array_equal(np.array(a.u[:n]), np.array(b.u[:n]))
    gap = np.max(np.abs(np.array(a.x[:n]) - np.array(b.x[:n])))
    assert gap > 1e-3, gap  # the truth did differ


@pytest.mark.parametrize("method", ["SuperR-MPC", ADAPTIVE, TUNED])
def test_racetrack_commands_do_not_depend_on_the_truth(monkeypatch, method):
    spec = racetrack.specs(trials=1, methods=[method], settings={"T": 0.6})[0]
    other = {**spec, "param_seed": spec["param_seed"] + 1}  # other true mass and CoM

    def run(s):
        return lambda hooks: racetrack.trial(s, hooks=hooks)

    a, b = _twice(monkeypatch, run(spec), run(other))
    _same_commands(a, b, 10)


SCENES = {  # experiment: (its settings for the test, the truth moved for the replay)
    "obstacle": ({"T": 0.6}, [0.72, 0.10, 1.0]),
    "crossing": ({"T": 0.6}, [0.75, 0.66, 1.0]),
}


@pytest.mark.parametrize("experiment,method", [
    ("obstacle", "D-MPC"), ("obstacle", ADAPTIVE), ("crossing", "PS-MPC"),
    ("crossing", "SuperR-MPC")])
def test_obstacle_commands_do_not_depend_on_the_truth(monkeypatch, experiment, method):
    mod = {"obstacle": obstacle, "crossing": crossing}[experiment]
    settings, moved_centre = SCENES[experiment]
    spec = obstacle.specs(trials=1, methods=[method], settings=settings)[0]
    moved = {**spec, "settings": {**settings, "obstacle": moved_centre}}
    heavier = obstacle.true_parameters(extra_mass=0.09)

    def second(hooks):
        monkeypatch.setattr(obstacle, "true_parameters", lambda: heavier)
        return mod.trial(moved, hooks=hooks)

    a, b = _twice(monkeypatch, lambda hooks: mod.trial(spec, hooks=hooks), second)
    _same_commands(a, b, 10)


def test_racetrack_parameter_and_noise_seeds_are_disjoint_streams():
    """Parameter seeds and noise seeds never coincide, within a campaign or across base
    seeds (they once were ``trial_seeds(seed)`` and ``trial_seeds(seed + 1)``)."""
    par, noise = set(), set()
    for seed in range(4):
        for s in racetrack.specs(trials=16, seed=seed, methods=["D-MPC"]):
            par.add(s["param_seed"])
            noise.add(s["noise_seed"])
    assert len(par) == 4 * 4 and len(noise) == 4 * 16
    assert not par & noise
    again = racetrack.specs(trials=16, seed=2, methods=["PS-MPC"])
    assert {s["noise_seed"] for s in again} <= noise  # same seed, same streams


def test_planner_obstacle_starts_at_the_tracked_mean():
    s = {**obstacle.SETTINGS, "obstacle": [0.75, 0.05, 1.0]}
    scene = obstacle.ObstacleScene(s, np.random.default_rng(3))
    np.testing.assert_array_equal(scene.constraint.center, scene.tracker.position[:2])
    assert np.linalg.norm(scene.constraint.center - np.array([0.75, 0.05])) > 0  # not truth


def test_joint_filter_tuning_is_a_method_and_the_note_stands_by_adaptive():
    from superr.cli import _method_list
    from superr.experiments.closed_loop import FILTER_NOTE
    from superr.experiments.report import format_mpc_rows

    assert _method_list(f"SuperR-MPC,{TUNED}") == ["SuperR-MPC", TUNED]
    row = {"method": ADAPTIVE, "trials": 0, "successes": 0, "success_rate": None,
           "ci95": None, "paper_success_rate": None, "iteration_ms": None,
           "sensitivity_ms": None, "outcomes": {}}
    assert FILTER_NOTE in format_mpc_rows("t", [row], {})
    assert FILTER_NOTE not in format_mpc_rows("t", [{**row, "method": "SuperR-MPC"}], {})
    ratio = np.diag(ecl.Q_UKF) / np.diag(ecl.Q_JOINT)
    assert "25-250x" in FILTER_NOTE
    np.testing.assert_allclose([ratio.min(), ratio.max()], [25.0, 250.0])
