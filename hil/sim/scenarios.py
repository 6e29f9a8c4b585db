"""The paper's experiments E1-E4 as named data, and user scenarios from a file.

MODEL.md §6 (docs/model.md, "Experiments"):

=========  ===========  ==============  ==============================  ==================
id         trajectory   start pose      sensor faults                   actuator
=========  ===========  ==============  ==============================  ==================
E1         circle       (8, 0, pi/2)    none                            eta = (1, 1)
E2         circle       (8, 0, pi/2)    5 % noise on every sensor       eta = (1, 1)
E3         circle       (8, 0, pi/2)    as E2                           eta_R = 0.6
E4         figure-8     (0, 0, 0)       5 % noise on the pose sensor    eta_R = 0.6
E4-paper   as E4, but the noise is withheld from PID and SMC, as the paper did
=========  ===========  ==============  ==============================  ==================

"5 %" is sigma = 0.05 x the channel's scale: the trajectory's size (10 m) for X and Y, pi for
theta, the peak fault-free wheel speed for Omega_L and Omega_R.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from firmware_model.datafile import read_data
from firmware_model.errors import UserError
from firmware_model.params import DEFAULT, Params
from firmware_model.programs.process_image import ENC_RANGE, POS_RANGE
from hil.sim.faults import ActuatorFault, FaultSchedule, FaultScheduleError, paper_noise
from hil.sim.trajectories import Circle, FigureEight, Trajectory, from_dict
from hil.sim.truth import Ground

__all__ = ["Scenario", "SCENARIOS", "get_scenario", "load_scenario", "resolve_scenario",
           "ScenarioError", "check_reference", "SPEED_MAX", "TURN_RATE_MAX", "MAX_DURATION_S"]

#: The speed envelope a reference must stay inside [m/s]: the v_max that every controller's
#: kinematic layer limits its demand to (``KanayamaGains``, ``PidGains``: 2.0 m/s). A faster
#: reference cannot be followed (the controller never asks for more).
SPEED_MAX = 2.0
#: The turn-rate envelope [rad/s]: every controller's omega_max (1.5 rad/s).
TURN_RATE_MAX = 1.5
#: Step of the reference samples the envelope check takes [s], and their largest number.
_CHECK_STEP = 0.05
_CHECK_SAMPLES = 24001
#: The longest scenario a file may declare [s] (``hil.cli.validation.MAX_DURATION_S``).
MAX_DURATION_S = 3600.0


class ScenarioError(UserError, ValueError):
    """An unknown scenario name or a malformed scenario file."""


@dataclass(frozen=True)
class Scenario:
    name: str
    trajectory: Trajectory
    initial_pose: tuple[float, float, float]
    faults: FaultSchedule = field(default_factory=FaultSchedule)
    duration: float = 120.0
    #: Steady window for the metrics [s].
    window: tuple[float, float] = (30.0, 120.0)
    #: Controllers that get the scenario without its sensor faults (E4-paper).
    sensor_faults_withheld_from: tuple[str, ...] = ()
    description: str = ""
    #: What the paper reports for this experiment (text, for tables).
    paper_result: str = ""
    #: Ground variation for the truth plant (``hil.sim.truth.Ground``; a file's ``ground``
    #: table); the paper plant has none and ignores it.
    ground: Ground = field(default_factory=Ground)

    def channel_scales(self, params: Params = DEFAULT) -> tuple[float, float, float, float, float]:
        """The scale each channel's "level" noise refers to (MODEL.md §6)."""
        veh = params.vehicle
        w = self.trajectory.peak_wheel_speed(veh.B, veh.r, self.duration)
        s = self.trajectory.scale
        return (s, s, math.pi, w, w)

    def faults_for(self, controller: str) -> FaultSchedule:
        # a fixed-point twin ("pid-fixed", "smc-real") sees what its float original sees
        base = controller.rpartition("-")[0] if controller.endswith(("-fixed", "-real", "-st")) \
            else controller
        if base in self.sensor_faults_withheld_from:
            return FaultSchedule(sensor=(), actuator=self.faults.actuator)
        return self.faults

    def with_faults(self, faults: FaultSchedule) -> Scenario:
        return replace(self, faults=faults)


_CIRCLE = Circle(radius=10.0, omega=0.1)
_EIGHT = FigureEight(ax=10.0, ay=5.0, y0=6.8, omega=0.1)
_START_CIRCLE = (8.0, 0.0, math.pi / 2)  # Decision: heading pi/2 (not given in the paper)
_RIGHT_60 = FaultSchedule(actuator=(ActuatorFault(side="right", eta=0.6, start=0.0),))
_NOISE_ALL = paper_noise(DEFAULT.paper_noise_level)
_NOISE_POSE = paper_noise(DEFAULT.paper_noise_level, channels=("x", "y", "theta"))

