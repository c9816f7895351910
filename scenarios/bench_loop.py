"""Benchmark of the closed loop: per-step cost breakdown and loop rate vs render-only rate.

Runs, in one process and one go: (1) the render-only frame rate of the wrist camera (the
baseline: nothing but ``render_wrist`` after each physics step), (2) the full loop without
recording, (3) the full loop with the Rerun recording. Prints the per-step breakdown
(render, extract, control, Pinocchio, physics, logging) and each loop's rate as a fraction
of the render-only rate (goal: ≥ 85 %, i.e. everything but rendering ≤ 15 % of a step).
With ``--readme`` the table is written into README.md (block "loop-speed").

Usage: uv run scenarios/bench_loop.py [--steps N] [--readme]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from controllers.kinematics import inverse_kinematics
from scenarios.readme_blocks import write_block
from scenarios.robot_cases import ibvs_demo
from scenarios.runner import RunOptions, build_kinematics, run
from sim.scene import Q_READY
from sim.world import World, WorldConfig

STAGES = ("render", "extract", "control", "kinematics", "physics", "record")


def render_only_ms(scn, steps: int) -> float:
    """Median time of one wrist render (after a physics step) at the scenario's camera."""
    kin = build_kinematics()
    q = inverse_kinematics(kin, scn.T_world_cam_star, Q_READY)
    with World(
        WorldConfig(target=scn.target, T_world_target=scn.T_world_target, q0=q, camera=scn.camera)
    ) as world:
        world.reset(q)
        world.render_wrist()
        times = []
        qdot = np.full(7, 0.02)
        for k in range(steps):
            world.step(qdot if (k // 20) % 2 == 0 else -qdot)
            t = time.perf_counter()
            world.render_wrist()
            times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--readme", action="store_true", help="write the table into README.md")
    args = ap.parse_args(argv)
    scn = dataclasses.replace(ibvs_demo()[1], steps=args.steps, hold_convergence=True)
    base = render_only_ms(scn, args.steps)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, record in (("loop, no recording", False), ("loop + Rerun recording", True)):
            res = run(scn, RunOptions(out=Path(tmp), record=record, quiet=True))
            rows[label] = res.summary["timings"]
    lines = [
        f"Closed loop at {scn.camera.width}×{scn.camera.height}, rendered features, "
        f"{args.steps} steps of `{scn.name}` (`uv run scenarios/bench_loop.py`):",
        "",
        "| per step (ms) | " + " | ".join(STAGES) + " | whole step | rate vs render-only |",
        "|---|" + "---|" * (len(STAGES) + 2),
        f"| render only (baseline) | {base:.2f} | "
        + " | ".join("—" for _ in STAGES[1:])
        + f" | {base:.2f} | 100 % |",
    ]
    for label, t in rows.items():
        whole = t["loop_ms_per_step"]
        cells = " | ".join(f"{t[f'{s}_ms_per_step']:.2f}" for s in STAGES)
        lines.append(f"| {label} | {cells} | {whole:.2f} | {100 * base / whole:.0f} % |")
    lines += [
        "",
        "Render-only is the median frame time; loop figures are means over the run (the whole "
        "step also counts the bookkeeping between stages). Goal: ≥ 85 % of the render-only rate.",
    ]
    text = "\n".join(lines)
    print(text)
    if args.readme:
        write_block("loop-speed", "scenarios/bench_loop.py", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
