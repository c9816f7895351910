"""The rescue table of docs/estimation.md: every certify-then-servo file on the Panda with
rendered features through the one runner, judged at its twin's criteria (the rendered
tolerances are c × the detection floor measured at the goal, :mod:`scenarios.core.noise_floor`),
and the offline rescue servoed with the exact depths from the same start (what the exploration's
round trip leaves for the final servo).
"""

from __future__ import annotations

import math

import numpy as np

RESCUES = ("rescue_offline", "rescue_online", "rescue_planar", "rescue_refused")


def rescue_table() -> list[dict]:
    """The rescue files with rendered features, and the offline one servoed with the exact
    depths from the same start."""
    from controllers.depth import ExactDepth
    from scenarios.core.runner import RunOptions, run
    from scenarios.core.scenario_file import load_case

    rows = []
    for name, exact in [(n, False) for n in RESCUES] + [("rescue_offline", True)]:
        r = run(load_case(name), RunOptions(), servo_depth=ExactDepth() if exact else None)
        c = r.exploration.final
        crit = r.result.setup.rule.criteria
        floor = r.summary["options"]["noise_floor"]
        row = {
            "name": name + (" (servo with exact z)" if exact else ""),
            "guess_max_real": r.guess.max_real,
            "certified": r.exploration.certified,
            "baseline_mm": 1e3 * c.baseline_m,
            "worst_bound": c.certificate.worst_bound,
            "margin": c.certificate.margin,
            "sigma_px": c.sigma_px,
            "floor": None
            if floor is None
            else (floor["feature_px"], floor["translation_mm"], floor["rotation_deg"]),
            "tolerance": (
                crit.feature_tol_px,
                1e3 * crit.translation_tol,
                math.degrees(crit.rotation_tol),
            ),
            "outcome": r.outcome.value,
            "tail_mm": float("nan"),
            "tail_deg": float("nan"),
        }
        if r.iterations > 50:
            tr = r.result.trace
            row["tail_mm"] = 1e3 * float(np.linalg.norm(tr.translation_error[-50:], axis=1).max())
            row["tail_deg"] = float(
                np.degrees(np.linalg.norm(tr.rotation_error[-50:], axis=1).max())
            )
        rows.append(row)
    return rows


def _triple(v) -> str:
    return "—" if v is None else f"{v[0]:.3g}, {v[1]:.3g}, {v[2]:.3g}"


def rescue_lines(rows: list[dict]) -> list[str]:
    from scenarios.core.noise_floor import FLOOR_FACTOR

    lines = [
        "Certify-then-servo on the Panda with rendered features (`uv run "
        "scenarios/run.py scenarios/cases/rescue_*.toml`, seed 0), each judged at its twin's "
        f"criteria: tolerance = max(the file's, {FLOOR_FACTOR:g} × the detection floor measured "
        "at the goal):",
        "",
        "| scenario | guess: max Re eig Q | certified | motion (mm) | worst bound | "
        "certified margin | σ̂ (px) | floor (px, mm, °) | tolerance (px, mm, °) | outcome | "
        "pose error, last 50 steps (mm, °) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        sig = "—" if not np.isfinite(r["sigma_px"]) else f"{r['sigma_px']:.3f}"
        tail = "—" if not np.isfinite(r["tail_mm"]) else f"{r['tail_mm']:.2f}, {r['tail_deg']:.3f}"
        lines.append(
            f"| {r['name']} | {r['guess_max_real']:+.4f} | {'yes' if r['certified'] else 'no'} "
            f"| {r['baseline_mm']:.0f} | {min(r['worst_bound'], 9.99):.4f} | "
            f"{r['margin']:.4f} | {sig} | {_triple(r['floor'])} | {_triple(r['tolerance'])} | "
            f"{r['outcome']} | {tail} |"
        )
    return lines
