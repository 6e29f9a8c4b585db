"""Issue 19's plumbing: the feasibility of a reference on the truth plant, the metric over the
feasible samples, and the plant kind through the batched runner, the HIL plant node, the
campaign cases, scenario files' ground and the command line."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from firmware_model.controllers import make_controller
from hil.campaign.cases import random_cases
from hil.can.harness import HilConfig, QuantisedController, run_hil
from hil.cli import main
from hil.sim.batch import run_batch
from hil.sim.faults import ActuatorFault, FaultSchedule
from hil.sim.feasibility import feasibility, feasible_mask
from hil.sim.metrics import feasible_error_metrics
from hil.sim.runner import run
from hil.sim.scenarios import get_scenario, load_scenario
from hil.sim.truth import steady_turn


# -- feasibility --------------------------------------------------------------------------------
def test_circles_are_feasible_and_e4_is_not_where_its_tight_loops_need_the_weak_motor():
    for name in ("E1", "E3"):
        rep = feasibility(get_scenario(name))
        assert rep["infeasible"] == [] and rep["feasible_fraction"] == 1.0, name
        assert rep["worst_ratio"] < 1.0
    e3 = feasibility(get_scenario("E3"))
    assert e3["etas"] == [[1.0, 0.6]]
    rep = feasibility(get_scenario("E4"))
    iv = rep["infeasible"]
    assert len(iv) == 4 and 0.8 < rep["feasible_fraction"] < 0.95
    for k in iv:   # the left loops: the right (outer, 60 %) motor is short of torque
        assert "right torque" in k["why"] and "eta 0.6" in k["why"]
        assert 1.0 < k["worst_ratio"] < 1.5 and 3.0 <= k["t1"] - k["t0"] <= 4.5
    # the second loop is the first one a period (62.8 s) later
    assert iv[2]["t0"] - iv[0]["t0"] == pytest.approx(2 * math.pi / 0.1, abs=0.5)
    # with both motors healthy the figure-eight is feasible: it is the efficiency, not the path
    healthy = dataclasses.replace(get_scenario("E4"), faults=FaultSchedule())
    assert feasibility(healthy)["infeasible"] == []
    # and the check agrees with steady_turn at the worst sample (left loop at R ~ 2.1 m)
    worst = iv[0]["at"]
    v, w = get_scenario("E4").trajectory.speed_and_yaw_rate(worst)
    st = steady_turn(v, v / w, eta=(1.0, 0.6))
    assert st["tau_R"] > 0.6 * 40.0 * 0.95


def test_an_actuator_loss_that_starts_late_makes_only_the_later_loops_infeasible():
    late = dataclasses.replace(get_scenario("E4"), faults=FaultSchedule(
        actuator=(ActuatorFault(side="right", eta=0.6, start=60.0),)))
    iv = feasibility(late)["infeasible"]
    assert len(iv) == 2 and all(k["t0"] >= 60.0 for k in iv)


def test_feasible_error_metrics_count_only_the_feasible_window_samples():
    t = np.arange(0, 10.01, 0.01)
    e = np.where((t > 4) & (t < 6), 5.0, 0.1)
    rep = {"step_s": 0.25, "infeasible": [{"t0": 4.25, "t1": 5.75}]}
    ok = feasible_mask(t, rep)
    assert not ok[(t > 4.0) & (t < 6.0)].any() and ok[t < 3.9].all() and ok[t > 6.1].all()
    m = feasible_error_metrics(t, e, ok, (2.0, 10.0))
    assert m["max_pos_err_feasible_m"] == pytest.approx(0.1)
    assert m["rms_pos_err_feasible_m"] == pytest.approx(0.1)
    assert 0.7 < m["feasible_share"] < 0.8
    whole = feasible_error_metrics(t, e, np.ones_like(t, dtype=bool), (2.0, 10.0))
    assert whole["max_pos_err_feasible_m"] == 5.0 and whole["feasible_share"] == 1.0
    none = feasible_error_metrics(t, e, np.zeros_like(t, dtype=bool), (2.0, 10.0))
    assert none["max_pos_err_feasible_m"] is None and none["feasible_share"] == 0.0


# -- the plant kind through the runners --------------------------------------------------------
def test_run_batch_on_the_truth_plant_is_bit_identical_to_single_truth_runs():
    cases = random_cases(3, 5, "stress", ["ftc-fixed"], duration=1.0, plant="truth")
    scen = [c.scenario() for c in cases]
    res = run_batch(scen, "ftc-fixed", [c.seed for c in cases], record=True, plant="truth")
    paper = run_batch(scen, "ftc-fixed", [c.seed for c in cases], record=True)
    assert not np.array_equal(res.state, paper.state)   # the plant kind reaches the batch
    ctrl = make_controller("ftc-fixed")
    for j in range(len(cases)):
        r = run(scen[j], ctrl, seed=cases[j].seed, plant="truth")
        assert np.array_equal(r.trace.state, res.state[:, j]), j
        assert r.metrics == res.metrics[j]


def test_hil_lockstep_on_the_truth_plant_equals_the_direct_truth_run():
    E3 = get_scenario("E3")
    direct = run(E3, QuantisedController(make_controller("pid")), seed=2, duration=2.0,
                 plant="truth")
    hil = run_hil(E3, make_controller("pid"), seed=2, duration=2.0,
                  config=HilConfig(plant="truth"))
    paper = run_hil(E3, make_controller("pid"), seed=2, duration=2.0)
    assert float(np.abs(direct.trace.state - hil.run.trace.state).max()) <= 1e-3
    assert float(np.abs(paper.run.trace.state - hil.run.trace.state).max()) > 1e-3


def test_a_campaign_case_carries_its_plant():
    c = random_cases(1, 0, "stress", ["ftc-fixed"], plant="truth")[0]
    assert c.plant == "truth" and dataclasses.asdict(c)["plant"] == "truth"
    assert random_cases(1, 0, "stress", ["ftc-fixed"])[0].plant == "paper"


def test_a_scenario_files_ground_reaches_the_truth_plant_only(tmp_path):
    body = ('duration = 3.0\ninitial_pose = [0.0, 0.0, 0.0]\n[trajectory]\ntype = "line"\n'
            'x0 = 0.0\ny0 = 0.0\nheading_rad = 0.0\nspeed = 1.0\n')
    flat = tmp_path / "flat.toml"
    hill = tmp_path / "hill.toml"
    flat.write_text(body)
    hill.write_text(body + "[ground]\nslope_x = 0.2\n")
    sc_flat, sc_hill = load_scenario(flat), load_scenario(hill)
    assert sc_hill.ground.slope_x == 0.2 and sc_flat.ground.slope_x == 0.0
    runs = {(n, p): run(sc, make_controller("pid"), seed=0, plant=p)
            for n, sc in (("flat", sc_flat), ("hill", sc_hill)) for p in ("paper", "truth")}
    assert np.array_equal(runs["flat", "paper"].trace.state, runs["hill", "paper"].trace.state)
    # climbing a 0.2 rad grade needs more torque than the flat
    assert runs["hill", "truth"].trace.tau_cmd[50:].mean() > \
        runs["flat", "truth"].trace.tau_cmd[50:].mean() + 1.0
    bad = tmp_path / "bad.toml"
    bad.write_text(body + "[ground]\nslope_x = 2.0\n")
    with pytest.raises(Exception, match=r"bad\.toml\.ground\.slope_x: 2\.0 is outside"):
        load_scenario(bad)


# -- the command line ---------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [
    ["simulate"], ["hil"], ["campaign", "--random", "1"], ["demo"], ["reproduce"], ["tune"]])
def test_every_simulating_command_refuses_an_unknown_plant(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--plant", "moon"])
    assert exc.value.code == 2
    assert "argument --plant: invalid choice: 'moon'" in capsys.readouterr().err


def test_scenarios_command_reports_e4s_infeasible_intervals(capsys):
    assert main(["scenarios", "--scenario", "E1", "--scenario", "E4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    by = {r["scenario"]: r for r in out["scenarios"]}
    assert by["E1"]["infeasible"] == [] and len(by["E4"]["infeasible"]) == 4
    assert main(["scenarios", "--scenario", "E9"]) == 2
    assert "unknown scenario 'E9'" in capsys.readouterr().err


# -- the 1,000-case stress campaign on the truth plant (opt-in: pytest -m slow) ----------------
@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="issue 19 target not met yet: on the truth plant the "
                   "ftc loses vehicles and isolates healthy sensors (docs/campaigns.md, 'The "
                   "stress campaign on the truth plant'); strict, so a fix makes it fail here")
def test_stress_campaign_on_the_truth_plant_loses_no_vehicle_and_isolates_nothing(request):
    """1,000 stress cases (seed 0, ftc-fixed, 20 s) on the truth plant: no lost vehicle
    (position estimate > 0.5 m off with healthy sensors) and no false isolation. About
    15-25 min on two free cores; run with ``pytest -m slow tests/test_feasibility.py``."""
    if "slow" not in (request.config.getoption("-m") or ""):
        pytest.skip("opt-in: pytest -m slow (a 1,000-case campaign)")
    from benchmarks.campaign_truth import run_part, summary

    cases = random_cases(1000, 0, "stress", ["ftc-fixed"], plant="truth")
    rows = []
    for i in range(0, len(cases), 250):
        rows += run_part(cases[i:i + 250], "truth")
    s = summary(rows)
    print(json.dumps({k: v for k, v in s.items() if not k.endswith("examples")}))
    assert s["cases"] == 1000 and s["non_finite"] == 0
    assert s["lost_vehicles"] == 0, s["lost_examples"]
    assert s["false_isolation_cases"] == 0, s["false_isolation_examples"]
