"""Lockstep HIL over the virtual bus: faithful to the direct runner; safe state; robustness;
logs; the CLI."""

import json
import os
import re

import can
import numpy as np
import pytest

from firmware_model.controllers import make_controller
from hil.can.busfaults import BusFaultError, BusFaultSchedule
from hil.can.codec import load_codec
from hil.can.harness import HilConfig, QuantisedController, run_hil
from hil.can.logs import read_log
from hil.can.nodes import ControllerNode, Mode, SafetyConfig
from hil.sim.runner import run
from hil.sim.scenarios import get_scenario

E3 = get_scenario("E3")


@pytest.mark.parametrize("name, duration", [("pid", None), ("ftc", 5.0)])
def test_faithful_lockstep_equals_direct_runner(name, duration):
    """E3 at full length (pid) and a short ftc run: same seed, no bus faults."""
    direct = run(E3, QuantisedController(make_controller(name)), seed=3, duration=duration)
    hil = run_hil(E3, make_controller(name), seed=3, duration=duration)
    d = abs(direct.metrics["max_pos_err_ss_m"] - hil.run.metrics["max_pos_err_ss_m"])
    state = float(np.abs(direct.trace.state - hil.run.trace.state).max())
    print(f"\nfaithful {name} E3 {direct.trace.t[-1]:.0f} s: max e_p direct "
          f"{direct.metrics['max_pos_err_ss_m']:.6f} m, HIL "
          f"{hil.run.metrics['max_pos_err_ss_m']:.6f} m, |diff| {d:.3g} m, max state diff "
          f"{state:.3g}")
    assert d <= 1e-3
    b = hil.bus
    assert b["frames_dropped"] == 0 and b["safe_state_entries"] == 0
    assert sum(b["e2e_errors"].values()) == 0 and sum(b["malformed"].values()) == 0


def _silence(message):
    def hook(nodes):
        nodes["plant"].silence.add(message)
    return hook


def _restore(message):
    def hook(nodes):
        nodes["plant"].silence.discard(message)
    return hook


@pytest.mark.parametrize("group, messages", [("gnss", ("GNSS_POS", "GNSS_HEAD")),
                                             ("wheels", ("WHEEL_ENC",))])
def test_safe_state_on_silenced_sensor_group(group, messages):
    s = SafetyConfig()
    t_off, t_on, t_ack_early, t_ack = 3.0, 5.0, 4.5, 6.0
    ev = tuple((t_off, _silence(m)) for m in messages) + \
        tuple((t_on, _restore(m)) for m in messages)
    res = run_hil(E3, make_controller("smc"), seed=0, duration=7.0,
                  config=HilConfig(events=ev, acks=(t_ack_early, t_ack)))
    tr = res.run.trace
    t, modes = tr.t, res.modes
    entry = t[np.argmax(modes >= Mode.SAFE_STOP)]
    assert t_off + s.loss_timeout - 1e-9 <= entry <= t_off + s.loss_timeout + 0.02
    # torque ramps to zero within ramp_time, the vehicle stands within 1.5 s of the loss
    after = t >= entry + s.ramp_time
    assert np.all(tr.tau_cmd[after & (t < t_ack)] == 0.0)
    speed = np.hypot(tr.state[:, 3], tr.state[:, 4])
    stopped = (t >= t_off + 1.5) & (t < t_ack)
    assert speed[stopped].max() < 0.01
    # still stopped after the fault is gone, until the acknowledge; the early ack is refused
    assert np.all(modes[(t >= t_on) & (t < t_ack)] == Mode.SAFE_STOPPED)
    assert modes[-1] == Mode.RUN and res.bus["acks"] == 1 and res.bus["acks_rejected"] == 1
    assert res.bus["safe_state_entries"] == 1 and res.bus["internal_errors"] == 0
    print(f"\nsafe state ({group}): entered {entry - t_off:.3f} s after the loss, torque 0 "
          f"after {s.ramp_time} s, speed < 1 cm/s by {t_off + 1.5} s; events {res.events}")


