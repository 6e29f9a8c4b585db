"""docs/tutorial.md, executed as written: the ``toml file=NAME`` blocks are written to a fresh
directory, then every ``$ tmv-ftc ...`` line of the ``console`` blocks runs there (through
``hil.cli.main``) and must exit 0. About a minute: the re-synthesis for the tutorial's
vehicle dominates (~30 s)."""

from __future__ import annotations

import json
import re
import shlex
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from test_demo import run_cli  # noqa: E402

TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "tutorial.md"
FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```", re.S | re.M)


def blocks():
    text = TUTORIAL.read_text(encoding="utf-8")
    files, commands = {}, []
    for info, body in FENCE.findall(text):
        words = info.split()
        if words[:1] == ["toml"] and len(words) > 1 and words[1].startswith("file="):
            files[words[1][5:]] = body
        elif words[:1] == ["console"]:
            for line in body.splitlines():
                if line.startswith("$ "):
                    commands.append(line[2:])
    return files, commands


def test_tutorial_has_files_and_commands():
    files, commands = blocks()
    assert {"my_vehicle.toml", "my_route.toml"} <= set(files)
    assert any(c.startswith("tmv-ftc demo --params") for c in commands)
    for c in commands:
        assert c.startswith("tmv-ftc "), f"only tmv-ftc commands are run: {c!r}"


def test_tutorial_runs_as_written(tmp_path, monkeypatch, capsys):
    files, commands = blocks()
    monkeypatch.chdir(tmp_path)
    for name, body in files.items():
        (tmp_path / name).write_text(body, encoding="utf-8")
    for cmd in commands:
        argv = shlex.split(cmd)[1:]
        rc = run_cli(argv)
        out = capsys.readouterr()
        assert rc == 0, f"{cmd!r} exited {rc}:\n{out.out[-3000:]}\n{out.err[-3000:]}"
    rep = json.loads((tmp_path / "my_vehicle" / "report.json").read_text())
    assert rep["ok"]
    # the vehicle of the parameter file went through the chain, with its own gain file
    assert rep["info"]["vehicle"] == {"M": 300.0, "I": 105.0, "B": 0.8, "tau_max": 60.0}
    assert rep["gains"]["path"] == str(Path("my_vehicle") / "gains.json")
    assert rep["gains"]["action"] in ("missing: synthesised", "stale: re-synthesised")
    st = (tmp_path / "my_vehicle" / "st" / "iec" / "ftc.st").read_text()
    assert f"gain hash {rep['gains']['gains_hash']}" in st
    assert rep["verification"]["mismatches"] == 0
    assert rep["info"]["scenario"] == "my-route"
    assert (tmp_path / "my_vehicle" / "report.html").is_file()


@pytest.mark.parametrize("bad, msg", [
    ("[vehicle]\nM = 0\n", "vehicle.M: must be > 0"),
    ("[vehicle]\nmass = 300\n", "unknown field(s) ['mass']"),
    ("[chassis]\nM = 1\n", "unknown section 'chassis'"),
    ("[vehicle]\nB = 'wide'\n", "vehicle.B: expected a number"),
    ("[vehicle\n", "not valid toml"),
])
def test_params_file_errors_name_the_file_and_field(tmp_path, bad, msg):
    from firmware_model.params_file import ParamsFileError, load_params

    p = tmp_path / "v.toml"
    p.write_text(bad)
    with pytest.raises(ParamsFileError) as exc:
        load_params(p)
    assert msg in str(exc.value) and "v.toml" in str(exc.value)


def test_params_file_overrides_only_what_it_names(tmp_path):
    from firmware_model.params import DEFAULT, params_hash
    from firmware_model.params_file import load_params

    p = tmp_path / "v.toml"
    p.write_text("[vehicle]\nM = 300.0\n")
    got = load_params(p)
    assert got.vehicle.M == 300.0 and got.vehicle.B == DEFAULT.vehicle.B
    assert got.sensors == DEFAULT.sensors and got.timing == DEFAULT.timing
    assert params_hash(got) != params_hash(DEFAULT)
    p.write_text("")
    assert params_hash(load_params(p)) == params_hash(DEFAULT)
