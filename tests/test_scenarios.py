"""The paper's experiments E1-E4 (MODEL.md §6) and user scenario files."""

import json
import math
import re

import numpy as np
import pytest

from firmware_model.interface import CHANNELS
from firmware_model.params import DEFAULT, Params, Vehicle
from hil.sim.faults import ActuatorFault, FaultSchedule, SensorFault
from hil.sim.scenarios import (
    SCENARIOS,
    Scenario,
    ScenarioError,
    get_scenario,
    load_scenario,
    resolve_scenario,
)
from hil.sim.trajectories import Circle, FigureEight, Line, Waypoints

POSE = ("x", "y", "theta")


def noise_channels(s: Scenario):
    """Channels that carry the paper's "5 %" noise: kind noise with level 0.05 from t = 0."""
    out = []
    for f in s.faults.sensor:
        assert f.kind == "noise" and f.level == 0.05 and f.sigma is None
        assert f.start == 0.0 and f.end is None
        out.append(f.channel)
    assert len(out) == len(set(out))
    return set(out)


def etas(s: Scenario, t=(0.0, 1.0, 60.0, 119.9)):
    return {s.faults.eta(x) for x in t}


def test_the_five_experiments_exist():
    assert list(SCENARIOS) == ["E1", "E2", "E3", "E4", "E4-paper"]
    for name, s in SCENARIOS.items():
        assert s.name == name and get_scenario(name) is s
        assert s.duration == 120.0 and s.window == (30.0, 120.0)


@pytest.mark.parametrize("name", ["E1", "E2", "E3"])
def test_circle_experiments(name):
    s = get_scenario(name)
    assert s.trajectory == Circle(radius=10.0, omega=0.1, cx=0.0, cy=0.0, phase=0.0)
    assert s.initial_pose == (8.0, 0.0, math.pi / 2)
    assert s.sensor_faults_withheld_from == ()


def test_e1_has_no_faults():
    s = get_scenario("E1")
    assert s.faults == FaultSchedule()
    assert etas(s) == {(1.0, 1.0)}


def test_e2_noise_on_every_sensor_healthy_motors():
    s = get_scenario("E2")
    assert noise_channels(s) == set(CHANNELS)
    assert s.faults.actuator == ()
    assert etas(s) == {(1.0, 1.0)}


def test_e3_as_e2_with_right_motor_at_60_percent():
    s = get_scenario("E3")
    assert noise_channels(s) == set(CHANNELS)
    assert s.faults.sensor == get_scenario("E2").faults.sensor
    assert etas(s) == {(1.0, 0.6)}  # from t = 0, left healthy


@pytest.mark.parametrize("name", ["E4", "E4-paper"])
def test_figure_eight_experiments(name):
    s = get_scenario(name)
    assert s.trajectory == FigureEight(ax=10.0, ay=5.0, y0=6.8, omega=0.1)
    assert s.initial_pose == (0.0, 0.0, 0.0)
    assert noise_channels(s) == set(POSE)  # pose sensor only
    assert etas(s) == {(1.0, 0.6)}
    # the paper's initial error ~6.8 m
    x, y = s.trajectory.position(0.0)
    assert math.hypot(x - s.initial_pose[0], y - s.initial_pose[1]) == pytest.approx(6.8)


def test_e4_noise_for_every_controller():
    s = get_scenario("E4")
    for ctrl in ("pid", "smc", "ftc", "ekf"):
        assert s.faults_for(ctrl) == s.faults


def test_e4_paper_withholds_sensor_faults_from_pid_and_smc_only():
    s = get_scenario("E4-paper")
    assert set(s.sensor_faults_withheld_from) == {"pid", "smc"}
    assert s.faults == get_scenario("E4").faults
    for ctrl in ("pid", "smc"):
        f = s.faults_for(ctrl)
        assert f.sensor == ()
        assert f.actuator == s.faults.actuator  # the 60 % motor stays
        assert f.eta(10.0) == (1.0, 0.6)
    for ctrl in ("ftc", "ekf", "anything"):
        assert s.faults_for(ctrl) == s.faults


def test_circle_channel_scales():
    scales = get_scenario("E1").channel_scales()
    assert scales[:3] == (10.0, 10.0, math.pi)
    peak = (1.0 + 0.3 * 0.1) / 0.05  # (v + B/2 omega) / r on the circle
    assert scales[3] == scales[4] == pytest.approx(peak, rel=1e-12)
    assert peak == pytest.approx(20.6)
    # the noise this gives: sigma 0.5 m on X and Y, 0.157 rad on theta, 1.03 rad/s on wheels
    assert [0.05 * s for s in scales] == pytest.approx([0.5, 0.5, 0.157, 1.03, 1.03], abs=1e-3)