def test_bus_faults_are_detected_and_counted(tmp_path):
    f = tmp_path / "faults.toml"
    f.write_text("""
[[bus]]
kind = "corrupt"
message = "GNSS_POS"
start = 0.5
end = 0.52
[[bus]]
kind = "replay"
message = "WHEEL_ENC"
start = 1.0
end = 1.02
age = 14
[[bus]]
kind = "duplicate"
message = "REF_POINT"
start = 1.5
end = 1.6
[[bus]]
kind = "reorder"
message = "GNSS_HEAD"
start = 1.7
end = 1.715
[[bus]]
kind = "delay"
message = "*"
delay = 0.003
start = 1.8
end = 1.9
[[bus]]
kind = "babble"
rate = 2000.0
frame_id = 5
start = 2.0
end = 2.2
[[bus]]
kind = "drop"
message = "TORQUE_CMD"
probability = 0.5
start = 2.3
end = 2.5
""")
    sched = BusFaultSchedule.load(f, load_codec().by_name)
    res = run_hil(E3, make_controller("smc"), seed=0, duration=3.0,
                  config=HilConfig(bus_faults=sched))
    e = res.bus["e2e_errors"]
    inj = res.bus["injected"]
    print("\ninjected", inj, "\ndetected", e, "\nmalformed", res.bus["malformed"], res.events)
    assert e["wrong_crc"] + res.bus["malformed"]["reserved"] == inj["corrupt"] == 2
    assert e["early"] >= inj["replay"]  # a 14-frames-old replay has the next counter
    assert e["repeated"] >= inj["duplicate"]
    assert e["wrong_sequence"] >= 1
    assert res.bus["malformed"]["unknown_id"] + res.bus["malformed"]["wrong_dlc"] > 0
    assert res.bus["frames_dropped"] == inj["drop"] > 0
    # transient faults: shorter than the loss timeout, so no safe stop (persistent E2E errors
    # drive the state machine INVALID and do stop the vehicle: see the safe state tests)
    assert res.bus["internal_errors"] == 0 and res.bus["safe_state_entries"] == 0


