"""P(converged) against the fault rate, for DESIRED, CURRENT and MEAN (docs/reliability.md).

A scenario sweep on the free-flying camera (the paper's stable case, exact depths, so that the
faults are the only thing wrong): every fault of :class:`controllers.sensors.FaultConfig` at
a few per-frame rates, each cell ``--seeds`` runs (seeds 0..N−1, the fault draws only). The
table gives P(converged) and the other outcomes that occurred, as counted.

Usage: uv run scenarios/experiment.py fault_sweep [--seeds 10] [--steps 600] [--readme]
"""

from __future__ import annotations

import dataclasses
import sys
from collections import Counter

from controllers.ibvs import InteractionChoice
from controllers.sensors import FaultConfig
from scenarios.core.cli import OneLineParser, positive_int
from scenarios.core.paths import DOCS
from scenarios.core.readme_blocks import write_block
from scenarios.core.runner import RunOptions, run
from scenarios.core.scenario_file import load_case

PAGE = DOCS / "reliability.md"
CASE = "free_paper_stable"
RATES = (0.0, 0.01, 0.05, 0.2, 0.5)
#: fault → the FaultConfig at a rate (latency has no rate: one frame, on or off)
FAULTS = {
    "dropped frames": lambda r: FaultConfig(drop_rate=r),
    "occlusion (3 frames)": lambda r: FaultConfig(occlusion_rate=r, occlusion_frames=3),
    "outliers (3 px)": lambda r: FaultConfig(outlier_rate=r, outlier_px=3.0),
    "outliers (10 px)": lambda r: FaultConfig(outlier_rate=r, outlier_px=10.0),
}


def cell(base, choice, faults, seeds: int, steps: int) -> Counter:
    scn = dataclasses.replace(base, choice=choice, faults=faults, steps=steps, expected=None)
    return Counter(run(scn, RunOptions(seed=k)).outcome.value for k in range(seeds))


def fmt(c: Counter, n: int) -> str:
    others = ", ".join(f"{k} {v}" for k, v in sorted(c.items()) if k != "converged")
    return f"{c['converged'] / n:.2f}" + (f" ({others})" if others else "")


def table(seeds: int, steps: int, progress=None) -> str:
    base = load_case(CASE)
    choices = list(InteractionChoice)
    head = ["fault", "rate per frame"] + [f"P(conv.) {c.value.upper()}" for c in choices]
    rows = []
    plan = [(f, r) for f in FAULTS for r in RATES if r > 0 or f == next(iter(FAULTS))]
    plan.insert(1, ("latency (1 frame)", None))
    for name, rate in plan:
        faults = FaultConfig(latency_frames=1) if rate is None else FAULTS[name](rate)
        label = "none" if rate == 0.0 else name
        cells = [fmt(cell(base, c, faults, seeds, steps), seeds) for c in choices]
        rows.append([label, "—" if rate is None or rate == 0.0 else f"{rate:g}", *cells])
        if progress:
            progress(label, rate)
    lines = [
        f"P(converged) over {seeds} seeds per cell "
        f"(`uv run scenarios/experiment.py fault_sweep --seeds "
        f"{seeds} --steps {steps}`): free camera, the paper's stable case (`{CASE}`), exact "
        "depths, λ = 5 s⁻¹, Δt = 0.04 s; the other outcomes that occurred in brackets (counts).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
        *("| " + " | ".join(r) + " |" for r in rows),
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=positive_int, default=10, help="runs per cell")
    ap.add_argument("--steps", type=positive_int, default=600, help="iteration cap per run")
    ap.add_argument(
        "--readme", action="store_true", help="write the table into docs/reliability.md"
    )
    args = ap.parse_args(argv)
    try:
        text = table(args.seeds, args.steps, lambda f, r: print(f"  {f} {r}", file=sys.stderr))
    except KeyboardInterrupt:
        print(f"{ap.prog}: interrupted; nothing written", file=sys.stderr)
        return 130
    print(text)
    if args.readme:
        write_block("fault-sweep", "scenarios/experiment.py fault_sweep", text, readme=PAGE)
    return 0