SCENARIOS: dict[str, Scenario] = {
    "E1": Scenario("E1", _CIRCLE, _START_CIRCLE, description="circle, no faults",
                   paper_result="all converge; PID max pose error ~7 cm"),
    "E2": Scenario("E2", _CIRCLE, _START_CIRCLE, _NOISE_ALL,
                   description="circle, 5 % noise on every sensor",
                   paper_result="PID > 0.4 m, SMC ~0.2 m, proposed < 0.1 m"),
    "E3": Scenario("E3", _CIRCLE, _START_CIRCLE, _NOISE_ALL + _RIGHT_60,
                   description="circle, 5 % noise on every sensor, right motor at 60 %",
                   paper_result="PID grows further, SMC about the same, proposed smallest"),
    "E4": Scenario("E4", _EIGHT, (0.0, 0.0, 0.0), _NOISE_POSE + _RIGHT_60,
                   description="figure-eight, 5 % pose noise (every controller), right motor 60 %",
                   paper_result="initial error ~6.8 m; PID max ~4.5 m; proposed fastest"),
    "E4-paper": Scenario("E4-paper", _EIGHT, (0.0, 0.0, 0.0), _NOISE_POSE + _RIGHT_60,
                         sensor_faults_withheld_from=("pid", "smc"),
                         description="E4 as the paper ran it: no sensor noise for PID and SMC",
                         paper_result="as E4"),
}


def get_scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ScenarioError(
            f"unknown scenario {name!r}; expected one of {list(SCENARIOS)!r} or a .toml/.json file"
        ) from None


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def check_reference(scenario: Scenario, params: Params = DEFAULT,
                    duration: float | None = None) -> None:
    """Refuse a reference the vehicle cannot follow over ``duration`` (default: the
    scenario's), before any run (docs/tutorial.md, "Bad input"):

    - a speed above ``SPEED_MAX`` or a turn rate above ``TURN_RATE_MAX`` anywhere;
    - a reference point or the initial pose outside the position range of the process image
      and of the CAN message set (+-1000 m, ``process_image.POS_RANGE``);
    - a reference that never moves, or any non-finite sample;
    - wheel speeds whose encoder pulses per scan leave the ENC range (+-1000 pulses).
    """
    import numpy as np


    traj, name = scenario.trajectory, scenario.name
    t_end = float(scenario.duration if duration is None else duration)
    n = int(min(_CHECK_SAMPLES, max(2, math.ceil(t_end / _CHECK_STEP) + 1)))
    veh, sen, tim = params.vehicle, params.sensors, params.timing
    wheel_max = ENC_RANGE * 2 * math.pi / (sen.encoder_ppr * tim.controller_period)
    for point in getattr(traj, "points", ()):
        if not max(abs(float(point[0])), abs(float(point[1]))) <= POS_RANGE:
            raise ScenarioError(f"{name}: waypoint {[float(v) for v in point]!r} is outside "
                                f"the position range of the PLC and the CAN frames "
                                f"(+-{POS_RANGE:g} m)")
    peak_v = 0.0
    with np.errstate(all="ignore"):
        for t in np.linspace(0.0, t_end, n):
            t = float(t)
            try:
                x, y, *_ = traj.pva(t)
                v, w = traj.speed_and_yaw_rate(t)
            except (ArithmeticError, ValueError) as exc:
                raise ScenarioError(f"{name}: the reference cannot be evaluated at t = {t:g} s "
                                    f"({exc})") from None
            if not all(map(math.isfinite, (x, y, v, w))):
                raise ScenarioError(f"{name}: the reference is not finite at t = {t:g} s")
            if abs(x) > POS_RANGE or abs(y) > POS_RANGE:
                raise ScenarioError(
                    f"{name}: the reference reaches ({x:.6g}, {y:.6g}) m at t = {t:g} s, "
                    f"outside the position range of the PLC and the CAN frames "
                    f"(+-{POS_RANGE:g} m)")
            if v > SPEED_MAX * (1 + 1e-9):
                raise ScenarioError(
                    f"{name}: the reference asks for {v:.4g} m/s at t = {t:g} s; the vehicle's "
                    f"envelope is {SPEED_MAX:g} m/s (every controller's v_max)")
            if abs(w) > TURN_RATE_MAX * (1 + 1e-9):
                raise ScenarioError(
                    f"{name}: the reference turns at {w:.4g} rad/s at t = {t:g} s; the "
                    f"vehicle's envelope is {TURN_RATE_MAX:g} rad/s (every controller's "
                    f"omega_max)")
            wheel = (v + 0.5 * veh.B * abs(w)) / veh.r
            if wheel > wheel_max:
                raise ScenarioError(
                    f"{name}: at t = {t:g} s a wheel must turn {wheel:.4g} rad/s, beyond the "
                    f"encoder range ({ENC_RANGE} pulses per scan = {wheel_max:.4g} rad/s)")
            peak_v = max(peak_v, v)
    if peak_v <= 1e-6:
        raise ScenarioError(f"{name}: the reference never moves (speed 0 over "
                            f"[0, {t_end:g}] s)")
    pose = scenario.initial_pose
    if not all(map(math.isfinite, pose)) or max(abs(pose[0]), abs(pose[1])) > POS_RANGE:
        raise ScenarioError(f"{name}: initial_pose {list(pose)!r} is outside the position "
                            f"range (+-{POS_RANGE:g} m)")


