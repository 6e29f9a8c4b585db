"""The float ``ftc`` against its ideal-mode program on the same inputs (tests/test_multirate.py,
tests/test_turning_moment.py): the float controller drives the closed loop, and the program
(float64, exact constants: ``S7_1200_REAL`` in ``mode="ideal"``) is stepped with the very same
measurement and reference every period."""

from __future__ import annotations

import functools


def torque_gap(rated_program: bool = True, seconds: float = 6.0, seed: int = 0,
               plant: str = "paper"):
    """Run E1 for ``seconds`` on ``plant``; -> (the largest torque difference [N m] between
    the float ``ftc`` and the program, the float controller). ``rated_program`` False builds
    the program single-rate (``rates={}``) against the multi-rate reference."""
    from firmware_model.controllers import make_controller
    from firmware_model.fixed.targets import S7_1200_REAL
    from firmware_model.params import DEFAULT
    from firmware_model.programs import ftc as ftc_program
    from firmware_model.programs.controller import FixedPointController
    from firmware_model.programs.registry import program_gains
    from hil.sim.runner import run
    from hil.sim.scenarios import get_scenario

    ref = make_controller("ftc")
    factory = ftc_program.build if rated_program else functools.partial(ftc_program.build,
                                                                         rates={})
    prog = FixedPointController(params=DEFAULT, gains=program_gains("ftc"),
                                target=S7_1200_REAL, mode="ideal", factory=factory)
    step = ref.step
    worst = [0.0]

    def tee(meas, r):
        u = step(meas, r)
        v = prog.step(meas, r)
        worst[0] = max(worst[0], abs(u[0] - v[0]), abs(u[1] - v[1]))
        return u

    ref.step = tee
    prog.reset()
    run(get_scenario("E1"), ref, seed=seed, duration=seconds, plant=plant)
    return worst[0], ref