def test_bus_fault_file_errors_name_the_field(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('[[bus]]\nkind = "drop"\nmessage = "NOPE"\n')
    with pytest.raises(BusFaultError, match=r"^bad\.toml\.bus\[0\]\.message: expected '\*' or"):
        BusFaultSchedule.load(f, load_codec().by_name)


def test_random_frames_never_crash_the_controller():
    """100,000 random frames at the controller's receive path (10,000 through the real
    virtual bus); it keeps running and counts them."""
    codec = load_codec()
    node = ControllerNode(codec, make_controller("pid"), E3 and make_controller("pid").params,
                          SafetyConfig())
    rng = np.random.default_rng(7)
    ids = np.concatenate([rng.integers(0, 0x800, 60_000),
                          rng.choice([s.frame_id for s in codec.by_name.values()], 40_000)])
    rng.shuffle(ids)
    t = 0.0
    for i, fid in enumerate(ids[:90_000]):
        dlc = int(rng.integers(0, 9))
        node.rx.feed_raw(int(fid), rng.integers(0, 256, dlc, dtype=np.uint8).tobytes(), t,
                         is_extended=bool(rng.random() < 0.02))
        if i % 50 == 0:
            node.scan(t)
            t += 0.01
    bus_tx = can.Bus(interface="virtual", channel="fuzz-hil", preserve_timestamps=True)
    bus_rx = can.Bus(interface="virtual", channel="fuzz-hil", preserve_timestamps=True)
    try:
        for fid in ids[90_000:]:
            dlc = int(rng.integers(0, 9))
            bus_tx.send(can.Message(arbitration_id=int(fid), is_extended_id=False, dlc=dlc,
                                    data=rng.integers(0, 256, dlc, dtype=np.uint8).tobytes()))
            while (msg := bus_rx.recv(0)) is not None:
                node.rx.feed(msg, t)
    finally:
        bus_tx.shutdown()
        bus_rx.shutdown()
    node.scan(t)
    st = node.rx.stats()
    counted = st["ignored"] + sum(st["malformed"].values()) + sum(st["status"].values())
    print(f"\n100,000 random frames: {st}")
    assert st["received"] == 100_000 and st["internal"] == 0
    assert counted >= 99_000  # the rest: valid-looking frames of the set, decoded or dropped
    assert node.mode in (Mode.SAFE_STOP, Mode.SAFE_STOPPED, Mode.INIT)


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log"])
def test_log_of_an_e3_run_reads_back_and_decodes(tmp_path, suffix):
    log = tmp_path / f"e3{suffix}"
    res = run_hil(E3, make_controller("pid"), seed=0, duration=1.0,
                  config=HilConfig(log=str(log)))
    rows = read_log(log)
    assert len(rows) == res.bus["frames_sent"] == 7 * 101
    names = {r["name"] for r in rows}
    assert names == {"GNSS_POS", "GNSS_HEAD", "WHEEL_ENC", "REF_POINT", "TORQUE_CMD",
                     "CTRL_STATUS", "CTRL_DIAG"}
    pos = [r for r in rows if r["name"] == "GNSS_POS"]
    assert pos[0]["values"]["GNSS_X"] == pytest.approx(res.run.trace.meas[0, 0], abs=1e-9)
    assert rows[-1]["t"] == pytest.approx(1.0, abs=2e-3)


def test_cli_hil_json_and_usage_errors(tmp_path, capsys):
    import argparse

    from hil.cli import UsageError
    from hil.cli import hil as cli_hil

    p = argparse.ArgumentParser()
    cli_hil.add_parser(p.add_subparsers(dest="command"))
    log = tmp_path / "run.asc"
    args = p.parse_args(["hil", "--scenario", "E3", "--controller", "smc", "--duration", "0.5",
                         "--log", str(log), "--json"])
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("max_pos_err_ss_m", "rms_pos_err_ss_m", "settling_time_s", "wall_time_s",
                "frames_sent", "frames_received", "frames_dropped", "e2e_errors",
                "time_in_safe_state_s", "malformed"):
        assert key in out
    assert (tmp_path / "run.metrics.json").exists() and (tmp_path / "run.png").exists()
    args = p.parse_args(["hil", "--bus-faults", str(tmp_path / "missing.toml")])
    with pytest.raises(UsageError, match="cannot read bus fault schedule"):
        args.func(args)


def test_socketcan_vcan0_path():
    try:
        bus = can.Bus(interface="socketcan", channel="vcan0")
    except (OSError, can.CanError, ImportError) as exc:
        pytest.skip(f"no vcan0 here (the kernel lacks the vcan module or the device is not "
                    f"up: `ip link add dev vcan0 type vcan && ip link set up vcan0`): {exc}")
    bus.shutdown()
    res = run_hil(E3, make_controller("pid"), seed=0, duration=0.5,
                  config=HilConfig(interface="socketcan", channel="vcan0"))
    assert res.bus["rx_missing"] == 0 and res.bus["safe_state_entries"] == 0


@pytest.mark.parametrize("kind", ["drop", "corrupt"])
def test_e3_gnss_pos_lost_50_ms_holds_and_resynchronises(kind):
    """Issue 16: E3, ftc-fixed, 20 s, GNSS_POS dropped or corrupted over 5.00-5.05 s (5
    frames). Before the resync fix: SAFE_STOPPED, 14.9 s in the safe state, 9-11
    wrong_sequence. Now: HOLD only (9 scans: the 5 lost, the resync frame, 3 OK frames while
    the state machine is INVALID), no safe stop, one wrong_sequence (the resync frame) and
    none after it."""
    sched = BusFaultSchedule.from_dict({"bus": [{"kind": kind, "message": "GNSS_POS",
                                                 "start": 5.0, "end": 5.05}]},
                                       load_codec().by_name)
    res = run_hil(E3, make_controller("ftc-fixed"), seed=0, duration=20.0,
                  config=HilConfig(bus_faults=sched))
    b, tr = res.bus, res.run.trace
    e = b["e2e_errors"]
    hold = tr.t[res.modes == Mode.HOLD]
    print(f"\nE3 GNSS_POS {kind} 5.00-5.05 s: mode {b['controller_mode']}, safe state "
          f"{b['time_in_safe_state_s']} s, HOLD {b['time_in_hold_s']} s "
          f"({hold.min():.2f}-{hold.max():.2f} s), e2e {e}, resyncs {b['e2e_resyncs']}, "
          f"max e_p {res.run.metrics['max_pos_err_ss_m']:.3f} m")
    assert b["controller_mode"] == "RUN" and b["safe_state_entries"] == 0
    assert b["time_in_safe_state_s"] == 0.0 and e["timeout"] == 0
    assert np.all(res.modes[tr.t >= 0.2] != Mode.SAFE_STOP)
    assert hold.min() == pytest.approx(5.0) and hold.max() == pytest.approx(5.08)
    assert len(hold) == 9 and b["time_in_hold_s"] == pytest.approx(0.09)
    assert e["wrong_sequence"] == b["e2e_resyncs"] == 1
    assert e["wrong_crc"] == (5 if kind == "corrupt" else 0)


def _hil_cli(argv):
    """Runs ``tmv-ftc hil ...`` through ``hil.cli.main`` and returns (status, stdout+stderr)."""
    import contextlib
    import io

    from hil.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["hil", *argv])
    return rc, out.getvalue() + err.getvalue()


