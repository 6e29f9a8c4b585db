"""Codegen: emitted text (golden files, determinism), dialect structure, schema, CLI."""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from test_codegen_programs import (  # noqa: E402
    all_ops_program,
    lint_program,
    shared_program,
    small_program,
)

from codegen.checks import check_iec, check_scl, scl_block_names, validate_plcopen  # noqa: E402
from codegen.dialects import emit, emit_iec, emit_plcopen, emit_scl  # noqa: E402
from codegen.emitter import CodegenError, IrEmitter, pou_names  # noqa: E402
from codegen.interpreter import strip_comments  # noqa: E402
from codegen.testbench import record_vectors  # noqa: E402
from firmware_model.fixed import S7_1200  # noqa: E402

GOLDEN = Path(__file__).parent / "golden"
REGEN = os.environ.get("TMV_FTC_REGEN_GOLDEN") == "1"


@pytest.fixture(scope="module", params=["pid", "smc", "ftc"])
def controller_prog(request):
    from firmware_model.programs.registry import build_program

    return build_program(request.param)


def _golden_files():
    prog = small_program()
    vec = record_vectors(prog, [[655360, 1], [-65536, 0], [700000, 1]])
    files = {}
    files.update(emit(prog, "iec", vectors=vec, version="golden"))
    files.update(emit(prog, "scl", vectors=vec, version="golden"))
    files.update(emit(prog, "plcopen", version="golden"))
    files.update({f"real_{k}": v for k, v in
                  emit(prog, "iec", mode="real32", version="golden").items()})
    shared = shared_program()
    vec = record_vectors(shared, [[(i * 37 % 1300 - 650) * 1000, i % 40] for i in range(30)])
    files.update(emit(shared, "iec", vectors=vec, version="golden"))
    files.update(emit(shared, "scl", vectors=vec, version="golden"))
    files.update(emit(shared, "plcopen", version="golden"))
    # a multi-rate program (issue 20): the slots as IF around the FB calls, held outputs
    from test_multirate import rated_program

    rated = rated_program()
    vec = record_vectors(rated, [[(i * 53 % 1300 - 650) * 1000, int(i % 7 != 3)]
                                 for i in range(45)])
    files.update(emit(rated, "iec", vectors=vec, version="golden"))
    files.update(emit(rated, "scl", vectors=vec, version="golden"))
    return files


def test_golden_files_are_byte_identical():
    files = _golden_files()
    assert set(files) == {"tiny.st", "tiny.scl", "TB_tiny.scl", "tiny.xml", "real_tiny.st",
                          "shared.st", "shared.scl", "TB_shared.scl", "shared.xml",
                          "mr.st", "mr.scl", "TB_mr.scl"}
    for name, text in files.items():
        path = GOLDEN / name
        if REGEN:
            path.write_text(text, encoding="utf-8", newline="\n")
        assert path.exists(), f"{path} missing: run with TMV_FTC_REGEN_GOLDEN=1"
        assert path.read_bytes() == text.encode("utf-8"), (
            f"{name} differs from the golden file; if the change is intended, regenerate "
            f"with TMV_FTC_REGEN_GOLDEN=1 and review the diff")


def test_output_is_deterministic():
    a = _golden_files()
    b = _golden_files()
    assert a == b
    p1, p2 = all_ops_program(), all_ops_program()
    assert emit_iec(p1, version="x") == emit_iec(p2, version="x")


def test_header_names_source_version_hash_and_equations():
    text = emit_iec(all_ops_program(), version="9.9.9")
    law = text[text.index("FUNCTION_BLOCK DEMO_Law: block Law"):]
    head = law[:law.index("FUNCTION_BLOCK DEMO_Law\n")]
    assert "Python source: tests/demo.py" in head
    assert "Implements: MODEL.md (4.2)-(4.4)" in head
    assert "tmv-ftc codegen 9.9.9" in head
    assert "gain hash sha256:0123456789abcdef" in head
    assert "a control law with every op" in head


def test_version_defaults_to_the_package_metadata():
    from codegen.emitter import generator_version

    assert generator_version() in emit_iec(small_program())


@pytest.mark.parametrize("make", [all_ops_program, small_program, lint_program])
def test_iec_is_strict(make):
    text = emit_iec(make(), version="t")
    assert check_iec(text) == []
    assert "//" not in re.sub(r"\(\*.*?\*\)", "", text, flags=re.S)
    assert not re.search(r"\b(SHL|SHR)\b", text)
    assert text.count("CONFIGURATION TmvFtc_Config") == 1
    assert "TASK Cyclic10ms(INTERVAL := T#10ms, PRIORITY := 1);" in text


