"""The arm experiment (issue 22): a short trial's record, common random numbers across the
methods, no truth in any command (measurements replayed on another truth), CLI errors."""

from __future__ import annotations

import numpy as np
import pytest
from _replay import Commands, Tape

import superr.experiments.arm_trial as at
import superr.sim.closed_loop as scl
from superr.cli import main
from superr.experiments import arm

SHORT = {"T": 0.16}  # 8 control steps


def _spec(method, settings=SHORT, **kw):
    return {**arm.specs(2, 2, 0, methods=[method], settings=settings)[0], **kw}


@pytest.mark.parametrize("method", ["SuperR-MPC", arm.FIXED])
def test_a_short_trial_runs_and_records_its_fields(method):
    r = arm.trial(_spec(method))
    for key in ("success", "outcome", "steps", "iteration_samples_ms", "mean_backoff",
                "tracking_rmse", "goal_error", "min_table", "min_obstacle",
                "max_torque_ratio", "p_true", "p_est_final", "hand_path"):
        assert key in r, key
    assert r["steps"] == 8 and len(r["iteration_samples_ms"]) == 8
    assert r["outcome"] == "goal"  # 0.16 s: far from the goal, nothing hit
    assert r["min_table"] > 0 and r["min_obstacle"] > 0
    assert r["mean_backoff"] > 0 and 0 < r["max_torque_ratio"] <= 1 + 1e-9


def test_the_methods_see_the_same_draws():
    specs = arm.specs(2, 3, 5)
    by = {}
    for s in specs:
        by.setdefault((s["param_set"], s["noise_seed"]), set()).add(
            (s["payload_seed"], s["seed"]))
    assert len(by) == 6 and all(len(v) == 1 for v in by.values())
    assert len({s["payload_seed"] for s in specs}) == 2
    assert len({s["seed"] for s in specs}) == 3
    p = [arm.true_payload(s["payload_seed"]) for s in specs[:3]]
    assert not np.allclose(p[0], arm.true_payload(specs[3]["payload_seed"]))  # set 1
    np.testing.assert_array_equal(p[0], arm.true_payload(specs[0]["payload_seed"]))
    # the draws are the prior's: 200 payloads, mass mean and spread within Monte Carlo error
    m = np.array([arm.true_payload(k)[0] for k in range(200)])
    assert abs(m.mean() - 1.5) < 4 * 0.3 / np.sqrt(200) and 0.25 < m.std() < 0.35


@pytest.mark.parametrize("method", ["D-MPC", "Adaptive-SuperR-MPC"])
def test_commands_do_not_depend_on_the_truth(monkeypatch, method):
    s = {**arm.SETTINGS, **SHORT}
    spec = _spec(method)
    tape = Tape()
    enc = tape.wrap("encoders", scl.sample_measurement)
    monkeypatch.setattr(scl, "sample_measurement", enc)
    monkeypatch.setattr(at, "sample_measurement", enc)
    monkeypatch.setattr(at.ArmObstacle, "measure", tape.wrap("detector", at.ArmObstacle.measure))
    a, b = Commands(), Commands()
    at.run_arm_trial(spec, s, arm.true_payload(spec["payload_seed"]), (a,))
    tape.replay = True
    moved = {**s, "obstacle": [0.60, 0.05, 0.32]}  # another obstacle, a heavier payload
    at.run_arm_trial(spec, moved, np.array([2.2, 0.01, -0.02, 0.12]), (b,))
    assert tape.used["encoders"] == len(tape.seen["encoders"])
    assert tape.used["detector"] == len(tape.seen["detector"]) > 0
    assert len(a.u) == len(b.u) == 8
    np.testing.assert_array_equal(np.array(a.u), np.array(b.u))
    assert np.max(np.abs(np.array(a.x) - np.array(b.x))) > 1e-4  # the truth did differ


def test_cli_bad_argument_is_one_line_exit_2(capsys):
    from superr.experiments.arm_cli import method_list
    from superr.experiments.arm_trial import KNOWN

    assert method_list(",".join(KNOWN)) == list(KNOWN)  # every name passes --methods
    with pytest.raises(SystemExit) as exc:
        main(["arm", "--seeds", "0"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("superr: error:") and "--seeds" in err[0]
    with pytest.raises(SystemExit) as exc:
        main(["arm", "--methods", "E-MPC"])
    assert exc.value.code == 2
