"""Batched det J* for 100,000 configurations vs a pinocchio per-configuration loop.

Run: python benchmarks/bench_dynamics.py [--count 100000] [--robot spatial6]
The batched side is the compiled float kernel (``smap_core.robot.float_kernels``); the
generic numpy code the certified engine evaluates on boxes is timed once beside it.
Both sides compute J* = J_m - J_b M_b^-1 M_bm and its determinant on the same
configurations; the pinocchio loop (crba + frame Jacobian + solve + det per call) is
timed on a subsample and scaled, which the output says.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import smap_core  # noqa: E402
from pin_reference import PinocchioRobot  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=100_000)
    parser.add_argument("--pin-count", type=int, default=20_000, help="configurations timed for the pinocchio loop")
    parser.add_argument("--robot", default="spatial6")
    args = parser.parse_args()
    robot = smap_core.load_robot(args.robot)
    ref = PinocchioRobot(args.robot)
    q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (args.count, robot.n))

    robot.det_generalized_jacobian(q[:100])  # warm-up (compiles or loads the cached kernel)
    best = best_cpu = np.inf
    for _ in range(5):
        t0, c0 = time.perf_counter(), time.process_time()
        det = robot.det_generalized_jacobian(q)
        best, best_cpu = min(best, time.perf_counter() - t0), min(best_cpu, time.process_time() - c0)
    t0, c0 = time.perf_counter(), time.process_time()
    det_generic = np.linalg.det(robot.generalized_jacobian(q, method="generic"))
    t_gen, c_gen = time.perf_counter() - t0, time.process_time() - c0
    k = min(args.pin_count, args.count)
    t0, c0 = time.perf_counter(), time.process_time()
    det_pin = np.array([ref.det_generalized_jacobian(x) for x in q[:k]])
    t_pin, c_pin = ((time.perf_counter() - t0) * args.count / k, (time.process_time() - c0) * args.count / k)
    err = np.max(np.abs(det[:k] - det_pin) / np.maximum(np.abs(det_pin), 1e-12))
    print(f"robot {args.robot}, {args.count} configurations")
    print(f"{'implementation':<40}{'wall s':>9}{'cpu s':>9}{'configs/s (wall)':>18}")
    print(f"{'smap_core batched (compiled, best of 5)':<40}{best:>9.3f}{best_cpu:>9.3f}{args.count / best:>18.0f}")
    print(f"{'smap_core generic numpy code (once)':<40}{t_gen:>9.3f}{c_gen:>9.3f}{args.count / t_gen:>18.0f}")
    print(f"{'pinocchio loop (' + str(k) + ' timed, scaled)':<40}{t_pin:>9.3f}{c_pin:>9.3f}{args.count / t_pin:>18.0f}")
    print(f"ratio pinocchio loop / batched: {t_pin / best:.1f}x wall, {c_pin / best_cpu:.1f}x cpu time")
    print(f"max relative det difference: {err:.1e} vs pinocchio, {np.max(np.abs(det - det_generic) / np.abs(det_generic)):.1e} vs the generic code")


if __name__ == "__main__":
    main()
