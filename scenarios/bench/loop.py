"""Benchmark of the closed loop: per-step cost breakdown and loop rate vs render-only rate.

Runs, in one process and one go: the full loop without recording, with the Rerun recording
from a worker thread and from the loop itself, and the render-only baseline (nothing but
``render_wrist``, replayed along the joint path of the first loop run: the same images).
Prints the per-step breakdown (the loop's stages: measure = OpenCV extraction, control = depth
and law, plan = Pinocchio DLS, judge = the outcome rule, observe = trace and recording,
advance = MuJoCo physics and the wrist render) and
each loop's rate as a fraction of the render-only rate (goal: ≥ 85 %, i.e. everything but
rendering ≤ 15 % of a step).
With ``--readme`` the table is written into README.md (block "loop-speed").

Usage: uv run scenarios/bench.py loop [--steps N] [--readme]
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from controllers.servo import STAGES  # measure, control, plan, judge, observe, advance
from scenarios.core.cli import OneLineParser, positive_int
from scenarios.core.progress import progress
from scenarios.core.readme_blocks import write_block
from scenarios.core.runner import RunOptions, run
from scenarios.core.scenario_file import load_case
from sim.world import World, WorldConfig


def render_only_ms(scn, q_path: np.ndarray) -> float:
    """Mean time of one wrist render along the joint path ``q_path`` (k, 7) of a loop run:
    the same images the loop rendered, and nothing else."""
    with World(
        WorldConfig(
            target=scn.target, T_world_target=scn.T_world_target, q0=q_path[0], camera=scn.camera
        )
    ) as world:
        for q in q_path[:10]:  # warm-up: GL context, shaders, texture upload
            world.reset(q)
            world.render_wrist()
        times = []
        for q in q_path:
            world.reset(q)
            t = time.perf_counter()
            world.render_wrist()
            times.append(time.perf_counter() - t)
    return 1e3 * float(np.mean(times))


VARIANTS = (
    ("loop, no recording", False, True),
    ("loop + recording (worker thread)", True, True),
    ("loop + recording (in the loop)", True, False),
)


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=positive_int, default=200)
    ap.add_argument(
        "--rounds", type=positive_int, default=3, help="interleaved repetitions (median)"
    )
    ap.add_argument("--readme", action="store_true", help="write the table into README.md")
    args = ap.parse_args(argv)
    scn = dataclasses.replace(
        load_case("demo_exact_current"), steps=args.steps, hold_convergence=True
    )
    # interleaved rounds: every variant and the baseline once per round, so that the machine's
    # load drifts hit all of them alike; each figure is the median over the rounds
    timings = {label: [] for label, _, _ in VARIANTS}
    ratios = {label: [] for label, _, _ in VARIANTS}
    bases = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in progress(range(args.rounds), desc="bench_loop rounds", unit="round"):
            q_path = None
            round_t = {}
            for label, record, threaded in VARIANTS:
                opts = RunOptions(
                    out=Path(tmp), record=record, record_threaded=threaded, quiet=True
                )
                res = run(scn, opts)
                round_t[label] = res.summary["timings"]
                q_path = res.trace.q if q_path is None else q_path
            base = render_only_ms(scn, q_path)
            bases.append(base)
            for label, t in round_t.items():
                timings[label].append(t)
                ratios[label].append(base / t["loop_ms_per_step"])
    base = float(np.median(bases))
    lines = [
        f"Closed loop at {scn.camera.width}×{scn.camera.height}, rendered features, "
        f"{args.steps} steps of `{scn.name}`, median of {args.rounds} interleaved rounds "
        "(`uv run scenarios/bench.py loop`):",
        "",
        "| per step (ms) | render only | " + " | ".join(STAGES) + " | whole step | rate vs "
        "render-only |",
        "|---|" + "---|" * (len(STAGES) + 3),
        f"| render only (baseline) | {base:.2f} | "
        + " | ".join("—" for _ in STAGES)
        + f" | {base:.2f} | 100 % |",
    ]
    for label, ts in timings.items():
        med = {k: float(np.median([t[k] for t in ts])) for k in ts[0]}
        cells = " | ".join(f"{med[f'{s}_ms_per_step']:.2f}" for s in STAGES)
        rate = 100 * float(np.median(ratios[label]))
        lines.append(f"| {label} | — | {cells} | {med['loop_ms_per_step']:.2f} | {rate:.0f} % |")
    lines += [
        "",
        "Means over each run, medians over the rounds; the whole step also counts the "
        "bookkeeping between stages; the rate is the median of the per-round ratios. "
        "Goals: ≥ 90 % of the render-only rate without recording, ≥ 85 % with.",
    ]
    text = "\n".join(lines)
    print(text)
    if args.readme:
        write_block("loop-speed", "scenarios/bench.py loop", text)
    return 0
