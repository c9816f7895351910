"""Benchmark: cost per call of the camera Jacobian, the camera pose, and Jacobian + DLS.

    uv run python -m scenarios.bench.kinematics [--n 5000]

Prints µs per call and the ratio to the 0.2 ms per-step budget. Uses the scene's T_HAND_CAM
and finger opening (sim.scene).
"""

from __future__ import annotations

import numpy as np

from controllers.kinematics import (
    DLSConfig,
    benchmark,
    inverse_kinematics,
    offset_pose,
)
from scenarios.core.cli import OneLineParser, nonnegative_int, positive_int
from sim.panda_rig import build_kinematics

BUDGET_US = 200.0


def main(argv: list[str] | None = None) -> None:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=positive_int, default=5000, help="calls per measurement")
    ap.add_argument("--seed", type=nonnegative_int, default=0)
    args = ap.parse_args(argv)

    kin = build_kinematics()  # the robot the loop drives (sim.panda_rig)
    benchmark(kin, n=200, seed=args.seed)  # warm-up
    res = benchmark(kin, n=args.n, seed=args.seed)
    print(f"T_hand_cam: sim.scene; {args.n} random configurations; DLSConfig()={DLSConfig()}")
    for k, v in res.items():
        print(f"  {k:24s} {v:8.1f} µs/call   ({v / BUDGET_US:5.1%} of the 0.2 ms budget)")

    import time

    q_star = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785])
    T_start = offset_pose(kin.camera_pose(q_star), [1e-3, 0, 0], [0, np.deg2rad(1.0), 0])
    t = time.perf_counter()
    reps = 50
    for _ in range(reps):
        inverse_kinematics(kin, T_start, q_star)
    print(f"  {'ik_1mm_1deg_ms':24s} {(time.perf_counter() - t) / reps * 1e3:8.2f} ms/call")