def test_cli_exit_status_3_when_the_run_ends_in_the_safe_state(tmp_path):
    """GNSS_POS dropped for 0.5 s: safe stop, no acknowledge -> exit status 3 (the message
    names the mode); --expect safe-stop makes that run pass and a clean run fail with 3;
    --expect any is always 0."""
    f = tmp_path / "silence.toml"
    f.write_text('[[bus]]\nkind = "drop"\nmessage = "GNSS_POS"\nstart = 0.5\nend = 1.0\n')
    base = ["--controller", "pid", "--duration", "1.5", "--json"]
    rc, text = _hil_cli(base + ["--bus-faults", str(f)])
    assert rc == 3
    assert re.search(r"^tmv-ftc: the run ended in the safe state \(SAFE_STOPPED, "
                     r"[0-9.]+ s in it\): exit status 3$", text, re.M), text
    assert _hil_cli(base + ["--bus-faults", str(f), "--expect", "safe-stop"])[0] == 0
    assert _hil_cli(base + ["--bus-faults", str(f), "--expect", "any"])[0] == 0
    rc, text = _hil_cli(base + ["--expect", "safe-stop"])
    assert rc == 3 and "--expect safe-stop, but the run ended in RUN" in text
    assert _hil_cli(base)[0] == 0


def test_cli_refuses_acks_and_bus_faults_outside_the_run_and_bad_logs(tmp_path, recwarn):
    """Exit status 2 before the run, with messages that say what is wrong; a log that cannot
    be written is never blamed on the CAN interface, and no bus is left open (python-can's
    "VirtualBus was not properly shut down" would be a ResourceWarning/print)."""
    late = tmp_path / "late.toml"
    late.write_text('[[bus]]\nkind = "drop"\nmessage = "GNSS_POS"\nstart = 30.0\n')
    afile = tmp_path / "afile"
    afile.write_text("")
    (tmp_path / "d.png").mkdir()
    cases = [
        (["--ack", "-5"], r"^tmv-ftc: error: --ack -5: an acknowledge must be a time within "
                          r"the run, 0 \.\. 2 s$"),
        (["--ack", "100"], r"^tmv-ftc: error: --ack 100: an acknowledge must be a time "
                           r"within the run, 0 \.\. 2 s$"),
        (["--ack", "nan"], r"--ack nan: an acknowledge must be a time within the run"),
        (["--bus-faults", str(late)], r"^tmv-ftc: error: --bus-faults: bus\[0\] \(drop "
                                      r"GNSS_POS\) starts at 30 s, at or after the end of "
                                      r"the run \(2 s\)$"),
        (["--log", str(afile / "x.asc")], r"^tmv-ftc: error: --log .*x\.asc: cannot create "
                                          r"the log's directory .*afile \(.*afile is not a "
                                          r"directory\)$"),
        (["--log", str(tmp_path / "d.asc")], r"--log .*d\.asc: .*d\.png is a directory"),
    ]
    for argv, pattern in cases:
        rc, text = _hil_cli(["--duration", "2"] + argv)
        assert rc == 2, (argv, text)
        assert re.search(pattern, text, re.M), (argv, text)
        assert "CAN interface" not in text and "not properly shut down" not in text
    assert not list(tmp_path.glob("*.metrics.json"))