#: Geometric fields that must be strictly positive, by trajectory type.
_POSITIVE_FIELDS = {"circle": ("radius",), "figure_eight": ("ax", "ay")}


# long function: the keys of a scenario file checked in order, each with its own
# error message
def load_scenario(path: str | Path) -> Scenario:
    """A user scenario from TOML or JSON::

        name = "yard"
        duration = 90.0
        initial_pose = [0.0, 0.0, 0.0]
        window = [20.0, 90.0]
        [trajectory]
        type = "waypoints"            # circle | figure_eight | line | waypoints
        points = [[0, 0], [20, 0], [20, 15]]
        speed = 1.0
        [faults]                      # same tables as a fault schedule file ...
        file = "faults.toml"          # ... or a schedule file, relative to this file
        [ground]                      # truth plant only (hil.sim.truth.Ground)
        slope_x = 0.05                # grade [rad] along +X
        patches = [{x0 = 5, x1 = 15, y0 = -5, y1 = 5, mu_scale = 0.5}]
    """
    path = Path(path)
    data = read_data(path, ScenarioError, "scenario")
    where = path.name
    if not isinstance(data, dict):
        raise ScenarioError(f"{where}: expected a table, got {type(data).__name__}")
    allowed = {"name", "duration", "initial_pose", "window", "trajectory", "faults",
               "description", "ground"}
    for key in data:
        if key not in allowed:
            raise ScenarioError(f"{where}.{key}: unknown field (fields: {sorted(allowed)!r})")
    if "trajectory" not in data:
        raise ScenarioError(f"{where}.trajectory: required")
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise ScenarioError(f"{where}.{key}: expected a string, got {data[key]!r}")
    tdict = data["trajectory"]
    if isinstance(tdict, dict):
        for key in _POSITIVE_FIELDS.get(tdict.get("type"), ()):
            v = tdict.get(key)
            if _is_number(v) and not v > 0:
                raise ScenarioError(f"{where}.trajectory.{key}: expected a positive number, "
                                    f"got {v!r}")
    try:
        traj = from_dict(data["trajectory"], where=f"{where}.trajectory")
    except ValueError as exc:
        raise ScenarioError(str(exc)) from exc
    pose = data.get("initial_pose", [0.0, 0.0, 0.0])
    if not isinstance(pose, list) or len(pose) != 3 or not all(map(_is_number, pose)):
        raise ScenarioError(f"{where}.initial_pose: expected [x, y, theta], got {pose!r}")
    duration = data.get("duration", 120.0)
    if not _is_number(duration) or not duration > 0:
        raise ScenarioError(f"{where}.duration: expected a positive number, got {duration!r}")
    window = data.get("window", [min(30.0, duration / 4), float(duration)])
    if (not isinstance(window, list) or len(window) != 2 or not all(map(_is_number, window))
            or not 0 <= window[0] < window[1] <= duration):
        raise ScenarioError(f"{where}.window: expected [start, end] with 0 <= start < end <= "
                            f"duration ({duration!r}), got {window!r}")
    faults = FaultSchedule()
    if "faults" in data:
        if not isinstance(data["faults"], dict):
            raise ScenarioError(f"{where}.faults: expected a table, got {data['faults']!r}")
        f = dict(data["faults"])
        if "file" in f and not isinstance(f["file"], str):
            raise ScenarioError(f"{where}.faults.file: expected a file name, got {f['file']!r}")
        try:
            if "file" in f:
                faults = FaultSchedule.load(path.parent / f.pop("file"))
            if f:
                faults = faults + FaultSchedule.from_dict(f, where=f"{where}.faults")
        except FaultScheduleError as exc:
            raise ScenarioError(str(exc)) from exc
    if not duration <= MAX_DURATION_S:
        raise ScenarioError(f"{where}.duration: expected at most {MAX_DURATION_S:g} s, "
                            f"got {duration!r}")
    try:
        ground = Ground.from_dict(data["ground"], f"{where}.ground") if "ground" in data \
            else Ground()
    except UserError as exc:
        raise ScenarioError(str(exc)) from None
    scenario = Scenario(name=str(data.get("name", path.stem)), trajectory=traj,
                        initial_pose=tuple(float(v) for v in pose), faults=faults,
                        duration=float(duration), window=(float(window[0]), float(window[1])),
                        description=str(data.get("description", "")), ground=ground)
    check_reference(scenario)
    return scenario


def resolve_scenario(name_or_path: str) -> Scenario:
    """A named scenario, or a scenario file when the argument ends in .toml or .json."""
    if name_or_path.endswith((".toml", ".json")):
        return load_scenario(name_or_path)
    return get_scenario(name_or_path)