def test_iec_scalings_are_literal_multiplications_and_divisions():
    text = emit_iec(all_ops_program(), version="t")
    assert re.search(r"\(\w+ / 32768\)", text)
    assert re.search(r"\(\w+ \* \d+\)", text)
    assert "LINT" not in text
    lint = emit_iec(lint_program(), version="t")
    assert "DINT_TO_LINT(" in lint and "LINT_TO_DINT(" in lint


def test_iec_controllers_are_strict(controller_prog):
    assert check_iec(emit_iec(controller_prog)) == []


def test_scl_structure_and_blocks_mirror_the_ir():
    _check_scl_program(all_ops_program())


def test_scl_controllers(controller_prog):
    _check_scl_program(controller_prog)


def _check_scl_program(prog):
    name = prog.name
    vec = record_vectors(prog, [[0] * len(prog.inputs)] * 2)
    files = emit_scl(prog, vectors=vec)
    main = files[f"{prog.name}.scl"]
    assert check_scl(main) == [], name
    blocks = scl_block_names(main)
    assert check_scl(files[f"TB_{prog.name}.scl"],
                     external=tuple(n for _, n in blocks)) == [], name
    names = pou_names(prog)
    fbs = [n for k, n in blocks if k == "FUNCTION_BLOCK"]
    assert fbs == [names[b.name] for b in prog.blocks] + [names["(top)"]], name
    assert ("ORGANIZATION_BLOCK", f"{names['(main)']}_Cyclic") in blocks
    assert "LINT" not in main and "Real" not in main.replace("REAL (32", "")
    assert '"TmvFtc_Gains".' in main or not prog.tables
    for kind, _ in blocks:
        assert kind in ("TYPE", "FUNCTION", "FUNCTION_BLOCK", "DATA_BLOCK",
                        "ORGANIZATION_BLOCK")


def test_scl_check_catches_problems():
    text = emit_scl(all_ops_program())["demo.scl"]
    # a user before its block
    blocks = text.split("\n\n")
    first = re.search(r"^\s*#(\w+) :=", text, re.M).group(1)
    assert check_scl(text.replace(f"#{first} :=", "#undeclared_x :=", 1)) != []
    bad = text.replace('FUNCTION "TmvFtc_ISqrt"', 'FUNCTION "Other"')
    assert any("TmvFtc_ISqrt" in p for p in check_scl(bad))
    assert any("LINT" in p for p in check_scl(emit_scl(lint_program())["demo_lint.scl"]))
    assert blocks


def test_iec_check_catches_problems():
    text = emit_iec(small_program())
    assert any("//" in p for p in check_iec(text + "\n// x\n"))
    assert any("SHL" in p for p in check_iec(text.replace("Y := 0;", "Y := SHL(Y, 1);")))
    swapped = text.replace("FUNCTION_BLOCK TINY_Integrator", "FUNCTION_BLOCK TINY_Later")
    assert check_iec(swapped) != []


@pytest.mark.parametrize("make,mode", [(all_ops_program, None), (small_program, None),
                                        (lint_program, None), (all_ops_program, "real32")])
def test_plcopen_is_schema_valid(make, mode):
    xml = emit_plcopen(make(), mode=mode, version="t")
    assert validate_plcopen(xml) == []
    assert 'xmlns="http://www.plcopen.org/xml/tc6_0201"' in xml
    assert "<ST>" in xml and "<xhtml:p><![CDATA[" in xml


def test_plcopen_controllers_are_schema_valid(controller_prog):
    assert validate_plcopen(emit_plcopen(controller_prog)) == []


def test_plcopen_schema_rejects_a_broken_file():
    xml = emit_plcopen(small_program())
    assert validate_plcopen(xml.replace('pouType="functionBlock"', 'pouType="block"')) != []


def test_real_profile_uses_real_and_no_scalings():
    text = emit_iec(all_ops_program(), mode="real32", version="t")
    assert check_iec(text) == []
    assert "REAL" in text and "TmvFtc_ISqrt" not in text
    assert "SQRT(" in text
    law = text[text.index("FUNCTION_BLOCK DEMO_Law\n"):text.index("END_FUNCTION_BLOCK",
                                                                    text.index("DEMO_Law\n"))]
    assert not re.search(r"/ \d+\)", strip_comments(law))  # the comments quote the DSL


def test_unknown_op_raises_naming_it():
    prog = small_program()
    em = IrEmitter(prog)
    em.ctx = SimpleNamespace(expr={}, lines=[], level=0, block=None, group=None)
    fake = SimpleNamespace(op=SimpleNamespace(value="split_mul", name="SPLIT_MUL"),
                           text=lambda: "%99 = split_mul", id=99, site=None, origin=None)
    with pytest.raises(NotImplementedError, match="SPLIT_MUL"):
        em.node(fake)


