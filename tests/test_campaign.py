"""The campaign runner: determinism across workers and executors, worst cases that replay
exactly with ``tmv-ftc simulate``, the CLI entry point."""

from __future__ import annotations

import argparse
import json

import pytest

from hil import cli_campaign
from hil.campaign import random_cases, run_campaign, summarise


def _cases(n=4):
    return random_cases(n, 3, "stress", ["ftc-fixed", "pid"], duration=3.0)


def test_same_summary_whatever_the_worker_count():
    cases = _cases()
    a = summarise(run_campaign(cases, workers=1))
    b = summarise(run_campaign(cases, workers=2, chunk=1))
    assert a == b and a["cases"] == 8


def test_batched_executor_gives_the_same_verdicts():
    """--executor batched (lockstep numpy batches, two of them, in two worker processes)
    against one case at a time: the same verdicts, flag times and metrics, on runs long enough
    for the stress faults (onsets 5-10 s) to act; pid has no fixed-point program and goes one
    by one in both. (Small batches are slower than single runs: numpy's per-call overhead.)"""
    cases = random_cases(4, 8, "stress", ["ftc-fixed", "pid"], duration=7.0)
    one = [v.to_dict() for v in run_campaign(cases)]
    assert [v.to_dict() for v in run_campaign(cases, executor="batched", workers=2,
                                              batch_size=2)] == one
    assert any(v["flag_times"].get("armed") for v in one)


def test_dask_local_cluster_gives_the_same_summary():
    distributed = pytest.importorskip("dask.distributed",
                                      reason="dask[distributed] (the optional extra) not "
                                             "installed")
    cases = _cases(3)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        d = summarise(run_campaign(cases, executor="dask", client=client, chunk=2))
    assert d == summarise(run_campaign(cases))


def _args(**kw):
    p = argparse.ArgumentParser()
    sub = p.add_subparsers()
    cli_campaign.add_parser(sub)
    argv = ["campaign"]
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}"] + ([] if v is True else [str(v)])
    return p.parse_args(argv)


def test_cli_writes_worst_cases_that_replay_exactly(tmp_path, capsys):
    args = _args(random=3, seed=5, controller="ftc-fixed", duration=3.0, out=tmp_path,
                 worst=2, json=True)
    assert cli_campaign.run(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["cases"] == 3 and set(out["properties"]) >= {"no_raise", "torque_limits"}
    assert (tmp_path / "max_error_per_controller.png").exists()
    assert (tmp_path / "error_vs_magnitude.png").exists()
    from hil.cli import main

    for w in out["worst_files"]:
        argv = w["replay"].split()[1:]
        assert main(argv) == 0
        rep = json.loads(capsys.readouterr().out)
        assert rep["max_pos_err_ss_m"] == w["max_pos_err_ss_m"]


def test_cli_fault_file_mode_and_table(tmp_path, capsys):
    f = tmp_path / "f.toml"
    f.write_text('[[sensor]]\nkind = "bias"\nchannel = "x"\nstart = 1.0\nvalue = 0.5\n')
    args = _args(faults=f, controller="pid,ftc-fixed", duration=2.0)
    assert cli_campaign.run(args) == 0
    text = capsys.readouterr().out
    assert "per controller" in text and "no_raise" in text
