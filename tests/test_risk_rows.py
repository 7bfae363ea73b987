"""The joint-budget rows of the racetrack and the arm (issue 23): the method's name, its
MPC's budget, the ``--budget`` option, and the cross-term probe of the racetrack."""

import numpy as np
import pytest

import superr
from superr import cli
from superr.experiments import closed_loop as cl
from superr.experiments import racetrack as rt
from superr.experiments.cross_term import CrossTermProbe, format_summary


def test_the_budget_method_names_its_budget():
    name = cl.budget_method(0.05)
    assert name == "SuperR-MPC (Δ=0.05 joint)"
    assert cl.method_budget(name) == 0.05 and cl.base_method(name) == "SuperR-MPC"
    assert cl.method_budget("SuperR-MPC") is None and cl.base_method("PS-MPC") == "PS-MPC"
    risk = cl.method_risk(name, 0.02, ["inner_wall", "outer_wall"])
    assert isinstance(risk, superr.RiskBudget) and risk.total == 0.05
    assert risk.allocation == "iterative" and risk.others == 0.02
    assert risk.groups == [("inner_wall+outer_wall", ("inner_wall", "outer_wall"), 0.05)]
    assert cl.method_risk(name, 0.02).groups[0][1] is None  # no names: the whole plan
    assert cl.method_risk("SuperR-MPC", 0.02) == 0.02
    assert cl.uses_superr_sources(name)
    with pytest.raises(superr.InputError, match="budget"):
        cl.method_risk("SuperR-MPC (Δ=1.5 joint)", 0.02)
    with pytest.raises(superr.InputError, match="method"):
        cl.run_trial(method="SuperR-MPC (joint)", reference=None, keepout=None, scene={},
                     T=0.1, N=5, dt=0.025, control_dt=0.01, delta=0.02, Sp=np.eye(4),
                     p_true=cl.P_NOMINAL, x0=cl.hover_state([0, 0, 1]),
                     rng=np.random.default_rng(0))


class _Reports:
    """Hook: every step's joint-budget report total and the step's first-knot back-off."""

    def __init__(self):
        self.totals = []

    def step(self, loop, info):
        risk = loop.mpc.risk
        self.totals.append(None if risk is None or risk.report is None else risk.report.total)


def test_a_racetrack_trial_under_a_joint_budget_keeps_its_bound():
    sp = rt.specs(trials=1, methods=["SuperR-MPC", cl.budget_method(0.05)],
                  settings={"T": 0.3})
    hooks = [_Reports(), _Reports()]
    out = [rt.trial(s, hooks=[h]) for s, h in zip(sp, hooks, strict=True)]
    assert all(o["success"] for o in out)
    assert all(t is None for t in hooks[0].totals)  # per-row δ: no budget runs
    totals = [t for t in hooks[1].totals if t is not None]
    assert len(totals) >= len(hooks[1].totals) - 1  # (the first step: no report before it)
    assert max(totals) <= 0.05 * (1 + 1e-9)  # the walls' rows; the rotor bounds keep δ
    # the guarantee over the whole plan costs back-off: every row gets well under 0.02
    assert out[1]["mean_backoff"] > 1.5 * out[0]["mean_backoff"]


@pytest.mark.parametrize("cmd", ["racetrack", "arm"])
@pytest.mark.parametrize("value", ["0", "1", "nan", "x"])
def test_a_bad_budget_is_one_line_and_exit_2(cmd, value, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        cli.main([cmd, "--budget", value, "--out", str(tmp_path)])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert exc.value.code == 2 and len(err) == 1, err
    assert err[0].startswith("superr: error:") and "--budget" in err[0], err


def test_budget_adds_one_method_and_leaves_the_default_list_alone(monkeypatch, tmp_path,
                                                                  capsys):
    seen = []

    def fake_run(**kw):
        seen.append(kw.get("methods"))
        return []

    monkeypatch.setattr(rt, "run", fake_run)
    base = ["--trials", "1", "--out", str(tmp_path), "--quiet", "--no-record"]
    assert cli.main(["racetrack", *base]) == 0
    assert cli.main(["racetrack", *base, "--budget", "0.05"]) == 0
    assert cli.main(["racetrack", *base, "--methods", "D-MPC", "--budget", "0.1"]) == 0
    assert seen[0] is None  # the default: the module's own list, unchanged
    assert seen[1] == [*cl.ALL_METHODS, "SuperR-MPC (Δ=0.05 joint)"]
    assert seen[2] == ["D-MPC", "SuperR-MPC (Δ=0.1 joint)"]


def test_the_arm_budget_option_adds_its_method(monkeypatch, tmp_path):
    from superr.experiments import arm

    seen = []
    monkeypatch.setattr(arm, "run", lambda **kw: seen.append(kw.get("methods")) or [])
    base = ["--payloads", "1", "--seeds", "1", "--out", str(tmp_path), "--quiet"]
    assert cli.main(["arm", *base]) == 0
    assert cli.main(["arm", *base, "--methods", "SuperR-MPC", "--budget", "0.05"]) == 0
    assert seen == [None, ["SuperR-MPC", "SuperR-MPC (Δ=0.05 joint)"]]


def test_the_cross_term_probe_compares_like_with_like():
    sp = rt.specs(trials=1, methods=[cl.ADAPTIVE], settings={"T": 0.2})[0]
    probe = CrossTermProbe(every=5)
    assert rt.trial(sp, hooks=[probe])["success"]
    assert len(probe.rows) == 4
    late = probe.rows[-1]  # the joint filter has correlated its errors by then
    assert late["max_corr"] > 0.1
    assert late["trace"].shape == (21,) and np.all(np.isfinite(late["trace"]))
    assert abs(late["trace"][0]) < 1e-9  # knot 0: no propagation, the same Σx0
    assert np.max(np.abs(late["trace"])) > 1e-3  # ... and the cross term acts after it
    text = format_summary({"trials": 1, "seed": 0, "steps": 4, "outcomes": ["success"],
                           **{k: {"median": 0.01, "max_abs": 0.02} for k in
                              ("trace_N", "trace_N_first_second", "trace_N_after",
                               "trace_mean", "backoff_mean", "max_corr")}})
    assert "+1.00 %" in text


def test_an_arm_trial_budgets_its_collision_constraints_only():
    from superr.experiments import arm
    from superr.experiments.arm_trial import COLLISION

    class Budget:
        def step(self, loop, info):
            self.groups = loop.mpc.risk.groups
            self.names = [c.name for c in loop.mpc.problem.constraints]
            self.report = loop.mpc.risk.report

    spec = arm.specs(1, 1, methods=[cl.budget_method(0.05)], settings={"T": 0.1})[0]
    h = Budget()
    arm.trial(spec, hooks=[h])
    (grp,) = h.groups
    assert sorted(h.names[i] for i in grp.index) == sorted(COLLISION) and grp.total == 0.05
    assert h.report is not None and h.report.total <= 0.05 * (1 + 1e-9)
