"""A campaign batched (``hil.campaign.batched.evaluate_batched``) against one case at a time
(``hil.campaign.cases.evaluate``, what ``--executor local`` runs), one core, measured in the same
run: ftc-fixed, E1-length (120 s) random stress scenarios, the whole verdict (closed loop,
properties, metrics) in both.

    python -m benchmarks.bench_batch [--n 1000] [--single 20] [--duration 120]
        [--plant paper|truth|both] [--json]

The one-by-one figure is measured on the first ``--single`` cases of the same campaign and
given per case (1,000 one-by-one E1-length runs take about 1.8 h on this machine); the
verdicts of those cases must be identical in both (reported as ``verdicts_identical``). For
context, the same cases one by one on the executor's C back end (when a C compiler exists).
``--plant both`` (the default) measures the paper plant and then the truth plant (issue 19:
the batched runner keeps >= 10x against one by one on both).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402 - the thread variables must be set before numpy loads
import json  # noqa: E402
import time  # noqa: E402

from benchmarks.bench_closed_loop import pin_to_one_cpu  # noqa: E402
from firmware_model.controllers import make_controller  # noqa: E402
from firmware_model.fixed.c_backend import c_compiler  # noqa: E402
from hil.campaign.batched import evaluate_batched  # noqa: E402
from hil.campaign.cases import evaluate, random_cases  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="both", choices=("both", "paper", "truth"))
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--single", type=int, default=20)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--controller", default="ftc-fixed")
    ap.add_argument("--envelope", default="stress")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-pin", action="store_true")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    cpu = None if a.no_pin else pin_to_one_cpu()
    for plant in (("paper", "truth") if a.plant == "both" else (a.plant,)):
        measure(a, plant, cpu)


def measure(a, plant: str, cpu) -> None:
    cases = random_cases(a.n, a.seed, a.envelope, [a.controller], duration=a.duration,
                         plant=plant)
    ctrl = make_controller(a.controller)
    t0 = time.perf_counter()
    singles = [evaluate(cases[j], ctrl) for j in range(a.single)]
    t_single = (time.perf_counter() - t0) / a.single
    t_c = None
    if c_compiler() is not None and a.controller.endswith("-fixed"):
        from firmware_model.programs.registry import make_fixed_controller

        cctrl = make_fixed_controller(a.controller.removesuffix("-fixed"), backend="c")
        t0 = time.perf_counter()
        for j in range(a.single):
            evaluate(cases[j], cctrl)
        t_c = (time.perf_counter() - t0) / a.single
    t0 = time.perf_counter()
    batched = evaluate_batched(cases)
    t_batch = (time.perf_counter() - t0) / a.n
    same = all(singles[j].to_dict() == batched[j].to_dict() for j in range(a.single))
    out = {"plant": plant, "scenarios": a.n, "duration_s": a.duration,
           "controller": a.controller,
           "envelope": a.envelope, "cpu": cpu,
           "one_by_one_s_per_case": round(t_single, 4),
           "one_by_one_c_backend_s_per_case": None if t_c is None else round(t_c, 4),
           "batched_s_per_case": round(t_batch, 4),
           "speedup": round(t_single / t_batch, 2),
           "one_by_one_total_estimate_s": round(t_single * a.n, 1),
           "batched_total_s": round(t_batch * a.n, 1),
           "verdicts_identical": same,
           "raised": [v.case.index for v in batched if v.error is not None]}
    if a.json:
        print(json.dumps(out))
        return
    print(f"$ python -m benchmarks.bench_batch --n {a.n} --single {a.single} "
          f"--duration {a.duration:g} --plant {plant}")
    print(f"{a.n} {a.envelope} cases of {a.duration:g} s, {a.controller}, {plant} plant, "
          f"one CPU ({cpu})")
    print(f"{'what':<34}{'s per case':>12}{'total [s]':>12}")
    print(f"{'one by one (evaluate), measured':<34}{t_single:>12.3f}"
          f"{t_single * a.n:>12.0f}  (estimate from {a.single} cases)")
    if t_c is not None:
        print(f"{'one by one, C back end (context)':<34}{t_c:>12.3f}{t_c * a.n:>12.0f}")
    print(f"{'batched (evaluate_batched)':<34}{t_batch:>12.3f}{t_batch * a.n:>12.0f}")
    print(f"speed-up {t_single / t_batch:.1f}x; verdicts of the {a.single} cases identical: "
          f"{same}")
    for v in batched:
        if v.error is not None:
            print(f"case {v.case.index} raised (judged one by one): {v.error}")


if __name__ == "__main__":
    main()
