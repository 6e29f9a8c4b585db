"""The fair tuning procedure: one cost (E1 + E2), one bound rule, one budget for every
controller; deterministic, and its committed output traceable and within those rules."""

import json
import re

import pytest

from firmware_model.controllers import BASE_CONTROLLERS, TUNED_GAINS_FILE, make_controller
from hil.campaign import tuning
from hil.campaign.tuning import CASCADE_CAPS, OUTER_LOOP, POPULATION, cost, search_space
from hil.cli import main


def test_tune_is_deterministic_and_respects_the_budget():
    a = tuning.tune("smc", budget=POPULATION, seed=3, duration=4.0)
    b = tuning.tune("smc", budget=POPULATION, seed=3, duration=4.0)
    assert a["gains"] == b["gains"] and a["cost"] == b["cost"]
    # the same population for every controller, whatever its number of free gains
    assert a["evaluations"] == POPULATION == a["population"]
    assert a["scenarios"] == ["E1", "E2"] and a["sim_seed"] in tuning.DEVELOPMENT_SEEDS
    # the best gain set's cost is reproducible from the gains alone
    assert cost("smc", a["gains"], duration=4.0) == a["cost"]


def test_tuning_improves_on_bad_gains():
    bad = {"k_x": 0.06, "k_y": 0.02, "k_theta": 0.06}
    res = tuning.tune("smc", budget=POPULATION * 2, seed=0, duration=10.0)
    assert res["evaluations"] == 2 * POPULATION
    assert res["cost"] < cost("smc", bad, duration=10.0)


def test_cost_sees_the_noise():
    # the cost is E1's plus E2's: the noisy scenario must weigh in (a noise-blind cost was
    # how the baselines got gains that a 0.5 m GNSS noise breaks)
    g = {"k_x": 1.0, "k_y": 1.0, "k_theta": 2.0}
    j = cost("smc", g, duration=6.0)
    e1 = tuning._run_cost("smc", g, "E1", tuning.DEFAULT, 0, 6.0)
    e2 = tuning._run_cost("smc", g, "E2", tuning.DEFAULT, 0, 6.0)
    assert j == pytest.approx(e1 + e2) and e1 > 0 and e2 > 0 and e2 != e1


def test_cost_refuses_held_out_seeds():
    with pytest.raises(ValueError, match="held out"):
        cost("pid", {}, seed=5, duration=1.0)


@pytest.mark.parametrize("name", BASE_CONTROLLERS)
def test_every_controller_has_the_same_bound_rule(name):
    space = search_space(name)
    roles = OUTER_LOOP[name]
    assert {"position", "heading"} <= set(roles.values())
    for gain, role in roles.items():
        lo, hi = space[gain]
        assert lo < hi <= CASCADE_CAPS[role], (name, gain)
    assert set(space) == set(make_controller(name).gains.TUNED)
    assert tuning.population(name) == POPULATION


def test_save_tuned_merges_and_records_command(tmp_path):
    path = tmp_path / "g.json"
    tuning.save_tuned("pid", {"gains": {"kp": 1.0}, "cost": 0.1}, "tmv-ftc tune --controller pid",
               path=path)
    tuning.save_tuned("smc", {"gains": {"k_x": 1.0}, "cost": 0.2}, "tmv-ftc tune --controller smc",
               path=path)
    data = json.loads(path.read_text())
    assert set(data["controllers"]) == {"pid", "smc"}
    assert data["controllers"]["pid"]["command"] == "tmv-ftc tune --controller pid"
    assert [p.name for p in tmp_path.iterdir()] == ["g.json"]  # no temporary file left


#: The controllers whose committed gains come from the fair procedure (docs/experiments.md §8):
#: all four (ftc since issue 19's fourth stop, on its final design, §8.6).
FAIRLY_TUNED = ("pid", "smc", "ekf", "ftc")


