"""The command line: JSON contract, exit status 2 on bad input, README/CI consistency."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from hil.cli import main

ROOT = Path(__file__).resolve().parents[1]
SIM_KEYS = {"scenario", "controller", "seed", "max_pos_err_ss_m", "rms_pos_err_ss_m",
            "max_heading_err_ss_rad", "settling_time_s", "sim_time_s", "wall_time_s"}


def test_simulate_json_is_one_object(capsys):
    # the paper plant: the fairly tuned smc (docs/experiments.md §8) loses the truth plant's E1
    # (12.7 m after 20 s), which is a result for the tables, not this JSON contract's concern
    assert main(["simulate", "--scenario", "E1", "--controller", "smc", "--duration", "20",
                 "--plant", "paper", "--json"]) == 0
    out = capsys.readouterr().out
    data = json.loads(out)  # exactly one JSON document: json.loads rejects trailing data
    assert SIM_KEYS <= set(data)
    assert data["scenario"] == "E1" and data["controller"] == "smc" and data["seed"] == 0
    assert data["sim_time_s"] == pytest.approx(20.0)
    assert 0 < data["max_pos_err_ss_m"] < 1.0


def test_simulate_writes_plot_and_trace(tmp_path, capsys):
    png, npz = tmp_path / "f.png", tmp_path / "t.npz"
    assert main(["simulate", "--duration", "5", "--plot", str(png), "--trace", str(npz)]) == 0
    assert png.stat().st_size > 10_000
    import numpy as np

    with np.load(npz) as z:
        assert z["state"].shape == (501, 8)
    assert "max e_p" in capsys.readouterr().out  # the human table


def test_simulate_faults_file_replaces_scenario_faults(tmp_path, capsys):
    f = tmp_path / "f.toml"
    f.write_text('[[sensor]]\nkind = "bias"\nchannel = "x"\nstart = 1.0\nvalue = 0.5\n')
    assert main(["simulate", "--duration", "10", "--faults", str(f), "--json",
                 "--trace", str(tmp_path / "t.npz")]) == 0
    import numpy as np

    with np.load(tmp_path / "t.npz") as z:
        k = 500  # t = 5 s
        assert z["meas"][k, 0] - z["state"][k, 0] == pytest.approx(0.5, abs=0.06)


@pytest.mark.parametrize("argv, pattern", [
    (["simulate", "--scenario", "E9"], r"^tmv-ftc: error: unknown scenario 'E9'; expected one of"),
    (["simulate", "--controller", "lqr"], r"^tmv-ftc: error: unknown controller 'lqr'"),
    (["simulate", "--faults", "/nonexistent/f.toml"],
     r"^tmv-ftc: error: /nonexistent/f.toml: cannot read fault schedule"),
])
def test_bad_input_exits_2_with_reason(argv, pattern, capsys):
    assert main(argv) == 2
    assert re.search(pattern, capsys.readouterr().err)


def test_unknown_option_exits_2():
    proc = subprocess.run([sys.executable, "-m", "hil.cli", "simulate", "--bogus"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    assert "unrecognized arguments: --bogus" in proc.stderr


def test_version():
    proc = subprocess.run([sys.executable, "-m", "hil.cli", "--version"], capture_output=True,
                          text=True, cwd=ROOT)
    assert proc.returncode == 0 and re.match(r"^tmv-ftc \d+\.\d+\.\d+", proc.stdout)


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    quick = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```\n(.+?)\n```", quick)


def test_readme_quick_start_has_two_commands_and_ci_runs_the_test_one():
    cmds = _readme_commands()
    assert len(cmds) == 2, cmds
    run_cmd, test_cmd = cmds
    assert "tmv-ftc" in run_cmd and "pytest" in test_cmd
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert test_cmd in ci, "the README's test command must be a line of .ci/run, verbatim"


# -- issue 16: bad input exits 2 before any work; files the user owns are never deleted ------
@pytest.fixture
def no_long_work(monkeypatch):
    """The long-running entry points fail the test if they are reached."""
    import firmware_model.gains
    import hil.campaign.run
    import hil.campaign.tuning
    import hil.report.demo
    import hil.sim.runner

    def reached(*a, **k):
        raise AssertionError("long work started before validation refused the input")

    for mod, name in [(hil.sim.runner, "run"), (firmware_model.gains, "synthesize"),
                      (hil.campaign.tuning, "tune"), (hil.campaign.run, "run_campaign"),
                      (hil.report.demo, "run_demo")]:
        monkeypatch.setattr(mod, name, reached)


def _err(argv, capsys) -> str:
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2, (argv, rc, err)
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize("argv, pattern", [
    (["simulate", "--seed", "-1"],
     r"argument --seed: expected an integer seed in \[0, 4294967295\], got '-1'"),
    (["hil", "--seed", "-1"], r"argument --seed: expected an integer seed"),
    (["campaign", "--random", "2", "--seed", "-1"], r"argument --seed: expected an integer seed"),
    (["tune", "--seed", "-1", "--dry-run"], r"argument --seed: expected an integer seed"),
    *[(["simulate", "--duration", d], r"argument --duration: expected a run length in seconds, "
       rf"> 0 and <= 3600, got '{d}'") for d in ("-5", "nan", "inf", "1e9", "0")],
    (["simulate", "--plot", "x.txt"], r"argument --plot: 'x.txt': expected a file name ending "
                                      r"in one of \['.png', '.pdf', '.svg'\]"),
    (["simulate", "--plot", "/nonexistent/x.png"], r"the directory '/nonexistent' does not exist"),
    (["simulate", "--trace", "x.mat"], r"argument --trace: 'x.mat': expected a file name ending "
                                       r"in one of \['.npz', '.csv'\]"),
    (["simulate", "--trace", "t.NPZ"], r"argument --trace: 't.NPZ': expected a file name "
                                       r"ending in one of"),  # savez would write t.NPZ.npz
    (["synthesize", "--out", "/nonexistent/g.json"], r"argument --out: .*does not exist"),
    (["synthesize"], r"^tmv-ftc: error: synthesize would overwrite the committed data file "
                     r"'.*firmware_model/data/gains.json'; pass --write"),
    (["tune", "--controller", "pid"], r"^tmv-ftc: error: tune would overwrite the committed "
                                      r"data file '.*tuned_gains.json'; pass --write"),
    (["tune", "--budget", "-1"], r"argument --budget: expected an integer >= 1, got '-1'"),
    (["tune", "--budget", "0"], r"argument --budget: expected an integer >= 1, got '0'"),
    (["tune", "--controller", "pid", "--budget", "10", "--write"],
     r"^tmv-ftc: error: --budget 10: pid needs at least 32 cost evaluations"),
    (["campaign", "--random", "0"], r"argument --random: expected an integer >= 1 and <= "
                                     r"1000000, got '0'"),
    (["campaign", "--random", "-3"], r"argument --random: expected an integer >= 1"),
    (["campaign", "--random", "2", "--workers", "0"], r"argument --workers: expected an "
                                                      r"integer >= 1"),
    (["campaign", "--random", "2", "--workers", "-1"], r"argument --workers"),
    (["campaign", "--random", "2", "--executor", "batched", "--batch-size", "0"],
     r"argument --batch-size: expected an integer >= 1"),
    (["campaign", "--random", "2", "--worst", "-1"], r"argument --worst: expected an integer "
                                                     r">= 0"),
    (["campaign", "--random", "2", "--duration", "-5"], r"argument --duration: expected a run "
                                                        r"length"),
    (["reproduce", "--seeds", "4294967296"], r"argument --seeds: expected an integer >= 1 and "
                                             r"<= 1000"),  # found by the discovery run
    (["campaign", "--random", "1000000000"], r"argument --random: expected an integer >= 1 "
                                             r"and <= 1000000"),
    (["budget", "--period-ms", "1e9"], r"argument --period-ms: expected a scan period in ms "
                                       r"within \[1, 60000\]"),
    (["demo", "--out", "/nonexistent/d"], r"^tmv-ftc: error: --out '/nonexistent/d': the parent "
                                          r"directory '/nonexistent' does not exist"),
])
def test_issue16_bad_input_exits_2_before_any_work(argv, pattern, capsys, no_long_work):
    assert re.search(pattern, _err(argv, capsys), re.M)


def test_campaign_dask_without_the_extra_names_it(capsys, no_long_work, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda n, *a: None if n.startswith("dask") else real(n, *a))
    err = _err(["campaign", "--random", "2", "--executor", "dask"], capsys)
    assert "--executor dask needs the optional extra tmv-ftc[dask]" in err


def test_campaign_out_an_existing_file(tmp_path, capsys, no_long_work):
    f = tmp_path / "f"
    f.write_text("x")
    assert "exists and is not a directory" in _err(
        ["campaign", "--random", "2", "--out", str(f)], capsys)
    assert f.read_text() == "x"


@pytest.mark.parametrize("body, pattern", [
    ("tau_max = 150.0", r"vehicle\.tau_max = 150 N m is beyond the torque range of the CAN "
                        r"message set \(TAU_L/TAU_R in hil/can/tmv_ftc\.dbc: \[-100, 100\] N m\)"),
    ("tau_max = 1e6", r"vehicle\.tau_max = 1e\+06 N m is beyond the torque range"),
    ("r = 0.001", r"encoder pulses per 10 ms scan, beyond the ENC_L/ENC_R range"),
    ("M = 5.0", r"the fixed-point ftc program cannot represent this vehicle \(RangeError: "
                r"division by a signal whose range"),
])
def test_demo_checks_the_vehicle_against_the_message_set(tmp_path, capsys, no_long_work, body,
                                                         pattern):
    v = tmp_path / "v.toml"
    v.write_text(f"[vehicle]\n{body}\n")
    err = _err(["demo", "--params", str(v), "--out", str(tmp_path / "d")], capsys)
    assert re.search(pattern, err)
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("content, pattern", [
    ("{ not json", r"gains\.json': not valid JSON: .*; delete '.*gains\.json' and the demo "
                   r"synthesises a new one$"),
    ("nan", r"L_x holds a non-finite value \(NaN or infinity\)"),
])
def test_demo_with_a_corrupt_gain_file_exits_2_with_a_hint(tmp_path, capsys, no_long_work,
                                                          content, pattern):
    from firmware_model.gains import DEFAULT_GAINS_FILE

    v = tmp_path / "v.toml"
    v.write_text("[vehicle]\ntau_max = 60.0\n")
    d = tmp_path / "d"
    d.mkdir()
    (d / "manifest.json").write_text(json.dumps(
        {"written_by": "tmv-ftc demo", "files": ["gains.json", "manifest.json"]}))
    if content == "nan":
        g = json.loads(DEFAULT_GAINS_FILE.read_text())
        g["tables"]["L_x"][0][0][0][0] = float("nan")
        content = json.dumps(g)
    (d / "gains.json").write_text(content)
    assert re.search(pattern, _err(["demo", "--params", str(v), "--out", str(d)], capsys),
                     re.M)


def test_scenario_file_not_utf8_exits_2(tmp_path, capsys, no_long_work):
    p = tmp_path / "s.toml"
    p.write_bytes('name = "Gr\xfcn"\n'.encode("latin-1"))
    assert "not a UTF-8 text file" in _err(["simulate", "--scenario", str(p)], capsys)


def test_codegen_refuses_a_user_directory_and_deletes_nothing(tmp_path, capsys):
    user = tmp_path / "user"
    (user / "sub").mkdir(parents=True)
    (user / "notes.txt").write_text("mine\n")
    (user / "sub" / "keep.txt").write_text("keep\n")
    argv = ["codegen", "--dialect", "iec", "--controller", "pid", "--out", str(user)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert re.search(r"holds 2 file\(s\) that tmv-ftc did not write \(notes\.txt, "
                     r"sub/keep\.txt\); nothing was changed\..*--force", err)
    assert sorted(p.relative_to(user).as_posix() for p in user.rglob("*")) == \
        ["notes.txt", "sub", "sub/keep.txt"]
    # --force writes beside them; a second run replaces only its own files
    assert main([*argv, "--force"]) == 0
    assert main(["codegen", "--dialect", "plcopen", "--controller", "pid", "--out", str(user),
                 "--force"]) == 0
    assert sorted(p.relative_to(user).as_posix() for p in user.rglob("*")) == \
        ["manifest.json", "notes.txt", "pid.xml", "sub", "sub/keep.txt"]
    assert (user / "notes.txt").read_text() == "mine\n"


def test_output_dir_keeps_foreign_files_and_drops_its_stale_ones(tmp_path):
    from hil.report.outputs import OutputDir, OutputDirError

    out = tmp_path / "o"
    od = OutputDir(out, written_by="test")
    od.write_text("st/iec/a.st", "a")
    od.write_text("report.md", "r")
    od.finish()
    (out / "st" / "iec" / "mine.st").write_text("user")
    with pytest.raises(OutputDirError, match=r"holds 1 file\(s\) .*\(st/iec/mine\.st\)"):
        OutputDir(out, written_by="test")
    od = OutputDir(out, written_by="test", force=True)
    od.write_text("report.md", "r2")
    od.finish()
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == \
        ["manifest.json", "report.md", "st/iec/mine.st"]


def test_simulate_json_never_holds_infinity(capsys, monkeypatch):
    import hil.sim.runner

    real = hil.sim.runner.run

    def diverging(*a, **k):
        res = real(*a, **k)
        res.metrics["max_pos_err_ss_m"] = float("inf")
        return res

    monkeypatch.setattr(hil.sim.runner, "run", diverging)
    assert main(["simulate", "--duration", "2", "--json"]) == 1
    captured = capsys.readouterr()
    data = json.loads(captured.out)  # strict: Infinity would not parse as standard JSON ...
    assert data["max_pos_err_ss_m"] is None
    assert "Infinity" not in captured.out and "the run diverged" in captured.err


def test_bus_fault_file_not_utf8_exits_2(tmp_path, capsys):
    """Found by the fuzz test's discovery run: a non-UTF-8 bus fault file was a traceback."""
    p = tmp_path / "bus.toml"
    p.write_bytes(b"\x80")
    assert "bus.toml: not a UTF-8 text file" in _err(["hil", "--bus-faults", str(p)], capsys)
