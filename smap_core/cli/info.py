"""``smap info ROBOT|MAP.h5``: describe a robot (joints, limits, masses, det J* or, for a
redundant arm, sigma_min J*) or a map (with the singular set it encloses: ``det J* = 0``
or ``rank J* < 6``)."""

from __future__ import annotations

import argparse

import numpy as np

from smap_core.cli.common import measure_line, parse_vector


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="describe a robot (preset or spec) or a map file")
    p.add_argument("target", help="robot preset name, robot spec TOML, or a map file (.h5)")
    p.add_argument("--q", help="configuration for det J* (sigma_min J* for a redundant arm), comma-separated "
                                   "(default: neutral)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.target.endswith((".h5", ".hdf5")):
        from smap_core.maps.merge import describe_refinements
        from smap_core.maps.smap import load_map

        smap = load_map(args.target)
        print("\n".join([smap.summary(), *describe_refinements(smap)]))
        return 0
    from smap_core.maps.smap import SINGULARITY
    from smap_core.robot.robot import load_robot

    robot = load_robot(args.target)
    q = robot.neutral if args.q is None else robot.check_q(parse_vector(args.q, "--q", robot.n))
    m = robot.model
    print(f"robot       {robot.name} ({robot.source})")
    print(f"urdf        {robot.urdf_path}")
    print(f"digest      {robot.digest}")
    print(f"base        {m.motion}, spacecraft + fixed links {m.masses[0]:.3f} kg, total {robot.total_mass:.3f} kg")
    print(f"locked      {', '.join(f'{k}={v:g}' for k, v in m.locked.items()) or '-'}")
    print(f"end effect. {m.end_effector}, J* is {robot.task_dim}x{robot.n}")
    print(f"singularity {SINGULARITY[robot.singularity]} ({robot.singularity!r})")
    w = max(16, *(len(name) for name in robot.joint_names))
    print(f"joints      {'name':<{w}} lower [rad]  upper [rad]  body mass [kg]")
    for i, name in enumerate(robot.joint_names):
        print(f"  {i + 1}  {name:<{w}} {robot.lower[i]:>11.4f}  {robot.upper[i]:>11.4f}  {m.masses[i + 1]:>14.3f}")
    print(f"q           [{', '.join(f'{v:.4f}' for v in q)}]")
    print(measure_line(robot, q))
    print(f"det M_b     {float(np.linalg.det(robot.system_matrices(q).M_b)):.6e}")
    return 0
