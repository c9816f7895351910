"""How the paper's unstable case ends on the robot, as a function of the gain λ.

Runs ``scenarios/cases/paper_unstable.toml`` with ideal features for several constant gains
(20 ms period) and tabulates the outcome, when the camera left the goal and where it ended
(README block "gain").

Usage: uv run scenarios/experiment.py gain [--gains 5 10 15 20 25 30] [--steps 6000] [--readme]
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

from controllers.ibvs import ConstantGain
from scenarios.core.cli import OneLineParser, positive_float, positive_int
from scenarios.core.progress import progress
from scenarios.core.readme_blocks import write_block
from scenarios.core.runner import RunOptions, run
from scenarios.core.scenario_file import load_case


def _mm(t) -> str:
    return "(" + ", ".join(f"{1e3 * v:+.0f}" for v in t) + ")"


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", type=positive_float, nargs="+", default=[5, 10, 15, 20, 25, 30])
    ap.add_argument("--steps", type=positive_int, default=6000)
    ap.add_argument("--readme", action="store_true")
    args = ap.parse_args(argv)
    base = load_case("paper_unstable")
    lines = [
        f"`paper_unstable` with ideal features, {args.steps} steps of "
        f"{base.control_period * 1e3:.0f} ms, for several gains "
        "(`uv run scenarios/experiment.py gain`):",
        "",
        "| start t (mm) | λ (1/s) | λT | outcome @ iteration | left the goal @ | "
        "final ‖s − s*‖ (px) | final ‖t‖ (mm) | final ‖θu‖ (°) | final ‖v‖ |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        grid = [(sign, lam) for sign in (-1.0, 1.0) for lam in args.gains]
        for sign, lam in progress(grid, desc="gain study", unit="run"):
            t0 = tuple(sign * abs(v) for v in base.initial_translation)
            scn = dataclasses.replace(
                base, gain=ConstantGain(lam), steps=args.steps, initial_translation=t0
            )
            s = run(
                scn, RunOptions(out=Path(tmp), ideal_features=True, record=False, quiet=True)
            ).summary
            lines.append(
                f"| {_mm(t0)} | {lam:g} | {lam * base.control_period:.2f} | {s['outcome']} @ "
                f"{s['outcome_iteration']} | {s['departure_iteration']} | "
                f"{s['feature_error_px']['final']:.3g} | "
                f"{s['final_translation_error_mm']:.3g} | "
                f"{s['final_rotation_error_deg']:.3g} | {s['final_twist_norm']:.2g} |"
            )
    text = "\n".join(lines)
    print(text)
    if args.readme:
        write_block("gain", "scenarios/experiment.py gain", text)
    return 0
