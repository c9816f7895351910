"""Fig. 2 of the paper: the sufficient region Σ_{i≠j} μ_i|δ_i| < 1 (eq. 11) vs the exact one.

Known intrinsics, a non-planar target (section IV-B). With ψ_i = γ_i/γ_j and δ_i = ψ_i − 1,
F = −I − Σ_{i≠j} δ_i P_i with P_i = Â_i^\\Â_i (section III-A.2), Σ_i P_i = I, μ_i = ‖P_i‖₂.
The exact region {δ : every eigenvalue of F has a negative real part} is found by gridding
δ with the Routh–Hurwitz test (controllers.maps.delta_region_exact, 2-D; the equivalent
linear-in-δ form delta_region_linear for the 3-D volume, checked against it on a sub-grid).
Both exclude δ_i ≤ −1 (ψ_i ≤ 0: a negative depth ratio). Exact areas/volumes are cell
counts on a grid over a box |δ_i| ≤ R/μ_i, R doubled from 2 (up to R_MAX) until the exact
region no longer touches the box (else it is flagged unbounded and the ratio is a lower
bound); the polytope's measure is counted on a fine grid of its own box.

Image 500×500 px, K = [[500, 0, 250], [0, 500, 250], [0, 0, 1]] (as Fig. 1). Layouts:

* ``hand``: Fig. 1's points 1–3 (pixels (120, 100), (380, 150), (220, 260)), all at the
  estimated depth Ẑ = 1 m (the plane through them is fronto-parallel); 4 points: + Fig. 1's
  point 4 (240, 170) at Ẑ₄ = 0.8 m, i.e. 0.2 m off that plane.
* ``search``: a seeded search (``search_layouts``) for a layout whose μ's match the paper.

The paper's values (μ1 = 0.1861, μ2 = 0.2188; + μ3 = 0.2235) cannot be μ's in the sense of
eq. (11) for ANY layout and depths: P_j has rank ≤ 2 (Â_j is 2×3), so some unit v has
P_j v = 0 and Σ_{i≠j} P_i v = (I − P_j) v = v, hence Σ_{i≠j} μ_i ≥ ‖I − P_j‖₂ ≥ 1, whereas
0.1861 + 0.2188 = 0.405 and 0.1861 + 0.2188 + 0.2235 = 0.628. (So also δ < 1/Σμ_i ≤ 1 in
eq. 12 always.) The script checks this bound on random layouts and then searches for the
reciprocals 1/μ (5.3735, 4.5704, 4.4743: the half-axes of the polygon), which are
reachable. Also, the paper's μ1, μ2 are unchanged by the 4th point; adding a point changes
L̂⁺ and so every μ_i, which the joint search tries to honour (reported).

The figures (fig2_three_points.png, fig2_four_points.png) are drawn by
scenarios/paper/fig2_plots.py from :func:`run_all`'s result.

    uv run scenarios/paper_figure.py fig2 --out out/fig2
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.camera import pixels_to_normalized
from controllers.errors import InvalidInputError
from controllers.maps import delta_region_exact, delta_region_linear, sufficient_blocks
from scenarios.core.cli import OneLineParser, nonnegative_int, out_dir
from scenarios.core.jsonio import write_json
from scenarios.paper.common import K500  # the same image and intrinsics as Fig. 1
from scenarios.paper.fig2_plots import plot_regions

PAPER_MU_3 = (0.1861, 0.2188)
PAPER_MU_4 = (0.1861, 0.2188, 0.2235)
HAND_PIXELS = np.array([[120.0, 100.0], [380.0, 150.0], [220.0, 260.0], [240.0, 170.0]])
HAND_ZHAT = np.array([1.0, 1.0, 1.0, 0.8])
#: search box: pixels in [BORDER, 500 − BORDER], ≥ MIN_SEP apart; log Ẑ ratios within ±LOG_Z
BORDER, MIN_SEP, LOG_Z = 20.0, 30.0, 0.7
SEED = 2
#: largest box half-size factor R (|δ_i| ≤ R/μ_i) tried before calling a region unbounded
R_MAX = 32.0


@dataclass(frozen=True)
class Layout:
    """Desired pixels (n, 2) and estimated depths Ẑ (n,) of one Fig. 2 layout."""

    name: str
    pixels: np.ndarray
    z_hat: np.ndarray

    @property
    def s(self) -> np.ndarray:
        return pixels_to_normalized(self.pixels, K500)

    def mu(self) -> tuple[np.ndarray, int]:
        """μ_i = ‖Â_i^\\Â_i‖₂ (eq. 11) and j = argmax μ (the paper's best reference point)."""
        mu = np.linalg.norm(sufficient_blocks(self.s, self.z_hat), ord=2, axis=(1, 2))
        return mu, int(np.argmax(mu))


def mu_others(layout: Layout) -> np.ndarray:
    """μ_i, i ≠ j, in point order."""
    mu, j = layout.mu()
    return np.delete(mu, j)


def bound_check(n_samples: int = 4000, seed: int = 0) -> dict:
    """min over random layouts (3 and 4 points, pixels uniform in the image, Ẑ log-uniform in
    [0.25, 4] m) of Σ_{i≠j} μ_i: ≥ 1 by the rank argument of the module docstring."""
    rng = np.random.default_rng(seed)
    out = {}
    for n in (3, 4):
        sums = []
        for _ in range(n_samples):
            lay = Layout(
                "r", rng.uniform(BORDER, 500 - BORDER, (n, 2)), np.exp(rng.uniform(-1.4, 1.4, n))
            )
            try:
                sums.append(float(mu_others(lay).sum()))
            except InvalidInputError:
                continue
        out[f"n{n}"] = {"samples": len(sums), "min_sum_mu_others": min(sums)}
    out["paper_sum_3"] = float(sum(PAPER_MU_3))
    out["paper_sum_4"] = float(sum(PAPER_MU_4))
    return out


def _mismatch(mu_o: np.ndarray, target: np.ndarray) -> float:
    """Σ |log(μ/target)| after sorting both (which point is '1' is a labelling choice)."""
    return float(np.abs(np.log(np.sort(mu_o) / np.sort(target))).sum())


def _feasible_penalty(p: np.ndarray) -> float:
    d = np.linalg.norm(p[:, None] - p[None], axis=-1) + 1e6 * np.eye(len(p))
    return max(0.0, MIN_SEP - float(d.min())) / 10.0


def search_layouts(seed: int = SEED, restarts: int = 12, iters: int = 800) -> dict:
    """Seeded search (random restarts + Gaussian hill climbing with a halving step) for
    (i) 3 points, uniform Ẑ = 1 m, with μ_{i≠j} = 1/PAPER_MU_3, then (ii) the same 3 points
    (held close: their 3-point μ stay in the cost) plus a 4th at a free depth with
    μ_{i≠j} = 1/PAPER_MU_4. Pixels within [20, 480], ≥ 30 px apart. Returns both layouts and
    their residual mismatch (0 = exact)."""
    rng = np.random.default_rng(seed)
    t3 = 1.0 / np.asarray(PAPER_MU_3)
    t4 = 1.0 / np.asarray(PAPER_MU_4)
    lo, hi = BORDER, 500.0 - BORDER

    def cost3(x):
        p = x.reshape(3, 2)
        try:
            return _mismatch(mu_others(Layout("s", p, np.ones(3))), t3) + _feasible_penalty(p)
        except InvalidInputError:
            return np.inf

    def cost4(x):
        p = x[:8].reshape(4, 2)
        zh = np.r_[1.0, 1.0, 1.0, np.exp(x[8])]
        try:
            c4 = _mismatch(mu_others(Layout("s", p, zh)), t4)
            c3 = _mismatch(mu_others(Layout("s", p[:3], np.ones(3))), t3)
        except InvalidInputError:
            return np.inf
        return c3 + c4 + _feasible_penalty(p)

    def climb(cost, x, step, clip):
        c = cost(x)
        for it in range(iters):
            y = clip(x + rng.normal(0.0, 1.0, x.shape) * step)
            cy = cost(y)
            if cy < c:
                x, c = y, cy
            if it % (iters // 5) == iters // 5 - 1:
                step = step / 2.0
        return x, c

    clip3 = lambda x: np.clip(x, lo, hi)  # noqa: E731
    best3 = (np.inf, None)
    for _ in range(restarts):
        x, c = climb(cost3, rng.uniform(lo, hi, 6), np.full(6, 40.0), clip3)
        if c < best3[0]:
            best3 = (c, x)

    def clip4(x):
        return np.r_[np.clip(x[:8], lo, hi), np.clip(x[8], -LOG_Z, LOG_Z)]

    best4 = (np.inf, None)
    for r in range(restarts):
        start = np.r_[best3[1] if r % 2 == 0 else rng.uniform(lo, hi, 6), rng.uniform(lo, hi, 2)]
        x, c = climb(
            cost4, np.r_[start, rng.uniform(-LOG_Z, LOG_Z)], np.r_[np.full(8, 20.0), 0.2], clip4
        )
        if c < best4[0]:
            best4 = (c, x)
    p3 = best3[1].reshape(3, 2)
    x4 = best4[1]
    return {
        "seed": seed,
        "restarts": restarts,
        "iterations": iters,
        "layout3": Layout("search", p3, np.ones(3)),
        "mismatch3": best3[0],
        "layout4": Layout("search", x4[:8].reshape(4, 2), np.r_[1.0, 1.0, 1.0, np.exp(x4[8])]),
        "mismatch4": best4[0],
    }


def sufficient_measure(mu_o: np.ndarray, res: int = 401) -> float:
    """Area (m = 2) or volume (m = 3) of {Σ μ_i|δ_i| < 1, δ_i > −1} (eq. 11 restricted to
    ψ_i > 0), counted on a res^m grid over the polytope's own box |δ_i| ≤ 1/μ_i (fine where
    the box of the exact region would be coarse). Without the clip it is 2^m/(m! Π μ_i)."""
    axes = [np.linspace(-1.0 / u, 1.0 / u, res) for u in mu_o]
    D = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    inside = (np.abs(D) @ mu_o < 1.0) & np.all(D > -1.0, axis=-1)
    cell = float(np.prod([a[1] - a[0] for a in axes]))
    return float(inside.sum() * cell)


def _box(layout: Layout, mu_o: np.ndarray, j: int, m: int, res: int) -> tuple[float, bool]:
    """(R, bounded): the smallest R in 2, 4, …, R_MAX with the exact region off the border of
    the box |δ_i| ≤ R/μ_i (coarse check); bounded False if it still touches it at R_MAX (the
    exact region is then unbounded or larger than the box: its area is a lower bound)."""
    R = 2.0
    while True:
        axes = [np.linspace(-R / u, R / u, res) for u in mu_o]
        D = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
        ex = delta_region_linear(layout.s, layout.z_hat, j, D)
        border = np.zeros_like(ex)
        for ax in range(m):
            idx = [slice(None)] * m
            idx[ax] = [0, -1]
            border[tuple(idx)] = True
        touches = bool((ex & border).any())
        if not touches or R >= R_MAX:
            return R, not touches
        R *= 2.0


def region_2d(layout: Layout, res: int = 301) -> dict:
    """3 points: exact (delta_region_exact) and sufficient regions on a res×res δ-grid."""
    mu, j = layout.mu()
    mu_o = np.delete(mu, j)
    R, bounded = _box(layout, mu_o, j, 2, 61)
    g1 = np.linspace(-R / mu_o[0], R / mu_o[0], res)
    g2 = np.linspace(-R / mu_o[1], R / mu_o[1], res)
    D = np.stack(np.meshgrid(g1, g2, indexing="ij"), axis=-1)
    exact = delta_region_exact(layout.s, layout.z_hat, j, D)
    lin = delta_region_linear(layout.s, layout.z_hat, j, D)
    suff = np.abs(D) @ mu_o < 1.0
    cell = (g1[1] - g1[0]) * (g2[1] - g2[0])
    a_ex, a_suf = float(exact.sum() * cell), sufficient_measure(mu_o, 801)
    return {
        "mu": mu,
        "j": j,
        "mu_others": mu_o,
        "box_R": R,
        "bounded": bounded,
        "grid": (g1, g2),
        "exact": exact,
        "sufficient": suff,
        "sufficient_inside_exact": bool(not (suff & ~exact).any()),
        "linear_agrees": bool((lin == exact).all()),
        "area_exact": a_ex,
        "area_sufficient": a_suf,
        "area_sufficient_formula": float(2.0 / np.prod(mu_o)),
        "area_ratio": a_ex / a_suf,
    }


def region_3d(layout: Layout, res: int = 121, n_slices: int = 3, res2: int = 201) -> dict:
    """4 points: exact/sufficient volumes on a res³ δ-grid (delta_region_linear, checked
    against delta_region_exact on every 10th cell) and res2² slices (delta_region_exact) at
    δ₃ = c/μ₃, c ∈ {−0.5, 0, 0.5} (the polytope's slice is Σ_{1,2} μ|δ| < 1 − μ₃|δ₃|)."""
    mu, j = layout.mu()
    mu_o = np.delete(mu, j)
    R, bounded = _box(layout, mu_o, j, 3, 25)
    axes = [np.linspace(-R / u, R / u, res) for u in mu_o]
    D = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    exact = delta_region_linear(layout.s, layout.z_hat, j, D)
    sub = D[::10, ::10, ::10]
    agree = bool(
        (delta_region_exact(layout.s, layout.z_hat, j, sub) == exact[::10, ::10, ::10]).all()
    )
    suff = np.abs(D) @ mu_o < 1.0
    cell = float(np.prod([a[1] - a[0] for a in axes]))
    g1 = np.linspace(axes[0][0], axes[0][-1], res2)
    g2 = np.linspace(axes[1][0], axes[1][-1], res2)
    G = np.stack(np.meshgrid(g1, g2, indexing="ij"), axis=-1)
    slices = []
    for c in np.linspace(-0.5, 0.5, n_slices):
        d3 = c / mu_o[2]
        D2 = np.concatenate([G, np.full((*G.shape[:2], 1), d3)], axis=-1)
        slices.append(
            {
                "delta3": float(d3),
                "exact": delta_region_exact(layout.s, layout.z_hat, j, D2),
                "sufficient": np.abs(D2) @ mu_o < 1.0,
            }
        )
    v_ex, v_suf = float(exact.sum() * cell), sufficient_measure(mu_o, 161)
    return {
        "mu": mu,
        "j": j,
        "mu_others": mu_o,
        "box_R": R,
        "bounded": bounded,
        "grid": (g1, g2),
        "slices": slices,
        "sufficient_inside_exact": bool(not (suff & ~exact).any()),
        "exact_agrees_on_subgrid": agree,
        "volume_exact": v_ex,
        "volume_sufficient": v_suf,
        "volume_sufficient_formula": float(8.0 / (6.0 * np.prod(mu_o))),
        "volume_ratio": v_ex / v_suf,
    }


def run_all(res2: int = 301, res3: int = 121, seed: int = SEED) -> dict:
    hand3 = Layout("hand", HAND_PIXELS[:3], HAND_ZHAT[:3])
    hand4 = Layout("hand", HAND_PIXELS, HAND_ZHAT)
    srch = search_layouts(seed)
    out = {
        "K": K500,
        "paper_mu_3": PAPER_MU_3,
        "paper_mu_4": PAPER_MU_4,
        "bound": bound_check(),
        "search": {
            "seed": srch["seed"],
            "restarts": srch["restarts"],
            "iterations": srch["iterations"],
            "target_3": 1.0 / np.asarray(PAPER_MU_3),
            "target_4": 1.0 / np.asarray(PAPER_MU_4),
            "mismatch3": srch["mismatch3"],
            "mismatch4": srch["mismatch4"],
        },
        "layouts": {},
    }
    regions = {}
    for key, lay, fn in (
        ("hand_3", hand3, region_2d),
        ("search_3", srch["layout3"], region_2d),
        ("hand_4", hand4, region_3d),
        ("search_4", srch["layout4"], region_3d),
    ):
        r = fn(lay) if fn is region_2d else fn(lay, res3)
        regions[key] = r
        keep = {k: v for k, v in r.items() if k not in ("grid", "exact", "sufficient", "slices")}
        keep["reciprocal_mu_others"] = 1.0 / r["mu_others"]
        out["layouts"][key] = {"pixels": lay.pixels, "z_hat": lay.z_hat, **keep}
    s4 = srch["layout4"]
    out["search"]["mu3_of_first3_in_layout4"] = mu_others(Layout("x", s4.pixels[:3], np.ones(3)))
    out["_regions"] = regions
    out["_layouts"] = {
        "hand_3": hand3,
        "search_3": srch["layout3"],
        "hand_4": hand4,
        "search_4": s4,
    }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=out_dir, default=Path("out/fig2"))
    ap.add_argument("--seed", type=nonnegative_int, default=SEED)
    args = ap.parse_args(argv)
    res = run_all(seed=args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    plot_regions(res, args.out)
    res.pop("_regions")
    res.pop("_layouts")
    write_json(args.out / "fig2_sufficient_regions.json", res)
    b = res["bound"]
    print(
        f"rank bound: min Σ_(i≠j) μ_i over {b['n3']['samples']} random 3-point layouts "
        f"{b['n3']['min_sum_mu_others']:.3f}, 4-point {b['n4']['min_sum_mu_others']:.3f} "
        f"(≥ 1 always); paper's sums {b['paper_sum_3']:.4f}, {b['paper_sum_4']:.4f} < 1"
    )
    for key, r in res["layouts"].items():
        ratio = r.get("area_ratio", r.get("volume_ratio"))
        print(
            f"{key}: μ = {np.round(r['mu'], 4).tolist()}, j = {r['j'] + 1}, 1/μ_(i≠j) = "
            f"{np.round(r['reciprocal_mu_others'], 4).tolist()}, exact/sufficient = {ratio:.3f}"
            f" (box R = {r['box_R']:g}, "
            f"{'bounded' if r['bounded'] else 'NOT bounded: a lower bound'})"
            f", sufficient ⊂ exact: {r['sufficient_inside_exact']}"
        )
    s = res["search"]
    print(f"search mismatch: 3 points {s['mismatch3']:.2e}, 4 points {s['mismatch4']:.2e}")
    return 0
