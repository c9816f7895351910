"""How often do the paper's Fig. 1 statements hold over random reasonable layouts?

Setting of scenarios/paper_figure.py fig1 (500×500 image, K500, true n = n(0, π/6), d = 1 m).
A *reasonable* nested layout (drawn by ``sample_layout`` from ``np.random.default_rng(seed)``,
rejection sampling):

* points 1–3: uniform in [20, 480]² px (≥ 20 px from the border), ≥ 30 px apart, every angle
  of the triangle ≥ 15° (no near-collinear triangle: L̂ would be almost rank deficient);
* point 4: uniform inside the triangle 1-2-3 (barycentric), ≥ 30 px from the others;
* points 5–8: uniform in the image, ≥ 30 px from every earlier point;
* points 9–16: "well spread": one each in 8 distinct cells, chosen at random among the cells
  of a 4×4 grid of 125-px cells not yet occupied by points 1–8 (uniform in the cell, ≥ 20 px
  from the border, ≥ 30 px from every earlier point), and the 16 points must occupy ≥ 12
  of the 16 cells.

Statements, thresholds fixed in fig1_planar_maps before the search was run: (1) the 4th
(interior) point changes < CHANGE_SLIGHT = 10 % of the cells; (2) stable(8) < stable(4);
(3) n̂ = (0, 0, 1) unstable with 8 points (evaluated exactly at θ̂ = φ̂ = 0); (4) stable(16)
> stable(8) and unstable(16) ≥ RED_IMPORTANT = 5 % of the cells. Maps of the search at
``--step`` = 2° (91×91); each statement's first example layout (and the first one where all
hold, if any) is redrawn at 0.5°.

    uv run scenarios/paper_figure.py layout_search --out out/fig1_search
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

from controllers.errors import InvalidInputError
from scenarios.core.cli import OneLineParser, nonnegative_int, out_dir, positive_float, positive_int
from scenarios.core.jsonio import write_json
from scenarios.core.progress import progress
from scenarios.paper import fig1_planar_maps as f1

BORDER, MIN_SEP, MIN_ANGLE_DEG = 20.0, 30.0, 15.0
CELL, MIN_CELLS = 125.0, 12
STATEMENTS = (
    "interior_point_changes_little",
    "eight_points_shrink_stable",
    "fronto_parallel_unstable_8",
    "sixteen_points_enlarge_but_red_remains",
)
N_SAMPLES, SEED = 1000, 0


def _far(p: np.ndarray, pts: list[np.ndarray]) -> bool:
    return all(np.hypot(*(p - q)) >= MIN_SEP for q in pts)


def _min_angle_deg(a, b, c) -> float:
    angs = []
    for p, q, r in ((a, b, c), (b, c, a), (c, a, b)):
        u, v = q - p, r - p
        cosang = np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v))
        angs.append(math.degrees(math.acos(np.clip(cosang, -1.0, 1.0))))
    return min(angs)


def _cell(p: np.ndarray) -> tuple[int, int]:
    return int(min(p[0] // CELL, 3)), int(min(p[1] // CELL, 3))


def sample_layout(rng: np.random.Generator, max_tries: int = 10_000) -> np.ndarray:
    """One reasonable nested 16-point layout (pixels, (16, 2)); see the module docstring."""
    lo, hi = BORDER, 500.0 - BORDER
    for _ in range(max_tries):
        tri = rng.uniform(lo, hi, (3, 2))
        if not (_far(tri[1], [tri[0]]) and _far(tri[2], [tri[0], tri[1]])):
            continue
        if _min_angle_deg(*tri) < MIN_ANGLE_DEG:
            continue
        pts = list(tri)
        for _ in range(200):
            w = rng.dirichlet(np.ones(3))
            p4 = w @ tri
            if _far(p4, pts):
                pts.append(p4)
                break
        if len(pts) < 4:
            continue
        while len(pts) < 8:
            p = rng.uniform(lo, hi, 2)
            if _far(p, pts):
                pts.append(p)
        used = {_cell(p) for p in pts}
        free = [c for c in itertools.product(range(4), range(4)) if c not in used]
        if len(free) < 8:
            continue
        chosen = rng.permutation(len(free))[:8]
        ok = True
        for ci in chosen:
            cx, cy = free[ci]
            for _ in range(200):
                p = np.array(
                    [
                        rng.uniform(max(lo, cx * CELL), min(hi, (cx + 1) * CELL)),
                        rng.uniform(max(lo, cy * CELL), min(hi, (cy + 1) * CELL)),
                    ]
                )
                if _far(p, pts):
                    pts.append(p)
                    break
            else:
                ok = False
                break
        if ok and len({_cell(p) for p in pts}) >= MIN_CELLS:
            return np.round(np.array(pts), 1)
    raise InvalidInputError("no reasonable layout found: constraints too tight")


def evaluate(points: np.ndarray, step_deg: float) -> dict:
    """Fractions and the four statements for one nested layout."""
    maps = f1.maps_for(points, step_deg)
    c = f1.claims(maps, f1.fronto_parallel_verdict(points[:8]))
    return {"claims": c, "fractions": {k: f1.map_fractions(g) for k, g in maps.items()}}


def run_all(n_samples: int = N_SAMPLES, seed: int = SEED, step_deg: float = 2.0) -> dict:
    rng = np.random.default_rng(seed)
    layouts, holds, changed, red16 = [], [], [], []
    for _ in progress(range(n_samples), desc="Fig. 1 layout search", unit="layout"):
        pts = sample_layout(rng)
        ev = evaluate(pts, step_deg)
        layouts.append(pts)
        holds.append([ev["claims"][s]["holds"] for s in STATEMENTS])
        changed.append(ev["claims"]["interior_point_changes_little"]["cells_changed_fraction"])
        red16.append(ev["fractions"]["g_16"]["unstable"])
    H = np.array(holds)
    every = H.all(axis=1)
    out = {
        "n_samples": n_samples,
        "seed": seed,
        "search_step_deg": step_deg,
        "thresholds": {"change_slight": f1.CHANGE_SLIGHT, "red_important": f1.RED_IMPORTANT},
        "fraction_holds": {s: float(H[:, i].mean()) for i, s in enumerate(STATEMENTS)},
        "fraction_all_hold": float(every.mean()),
        "changed_fraction_percentiles": dict(
            zip(("p10", "p50", "p90"), np.percentile(changed, [10, 50, 90]).tolist())
        ),
        "unstable16_percentiles": dict(
            zip(("p10", "p50", "p90"), np.percentile(red16, [10, 50, 90]).tolist())
        ),
        "examples": {},
    }
    for i, s in enumerate(STATEMENTS):
        idx = np.flatnonzero(H[:, i])
        out["examples"][s] = None if idx.size == 0 else int(idx[0])
    idx = np.flatnonzero(every)
    out["examples"]["all"] = None if idx.size == 0 else int(idx[0])
    out["_layouts"] = layouts
    return out


def plot_examples(res: dict, layouts: list, out: Path) -> list[Path]:
    """One figure per statement (``example_<statement>.png``, ``example_all.png``): the first
    sampled layout where it holds, its maps at 0.5°; records them in ``res["example_layouts"]``."""
    res["example_layouts"] = {}
    paths = []
    for key, i in res["examples"].items():
        if i is None:
            continue
        full = f1.run_all(0.5, layouts[i])
        maps = full.pop("_maps")
        title = (
            f"sample {i} (seed {res['seed']}): first layout where '{key}' holds (search at "
            f"{res['search_step_deg']:g}°, map at 0.5°)"
        )
        paths.append(f1.plot_maps(layouts[i], maps, full, out / f"example_{key}.png", title))
        res["example_layouts"][key] = {
            "sample": i,
            "points": layouts[i],
            "claims_at_0.5deg": full["claims"],
        }
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=out_dir, default=Path("out/fig1_search"))
    ap.add_argument("--samples", type=positive_int, default=N_SAMPLES)
    ap.add_argument("--seed", type=nonnegative_int, default=SEED)
    ap.add_argument("--step", type=positive_float, default=2.0, help="search grid step (degrees)")
    args = ap.parse_args(argv)
    res = run_all(args.samples, args.seed, args.step)
    layouts = res.pop("_layouts")
    plot_examples(res, layouts, args.out)
    write_json(args.out / "fig1_layout_search.json", res)
    print(f"{res['n_samples']} layouts (seed {res['seed']}, {res['search_step_deg']:g}° grid):")
    for s, f in res["fraction_holds"].items():
        ex = res["examples"][s]
        print(f"  {s}: holds in {100 * f:.1f} % (first example: sample {ex})")
    print(f"  all four: {100 * res['fraction_all_hold']:.1f} % (first: {res['examples']['all']})")
    print("  changed-cell fraction 3→4 points:", res["changed_fraction_percentiles"])
    print("  unstable fraction, 16 points:", res["unstable16_percentiles"])
    return 0