def test_figure_eight_channel_scales():
    s = get_scenario("E4")
    scales = s.channel_scales()
    assert scales[:3] == (10.0, 10.0, math.pi)
    # independent dense search of max (v + B/2 |omega|) / r over the run
    ts = np.linspace(0.0, 120.0, 24001)
    peak = max((v + 0.3 * abs(w)) / 0.05
               for v, w in (s.trajectory.speed_and_yaw_rate(float(t)) for t in ts))
    assert scales[3] == scales[4] == pytest.approx(peak, rel=2e-3)


def test_channel_scales_follow_the_vehicle():
    big_wheel = Params(vehicle=Vehicle(r=0.1))
    assert get_scenario("E1").channel_scales(big_wheel)[3] == pytest.approx(10.3)


def test_with_faults_replaces_only_the_faults():
    sched = FaultSchedule(sensor=(SensorFault("bias", "x", value=1.0),))
    s = get_scenario("E3").with_faults(sched)
    assert s.faults == sched
    assert s.trajectory == get_scenario("E3").trajectory and s.name == "E3"
    assert get_scenario("E3").faults != sched  # the registry is untouched


def test_unknown_scenario():
    pattern = (r"^unknown scenario 'E5'; expected one of \['E1', 'E2', 'E3', 'E4', 'E4-paper'\] "
               r"or a \.toml/\.json file$")
    with pytest.raises(ScenarioError, match=pattern):
        get_scenario("E5")
    with pytest.raises(ScenarioError, match=pattern):
        resolve_scenario("E5")
    assert issubclass(ScenarioError, ValueError)


# --------------------------------------------------------------------------------------------
# scenario files
# --------------------------------------------------------------------------------------------
YARD = """\
name = "yard"
duration = 90.0
initial_pose = [0.0, 0.0, 0.0]
window = [20.0, 90.0]
description = "loading yard"

[trajectory]
type = "waypoints"
points = [[0, 0], [20, 0], [20, 15]]
speed = 1.0
"""


