"""``firmware_model.datafile.read_data``: the one reader of the user's data files, as the
parameter file, the scenario file and the bus fault schedule use it; every failure is the
caller's error class with a message that names the file."""

import re

import pytest

from firmware_model.datafile import read_data
from firmware_model.errors import UserError
from firmware_model.params_file import ParamsFileError, load_params
from hil.can.busfaults import BusFaultError, BusFaultSchedule
from hil.can.codec import load_codec
from hil.sim.scenarios import ScenarioError, load_scenario


class MyError(UserError, ValueError):
    pass


def test_toml_and_json_by_suffix(tmp_path):
    (tmp_path / "a.toml").write_text("x = 1\n[t]\ny = 'z'\n", encoding="utf-8")
    (tmp_path / "a.json").write_text('{"x": 1, "t": {"y": "z"}}', encoding="utf-8")
    assert read_data(tmp_path / "a.toml", MyError, "it") == {"x": 1, "t": {"y": "z"}}
    assert read_data(tmp_path / "a.json", MyError, "it") == {"x": 1, "t": {"y": "z"}}


@pytest.mark.parametrize("name, content, pattern", [
    ("missing.toml", None, r"cannot read the thing \(No such file or directory\)$"),
    ("bytes.toml", b"x = '\x80'\n", r"not a UTF-8 text file \(byte 5: invalid start byte\)$"),
    ("bad.toml", b"x = = 1\n", r"not valid toml: "),
    ("bad.json", b"{x: 1}", r"not valid json: "),
    ("deep.json", b"[" * 100_000 + b"]" * 100_000, r"nested too deeply$"),
])
def test_every_failure_is_the_callers_error_naming_the_file(tmp_path, name, content,
                                                            pattern):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(MyError, match="^" + re.escape(f"{path}: ") + pattern):
        read_data(path, MyError, "the thing")


@pytest.mark.parametrize("load, error, what", [
    (load_params, ParamsFileError, "the parameter file"),
    (load_scenario, ScenarioError, "scenario"),
    (lambda p: BusFaultSchedule.load(p, load_codec().by_name), BusFaultError,
     "bus fault schedule"),
])
def test_the_three_file_kinds_read_through_it(tmp_path, load, error, what):
    missing = tmp_path / "none.toml"
    with pytest.raises(error, match="^" + re.escape(f"{missing}: cannot read {what} (")):
        load(missing)
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe")
    with pytest.raises(error, match="^" + re.escape(f"{bad}: not a UTF-8 text file")):
        load(bad)