def test_cli_socketcan_without_kernel_can_says_what_is_missing(monkeypatch):
    """A kernel without AF_CAN ([Errno 97]) or without the device ([Errno 19]): exit 2, the
    channel defaults to vcan0 on socketcan, and the message points to docs/socketcan.md."""
    import errno

    from hil.can import harness

    calls = []

    def fake_open_bus(interface, channel, **kw):
        calls.append((interface, channel))
        raise OSError(err_no[0], os.strerror(err_no[0]))

    monkeypatch.setattr(harness, "open_bus", fake_open_bus)
    err_no = [errno.EAFNOSUPPORT]
    rc, text = _hil_cli(["--interface", "socketcan", "--duration", "1"])
    assert rc == 2 and calls == [("socketcan", "vcan0")]
    assert re.search(r"^tmv-ftc: error: --interface socketcan: this kernel has no SocketCAN "
                     r"\(address family AF_CAN not supported.*channel 'vcan0'.*See "
                     r"docs/socketcan\.md", text, re.M), text
    err_no[0] = errno.ENODEV
    rc, text = _hil_cli(["--interface", "socketcan", "--channel", "can3", "--duration", "1"])
    assert rc == 2 and "no CAN device 'can3'" in text and "docs/socketcan.md" in text


def test_harness_shuts_every_bus_down_when_setting_up_fails(tmp_path, monkeypatch):
    """run_hil with an unwritable log raises the OSError before it opens a bus; a bus that
    fails to open after two others leaves those two shut down, not open."""
    from hil.can import harness

    opened = []
    real = harness.open_bus

    def counting(interface, channel, **kw):
        if len(opened) == fail_at[0]:
            raise can.CanError("third bus refused")
        b = real(interface, channel, **kw)
        opened.append(b)
        return b

    monkeypatch.setattr(harness, "open_bus", counting)
    fail_at = [99]
    (tmp_path / "f").write_text("")
    with pytest.raises(OSError):
        run_hil(E3, make_controller("pid"), duration=0.1,
                config=HilConfig(log=str(tmp_path / "f" / "x.asc")))
    assert opened == []
    fail_at[0] = 2
    with pytest.raises(can.CanError, match="third bus refused"):
        run_hil(E3, make_controller("pid"), duration=0.1,
                config=HilConfig(log=str(tmp_path / "x.asc")))
    assert len(opened) == 2 and all(b._is_shutdown for b in opened)


def test_hil_plot_marks_fault_hold_and_safe_state_intervals(tmp_path, monkeypatch):
    """``--log`` writes ``<log>.png`` with plot_hil: the bus faults, the HOLD and the
    safe-state intervals shaded with a legend entry each, and the controller and seed in the
    title (the figure is caught at savefig and inspected)."""
    import matplotlib.figure

    from hil.report.plots import _intervals, write_outputs

    t = np.arange(6) * 0.5
    assert _intervals(t, np.array([0, 1, 1, 0, 1, 1], bool), 0.5) == [(0.5, 1.5), (2.0, 3.0)]
    sched = BusFaultSchedule.from_dict({"bus": [
        {"kind": "drop", "message": "GNSS_POS", "start": 0.5, "end": 0.55},
        {"kind": "drop", "message": "WHEEL_ENC", "start": 1.0, "end": 1.3}]},
        load_codec().by_name)
    res = run_hil(E3, make_controller("pid"), seed=4, duration=2.5,
                  config=HilConfig(bus_faults=sched))
    figs = []
    real = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                        lambda self, *a, **k: (figs.append(self), real(self, *a, **k))[1])
    out = write_outputs(res, tmp_path / "run.asc")
    assert (tmp_path / "run.png").stat().st_size > 10_000 and out["plot"].endswith("run.png")
    (fig,) = figs
    title = fig._suptitle.get_text()
    assert "controller pid, seed 4" in title and "HIL E3" in title
    legend = [x.get_text() for x in fig.legends[0].get_texts()]
    assert "fault (top band), bus: drop GNSS_POS" in legend
    assert "fault (top band), bus: drop WHEEL_ENC" in legend
    assert any(x.startswith("HOLD (") for x in legend)
    assert any(x.startswith("safe state (SAFE_STOP/SAFE_STOPPED, ") for x in legend)
    # the safe-state span on the mode axis starts at the safe stop (1.1 s: wheels lost)
    mode_ax = fig.axes[3]
    reds = [p for p in mode_ax.patches if p.get_facecolor()[0] > 0.8 > p.get_facecolor()[1]]
    starts = sorted(round(p.get_x(), 3) for p in reds)
    assert starts and starts[0] == pytest.approx(1.1, abs=0.011), starts