def write(tmp_path, text, name="yard.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_load_waypoint_scenario_with_inline_faults(tmp_path):
    text = YARD + """
[[faults.sensor]]
kind = "bias"
channel = "x"
start = 30.0
value = 0.5

[[faults.actuator]]
side = "left"
eta = 0.7
start = 10.0
ramp = 5.0
"""
    s = load_scenario(write(tmp_path, text))
    assert s.name == "yard" and s.description == "loading yard"
    assert s.duration == 90.0 and s.window == (20.0, 90.0) and s.initial_pose == (0, 0, 0)
    assert isinstance(s.trajectory, Waypoints)
    assert s.trajectory.position(20.0) == pytest.approx((20.0, 0.0), abs=1e-9)
    assert s.faults == FaultSchedule(
        sensor=(SensorFault("bias", "x", start=30.0, value=0.5),),
        actuator=(ActuatorFault("left", 0.7, start=10.0, ramp=5.0),))
    assert s.faults.eta(12.5) == pytest.approx((0.85, 1.0))
    # the waypoint span (20 m) halved is the X/Y noise scale
    assert s.channel_scales()[:2] == (10.0, 10.0)
    again = resolve_scenario(str(tmp_path / "yard.toml"))  # a path is resolved by its suffix
    assert again.name == "yard" and again.faults == s.faults


def test_load_scenario_with_fault_file_and_inline_faults(tmp_path):
    FaultSchedule(sensor=(SensorFault("dropout", "omega_r", start=5.0, end=6.0),),
                  actuator=(ActuatorFault("right", 0.6),)).dump(tmp_path / "faults.toml")
    text = YARD + """
[faults]
file = "faults.toml"

[[faults.sensor]]
kind = "noise"
channel = "theta"
level = 0.05
"""
    s = load_scenario(write(tmp_path, text))
    assert s.faults.sensor == (SensorFault("dropout", "omega_r", start=5.0, end=6.0),
                               SensorFault("noise", "theta", level=0.05))
    assert s.faults.actuator == (ActuatorFault("right", 0.6),)


def test_load_scenario_json_and_defaults(tmp_path):
    p = tmp_path / "loop.json"
    p.write_text(json.dumps({"trajectory": {"type": "circle", "radius": 4.0, "omega": 0.25}}))
    s = load_scenario(p)
    assert s.name == "loop" and s.trajectory == Circle(radius=4.0, omega=0.25)
    assert s.duration == 120.0 and s.window == (30.0, 120.0)
    assert s.initial_pose == (0.0, 0.0, 0.0) and s.faults == FaultSchedule()
    p.write_text(json.dumps({"duration": 40, "trajectory": {"type": "line"}}))
    s = load_scenario(p)
    assert s.window == (10.0, 40.0) and isinstance(s.trajectory, Line)


LINE = '\n[trajectory]\ntype = "line"\n'


@pytest.mark.parametrize("text,pattern", [
    ('colour = "red"' + LINE,
     r"^yard\.toml\.colour: unknown field \(fields: \['description', 'duration', 'faults', "
     r"'ground', 'initial_pose', 'name', 'trajectory', 'window'\]\)$"),
    ('name = "x"\n', r"^yard\.toml\.trajectory: required$"),
    ('[trajectory]\ntype = "spiral"\n',
     r"^yard\.toml\.trajectory\.type: expected one of \['circle', 'figure_eight', 'line', "
     r"'waypoints'\], got 'spiral'$"),
    ('[trajectory]\ntype = "circle"\nradius = "big"\n',
     r"^yard\.toml\.trajectory\.radius: expected a finite number, got 'big'$"),
    ('[trajectory]\ntype = "waypoints"\npoints = [[0, 0]]\n',
     r"^yard\.toml\.trajectory\.points: expected a list of at least two \[x, y\]"),
    ('[trajectory]\ntype = "waypoints"\npoints = [[0, 0], [1, 1]]\nspeed = "x"\n',
     r"^yard\.toml\.trajectory\.speed: expected a finite number, got 'x'$"),
    ('trajectory = 5\n', r"^yard\.toml\.trajectory: expected a table with a 'type' field"),
    ('initial_pose = [0, 0]' + LINE,
     r"^yard\.toml\.initial_pose: expected \[x, y, theta\], got \[0, 0\]$"),
    ('initial_pose = [0, "a", 0]' + LINE, r"^yard\.toml\.initial_pose: expected \[x, y, theta\]"),
    ('initial_pose = [true, 0, 0]' + LINE, r"^yard\.toml\.initial_pose: expected \[x, y, theta\]"),
    ('duration = -5' + LINE, r"^yard\.toml\.duration: expected a positive number, got -5$"),
    ('duration = "long"' + LINE,
     r"^yard\.toml\.duration: expected a positive number, got 'long'$"),
    ('duration = true' + LINE, r"^yard\.toml\.duration: expected a positive number, got True$"),
    ('duration = inf' + LINE, r"^yard\.toml\.duration: expected a positive number, got inf$"),
    ('window = [50, 10]' + LINE,
     r"^yard\.toml\.window: expected \[start, end\] with 0 <= start < end <= duration "
     r"\(120\.0\), got \[50, 10\]$"),
    ('window = ["a", 10]' + LINE,
     r"^yard\.toml\.window: expected \[start, end\] with 0 <= start < end <= duration "
     r"\(120\.0\), got \['a', 10\]$"),
    # issue 16: what the scenario files accepted although no vehicle can follow it
    ('duration = 30\nwindow = [50, 200]' + LINE,
     r"^yard\.toml\.window: expected \[start, end\] with 0 <= start < end <= duration "
     r"\(30\), got \[50, 200\]$"),
    ('[trajectory]\ntype = "circle"\nradius = 0\n',
     r"^yard\.toml\.trajectory\.radius: expected a positive number, got 0$"),
    ('[trajectory]\ntype = "circle"\nradius = -10\n',
     r"^yard\.toml\.trajectory\.radius: expected a positive number, got -10$"),
    ('[trajectory]\ntype = "circle"\nomega = 50\n',
     r"^x: the reference asks for 500 m/s at t = 0 s; the vehicle's envelope is 2 m/s"),
    ('[trajectory]\ntype = "circle"\nradius = 1\nomega = 1.9\n',
     r"^x: the reference turns at 1\.9 rad/s at t = 0 s; the vehicle's envelope is 1\.5 rad/s"),
    ('[trajectory]\ntype = "line"\nspeed = 1e6\n', r"^x: the reference asks for 1e\+06 m/s"),
    ('[trajectory]\ntype = "line"\nspeed = 0\n', r"^x: the reference never moves"),
    ('[trajectory]\ntype = "waypoints"\npoints = [[0, 0], [1e9, 0]]\n',
     r"^x: waypoint \[1000000000\.0, 0\.0\] is outside the position range of the PLC and "
     r"the CAN frames \(\+-1000 m\)$"),
    ('[trajectory]\ntype = "line"\nx0 = 990\n',
     r"^x: the reference reaches \(1000\.05, 0\) m at t = 10\.05 s, outside the position "
     r"range of the PLC and the CAN frames \(\+-1000 m\)$"),
    ('name = 5' + LINE, r"^yard\.toml\.name: expected a string, got 5$"),
    ('duration = 1e9' + LINE,
     r"^yard\.toml\.duration: expected at most 3600 s, got 1000000000\.0$"),
    (LINE + '[[faults.sensor]]\nkind = "scale"\nchannel = "x"\ngain = 1e300\n',
     r"^sensor\[0\]\.gain: expected a number in \[-10\.0, 10\.0\], got 1e\+300$"),
    (LINE + '[[faults.sensor]]\nkind = "noise"\nchannel = "y"\nsigma = 1e6\n',
     r"^sensor\[0\]\.sigma: expected a number <= 1000\.0, got 1000000\.0$"),
    ('window = [-1, 10]' + LINE, r"^yard\.toml\.window: expected \[start, end\]"),
    ('faults = 5' + LINE, r"^yard\.toml\.faults: expected a table, got 5$"),
    ('faults = "f.toml"' + LINE, r"^yard\.toml\.faults: expected a table, got 'f\.toml'$"),
    (LINE + '[faults]\nfile = 5\n', r"^yard\.toml\.faults\.file: expected a file name, got 5$"),
    (LINE + '[[faults.sensor]]\nkind = "wobble"\nchannel = "x"\n',
     r"^sensor\[0\]\.kind: expected one of \['bias', 'drift', 'dropout', 'noise', 'scale', "
     r"'spike', 'stuck'\], got 'wobble'$"),
    (LINE + '[[faults.actuator]]\nside = "right"\neta = 2.0\n',
     r"^actuator\[0\]\.eta: expected a number in \[0\.0, 1\.0\], got 2\.0$"),
    (LINE + '[faults.extra]\nx = 1\n',
     r"^yard\.toml\.faults\.extra: unknown section \(expected sensor, actuator\)$"),
    ('name = \n', r"not valid toml: "),
])
def test_scenario_file_errors(tmp_path, text, pattern):
    if pattern.startswith("^x: "):  # the envelope check names the scenario (here: "x")
        text, pattern = 'name = "x"\n' + text, pattern
    p = write(tmp_path, text)
    pattern = pattern.replace("not valid toml: ", f"^{re.escape(str(p))}: not valid toml: ")
    with pytest.raises(ScenarioError, match=pattern):
        load_scenario(p)


def test_scenario_file_missing_and_missing_fault_file(tmp_path):
    p = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(p))}: cannot read scenario "
                                            r"\(No such file or directory\)$"):
        load_scenario(p)
    p = write(tmp_path, LINE + '[faults]\nfile = "gone.toml"\n')
    gone = tmp_path / "gone.toml"
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(gone))}: cannot read fault "
                                            r"schedule \(No such file or directory\)$"):
        load_scenario(p)