def test_committed_tuned_gains_are_fair_used_and_reproducible_by_command():
    data = json.loads(TUNED_GAINS_FILE.read_text())
    budgets = set()
    for name in FAIRLY_TUNED:
        entry = data["controllers"][name]
        assert entry["command"].startswith(f"tmv-ftc tune --controller {name} ")
        assert entry["scenarios"] == ["E1", "E2"]
        assert entry["sim_seed"] in tuning.DEVELOPMENT_SEEDS
        assert entry["population"] == POPULATION
        budgets.add((entry["budget"], entry["seed"]))
        for gain, (lo, hi) in search_space(name).items():
            assert lo <= entry["gains"][gain] <= hi, (name, gain)
        ctrl = make_controller(name)
        assert ctrl.gain_source == TUNED_GAINS_FILE.name
        for k, v in entry["gains"].items():
            assert getattr(ctrl.gains, k) == v
    assert len(budgets) == 1  # the same budget and optimiser seed for all


@pytest.mark.parametrize("argv, pattern", [
    (["tune", "--evaluate", "5-x"], r"argument --evaluate: expected seeds A-B"),
    (["tune", "--evaluate", "14-5"], r"argument --evaluate: expected seeds A-B"),
    (["tune", "--evaluate", "0-4", "--write"], r"--evaluate writes no gains"),
    (["tune", "--evaluate", "0-4", "--gains", "/nonexistent.json"],
     r"--gains '/nonexistent.json': is not a tuned-gains JSON file"),
    (["tune", "--gains", "g.json", "--dry-run"], r"--gains goes with --evaluate only"),
])
def test_tune_cli_refuses_bad_input_before_work(argv, pattern, monkeypatch, capsys):
    def reached(*a, **k):
        raise AssertionError("long work started before validation refused the input")

    monkeypatch.setattr(tuning, "tune", reached)
    monkeypatch.setattr(tuning, "evaluate", reached)
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    assert re.search(pattern, err), err


def test_tune_cli_evaluate_reports_worst_and_mean(monkeypatch, capsys):
    seen = {}

    def fake(name, scenarios, seeds, gains=None, workers=1):
        seen[name] = list(seeds)
        return {sc: {"worst": 0.5, "mean": 0.25} for sc in scenarios}

    monkeypatch.setattr(tuning, "evaluate", fake)
    assert main(["tune", "--controller", "pid", "--evaluate", "5-14", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert seen == {"pid": list(range(5, 15))} and out["seeds"] == [5, 14]
    assert out["max_pos_err_ss_m"]["pid"]["E4"] == {"worst": 0.5, "mean": 0.25}


def test_evaluate_runs_the_seeds():
    res = tuning.evaluate("pid", ("E1",), range(0, 2))
    one = tuning._one_run(("pid", None, "E1", 1))
    assert res["E1"]["worst"] >= one and res["E1"]["mean"] <= res["E1"]["worst"]


def test_decided_gains_are_left_out_of_the_search_and_kept(tmp_path):
    # a gain fixed by a design decision (the gain file's 'decided' entry, as ftc's eps_s)
    res = tuning.tune("smc", budget=POPULATION, seed=1, duration=2.0, decided={"k_x": 0.3})
    assert res["gains"]["k_x"] == 0.3 and "k_x" not in res["bounds"]
    assert set(res["bounds"]) == set(search_space("smc")) - {"k_x"}
    from hil.cli.tune import _decided

    path = tmp_path / "g.json"
    path.write_text(json.dumps({"controllers": {"ftc": {
        "gains": {"eps_s": 0.5, "k_x": 0.9}, "decided": {"eps_s": "by decision"}}}}))
    assert _decided("ftc", path) == ({"eps_s": "by decision"}, {"eps_s": 0.5})
    assert _decided("pid", path) == ({}, {})


def test_tune_cli_refuses_a_malformed_entry_before_work(tmp_path, monkeypatch, capsys):
    out = tmp_path / "g.json"
    out.write_text(json.dumps({"controllers": {"pid": ["not", "an", "object"]}}))
    monkeypatch.setattr(tuning, "tune", lambda *a, **k: pytest.fail("tuning started"))
    assert main(["tune", "--controller", "pid", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert re.search(r"the entry of 'pid' is not an object", err) and "Traceback" not in err
