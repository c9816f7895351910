"""Run every robot scenario and tabulate prediction vs observation (README block "robot").

The scenarios are the files ``scenarios/cases/<name>.toml`` named in :data:`ROBOT_CASES`. Each
runs with ideal features (exact projection) and, unless ``--ideal-only``, with rendered images +
OpenCV in the loop. Recordings and JSON summaries go to ``--out``.

Usage: uv run scenarios/run_all.py [--out out/all] [--ideal-only] [--no-record] [--readme]
       [the options of every scenario script: --steps, --seed, --noise, --image-every,
       --ideal-features, what-if overrides (not with --readme)]
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

from controllers.errors import IBVSError
from scenarios.core.cli import (
    apply_overrides,
    argument_parser,
    handle_termination,
    options_from_args,
)
from scenarios.core.progress import progress
from scenarios.core.readme_blocks import write_block
from scenarios.core.runner import run
from scenarios.core.scenario_file import load_case

#: The robot scenarios of the table, in its order (files in scenarios/cases/).
ROBOT_CASES = (
    "paper_unstable",
    "paper_stable",
    "paper_unstable_noise",
    "paper_stable_intrinsics",
    "planar_green",
    "planar_red",
    *(f"demo_{d}_{c}" for d in ("exact", "constant") for c in ("desired", "current", "mean")),
)


#: feature errors below this (px) are floating-point round-off: their digits change with the
#: MuJoCo build, so the table says "< 1e-9" instead of printing them
ROUNDOFF_PX = 1e-9


def _g(x, fmt=".3g") -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _px(x) -> str:
    return "< 1e-9" if x is not None and 0 <= x < ROUNDOFF_PX else _g(x)


def _observed(s: dict) -> str:
    it = s["outcome_iteration"]
    return f"{s['outcome']} @ {it}" if it is not None else s["outcome"]


def format_cells(summary: dict) -> list[str]:
    """The cells of one mode (ideal or rendered) of a scenario's row."""
    agree = {True: "yes", False: "**no**", None: "n/a"}[summary["prediction_agrees"]]
    return [
        _observed(summary),
        _g(summary["departure_iteration"], "d"),
        f"{_px(summary['feature_error_px']['final'])} / "
        f"{_g(summary['final_translation_error_mm'])}",
        agree,
    ]


def format_row(scn, res: dict) -> str:
    """One table row: the scenario, its prediction, then the cells of each mode run."""
    first = next(iter(res.values()))
    p = first["prediction"]
    suff = p["sufficient"]
    pred = f"{'stable' if p['stable'] else 'UNSTABLE'} ({p['max_real']:+.4f}; "
    pred += f"{suff['margin']:.2f})" if suff else "n/a: K̂ ≠ K)"
    cells = [f"`{scn.name}`", first["options"]["depth"], pred]
    for summary in res.values():
        cells += format_cells(summary)
    return "| " + " | ".join(cells) + " |"


def main(argv=None) -> int:
    ap = argument_parser(__doc__.splitlines()[0])  # the options of every scenario script
    ap.set_defaults(out=Path("out/all"))
    ap.add_argument(
        "--ideal-only",
        action="store_true",
        help="only the ideal-projection runs (same as --ideal-features)",
    )
    ap.add_argument("--readme", action="store_true", help="write the table into README.md")
    args = ap.parse_args(argv)
    args.ideal_only = args.ideal_only or args.ideal_features
    overrides = ("steps", "noise", "constant_depth", "depth_scale", "depth_error", "gain")
    overrides += ("interaction", "intrinsics")
    changed = [k for k in overrides if getattr(args, k) is not None]
    changed += ["seed"] if args.seed else []
    if args.readme and changed:
        ap.error(f"--readme writes the table of the scenarios as they are; drop {changed}")
    modes = [("ideal", True)] + ([] if args.ideal_only else [("rendered", False)])
    try:
        base = options_from_args(args)
        cases = [apply_overrides(load_case(name), args) for name in ROBOT_CASES]
    except IBVSError as exc:
        ap.error(str(exc))
    handle_termination()
    rows = []
    for scn in progress(cases, desc="robot cases", unit="case"):
        res = {}
        for mode, ideal in modes:
            opts = replace(base, out=args.out / mode, ideal_features=ideal, quiet=True)
            try:
                res[mode] = run(scn, opts).summary
            except IBVSError as exc:
                print(f"{ap.prog}: error: {type(exc).__name__}: {exc}", file=sys.stderr)
                return 2
            except KeyboardInterrupt:
                print(f"{ap.prog}: interrupted; outputs written to {args.out}", file=sys.stderr)
                return 130
        rows.append((scn, res))
    head = ["scenario", "assumed depths", "predicted (max Re eig Q; Σμ|δ|)"]
    for mode, _ in modes:
        head += [f"observed, {mode}", "left the goal @", "final ‖s−s*‖ px / ‖t‖ mm", "agrees"]
    lines = [
        "Every robot scenario (file `scenarios/cases/<scenario>.toml`), prediction before the "
        "run vs what the simulated Panda did "
        f"(`uv run scenarios/run_all.py{' --ideal-only' if args.ideal_only else ''}`; "
        "outcome @ iteration; 'left the goal' = first iteration with ‖t‖ > 10 × its initial "
        "value; 20 ms control period):",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for scn, res in rows:
        lines.append(format_row(scn, res))
    text = "\n".join(lines)
    print()
    print(text)
    if args.readme:
        write_block("robot", "scenarios/run_all.py", text)
    return 0