def test_scenario_json_not_a_table(tmp_path):
    p = tmp_path / "list.json"
    p.write_text("[1, 2]")
    with pytest.raises(ScenarioError, match=r"^list\.json: expected a table, got list$"):
        load_scenario(p)


def test_default_noise_level_is_the_papers_five_percent():
    assert DEFAULT.paper_noise_level == 0.05


def test_scenario_file_not_utf8(tmp_path):
    p = tmp_path / "latin.toml"
    p.write_bytes('name = "Gr\xfcn"\n[trajectory]\ntype = "line"\n'.encode("latin-1"))
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(p))}: not a UTF-8 text file"):
        load_scenario(p)


def test_envelope_is_every_controllers_kinematic_limit():
    """SPEED_MAX and TURN_RATE_MAX are the v_max and omega_max that the controllers limit
    their demand to; the named experiments are inside them."""
    from firmware_model.controllers import BASE_CONTROLLERS, gains_class
    from hil.sim.scenarios import SCENARIOS, SPEED_MAX, TURN_RATE_MAX, check_reference

    for name in BASE_CONTROLLERS:
        g = gains_class(name)()
        if hasattr(g, "v_max"):
            assert (g.v_max, g.omega_max) == (SPEED_MAX, TURN_RATE_MAX), name
    for sc in SCENARIOS.values():
        check_reference(sc)