def test_post_scaled_product_needs_lint():
    prog = lint_program()
    prog.target = S7_1200
    with pytest.raises(CodegenError, match="needs LINT"):
        emit_iec(prog)


def test_unknown_dialect():
    from codegen.dialects import UnknownDialectError

    with pytest.raises(UnknownDialectError, match="unknown dialect 'st'"):
        emit(small_program(), "st")


# -- CLI ---------------------------------------------------------------------------------
def _cli(argv):
    from hil.cli import main

    return main(argv)


def test_cli_writes_files_and_manifest(tmp_path, capsys):
    out = tmp_path / "st"
    assert _cli(["codegen", "--dialect", "iec", "--controller", "pid", "--testbench", "5",
                 "--out", str(out), "--json"]) == 0
    manifest = json.loads(capsys.readouterr().out)
    assert manifest["files"] == ["manifest.json", "pid.st"]
    assert manifest["testbench_cycles"] == 5 and manifest["gain_hash"]
    assert sorted(os.listdir(out)) == manifest["files"]
    text = (out / "pid.st").read_text()
    assert "PROGRAM TB_pid" in text and check_iec(text) == []
    # a second run replaces the directory as a whole
    assert _cli(["codegen", "--dialect", "plcopen", "--controller", "pid", "--out",
                 str(out)]) == 0
    assert sorted(os.listdir(out)) == ["manifest.json", "pid.xml"]
    assert [p.name for p in tmp_path.iterdir()] == ["st"]


@pytest.mark.parametrize("argv,message", [
    (["--dialect", "st"], r"unknown dialect 'st'"),
    (["--dialect", "iec", "--target", "s7-300"], r"unknown target 's7-300'"),
    (["--dialect", "iec", "--controller", "lqr"], r"unknown controller 'lqr'"),
    (["--dialect", "plcopen", "--testbench", "3"], r"iec and scl dialects only"),
])
def test_cli_usage_errors(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert _cli(["codegen", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert re.match(r"^tmv-ftc codegen: error: ", err) and re.search(message, err)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_unwritable_out(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert _cli(["codegen", "--dialect", "iec", "--controller", "pid", "--out",
                 str(blocker)]) == 2
    assert "is not a directory" in capsys.readouterr().err
    assert _cli(["codegen", "--dialect", "iec", "--controller", "pid", "--out",
                 str(blocker / "sub")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):  # root ignores the mode bits
            pytest.skip("running as root: a read-only directory is writable")
        assert _cli(["codegen", "--dialect", "iec", "--controller", "pid", "--out",
                     str(ro / "x")]) == 2
        assert "cannot be written" in capsys.readouterr().err
    finally:
        ro.chmod(0o700)


def test_cli_missing_gain_file(tmp_path, capsys, monkeypatch):
    from firmware_model.gains import GainFileMissingError
    from firmware_model.programs import registry

    def missing(*a, **k):
        raise GainFileMissingError("gain file firmware_model/data/x.json is missing; run "
                                   "tmv-ftc synthesize")

    monkeypatch.setattr(registry, "build_program", missing)
    out = tmp_path / "out"
    assert _cli(["codegen", "--dialect", "scl", "--out", str(out)]) == 2
    assert "gain file" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_cli_failure_while_writing_leaves_no_directory(tmp_path, monkeypatch, capsys):
    from hil.report.outputs import OutputDirError, write_atomically

    real = Path.write_text
    calls = []

    def flaky(self, *a, **k):
        calls.append(self)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real(self, *a, **k)

    monkeypatch.setattr(Path, "write_text", flaky)
    out = tmp_path / "out"
    with pytest.raises(OutputDirError, match="No space left on device"):
        write_atomically(out, {"a.st": "x", "b.st": "y"})
    assert list(tmp_path.iterdir()) == []


def test_generated_names_come_from_the_dsl_program(controller_prog):
    """At most 10 % of the assignments have a purely numbered target (issue 15); the names
    are the DSL statement's variable, and each group of statements is headed by it."""
    from firmware_model.fixed.naming import numbered_share

    for dialect in ("iec", "scl"):
        for name, text in emit(controller_prog, dialect).items():
            k, n = numbered_share(text)
            assert n > 100 and k <= 0.10 * n, (name, k, n)


def test_names_and_group_comments_follow_the_statement():
    from firmware_model.fixed.executor import python_source

    text = emit_iec(small_program(), version="t")
    assert "acc_next_prod := (X_sat / 16) * 41943;" in text
    head = '(* nxt = (acc + x * p.const(0.01)).clamp(-100.0, 100.0).named("acc_next") ' \
           '[tests/test_codegen_programs.py:'
    assert head in text
    assert text.index(head) < text.index("acc_next_prod :=")
    assert "v_acc_next_prod = " in python_source(small_program())
