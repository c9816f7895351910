"""The measured tables of issue 10: the margin interval, the estimation error, the bound
coverage, the motion needed to certify, and the peer's depth estimator beside ours.

All runs are pure numpy on the free camera (exact known poses, Gaussian pixel noise σ on the
measured points, seeded), except the peer, which runs in its isolated environment
(scenarios/bench/peers/mvtb.py). One command:

    uv run scenarios/experiment.py estimation [--layouts N] [--trials N] [--seeds N] [--no-peer]
        [--no-robot] [--readme]

``--readme`` writes the headline block "estimation" into README.md and the long tables into
docs/estimation.md (block "estimation-tables").
"""

from __future__ import annotations

import sys
import time

import numpy as np

from controllers.depth import DepthInput
from controllers.errors import IBVSError
from controllers.estimation import (
    Exploration,
    InverseDepthFilter,
    certify,
    estimate_desired_depths,
)
from controllers.lie import invert, offset_pose, so3_log, transform_points
from controllers.margin import robustness_margin
from controllers.paper import load_paper_layout
from scenarios.core.cli import OneLineParser
from scenarios.core.paths import DOCS as DOCS_DIR
from scenarios.core.readme_blocks import write_block
from scenarios.experiments.rescue_table import rescue_lines, rescue_table

SCRIPT = "scenarios/experiment.py estimation"
DOCS = DOCS_DIR / "estimation.md"
SIGMAS = (0.0, 0.1, 0.5, 1.0)
BASELINES = (0.01, 0.02, 0.05, 0.1)
STEP_M = 0.001  # one view per mm of exploratory translation (50 mm/s at 20 ms)


# --- 1. the margin interval -----------------------------------------------------------------
def margin_table(layouts: int, seed: int = 0) -> dict:
    """robustness_margin on seeded random layouts of 4–16 points (ẑ uniform in 0.5–1.5 m)."""
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(layouts):
        n = int(rng.integers(4, 17))
        s = rng.uniform(-0.35, 0.35, (n, 2))
        z_hat = rng.uniform(0.5, 1.5, n)
        try:
            t0 = time.perf_counter()
            m = robustness_margin(s, z_hat)
            dt = time.perf_counter() - t0
        except IBVSError:
            continue  # a degenerate draw (rank-deficient L̂)
        rows.append((n, m.upper / m.lower, m.paper / m.lower, dt, m.witness_z is not None))
    a = np.array(rows, dtype=float)
    return {"rows": a, "layouts": len(rows), "drawn": layouts}


def _margin_lines(t: dict) -> list[str]:
    a = t["rows"]
    lines = [
        f"Margin interval on {t['layouts']} seeded random layouts of 4–16 points "
        f"(ẑ uniform 0.5–1.5 m; {t['drawn'] - t['layouts']} degenerate draws skipped):",
        "",
        "| points | layouts | upper/lower median | upper/lower max | paper/lower median "
        "| paper/lower max | witness found | ms per call (median) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for lo, hi in ((4, 6), (7, 10), (11, 13), (14, 16), (4, 16)):
        r = a[(a[:, 0] >= lo) & (a[:, 0] <= hi)]
        if not len(r):
            continue
        lines.append(
            f"| {lo}–{hi} | {len(r)} | {np.median(r[:, 1]):.4f} | {r[:, 1].max():.4f} | "
            f"{np.median(r[:, 2]):.3f} | {r[:, 2].max():.3f} | {r[:, 4].mean():.0%} | "
            f"{1e3 * np.median(r[:, 3]):.1f} |"
        )
    return lines


# --- the paper layout's exploration ---------------------------------------------------------
def views(X_star: np.ndarray, baseline: float, sigma_px: float, f: float, rng, T0=None):
    """Known poses along a straight +x translation from a start ~1 mm / ~1° from the desired
    pose (one view per mm, at least 3), and the noisy normalized points."""
    if T0 is None:
        T0 = offset_pose(np.eye(4), [-0.001, -0.001, -0.001], np.radians([0.48, 0.96, 1.44]))
    k = max(3, round(baseline / STEP_M) + 1)
    T = np.array(
        [T0 @ offset_pose(np.eye(4), [baseline * i / (k - 1), 0, 0], [0, 0, 0]) for i in range(k)]
    )
    P = np.einsum("kji,knj->kni", T[:, :3, :3], X_star[None] - T[:, None, :3, 3])
    m = P[..., :2] / P[..., 2:] + rng.normal(0.0, sigma_px / f, P[..., :2].shape)
    return T, m


def _paper():
    lay = load_paper_layout()
    case = lay.unstable
    return lay, case, case.points_camera(lay.s_star), lay.intrinsics.fx


def error_table(trials: int, seed: int = 1) -> dict:
    """Median over seeds of max_i |ẑ*_i/z*_i − 1| and of the worst bound, per (σ, baseline)."""
    lay, case, X, f = _paper()
    rng = np.random.default_rng(seed)
    out = {}
    for sigma in SIGMAS:
        for b in BASELINES:
            err, bnd = [], []
            for _ in range(trials if sigma > 0 else 1):
                T, m = views(X, b, sigma, f, rng)
                est = estimate_desired_depths(Exploration(T, m, lay.s_star, f))
                err.append(np.abs(est.z_hat / case.z - 1).max())
                bnd.append(est.bounds.max())
            out[(sigma, b)] = (float(np.median(err)), float(np.median(bnd)))
    return out


def coverage_table(trials: int, seed: int = 2) -> dict:
    """Fraction of trials whose bounds hold every true depth (σ > 0, baselines mixed)."""
    lay, case, X, f = _paper()
    rng = np.random.default_rng(seed)
    out = {}
    for sigma in SIGMAS[1:]:
        hits = points = 0
        for i in range(trials):
            T, m = views(X, BASELINES[i % len(BASELINES)], sigma, f, rng)
            est = estimate_desired_depths(Exploration(T, m, lay.s_star, f))
            inside = np.abs(est.z_hat / case.z - 1) <= est.bounds
            hits += bool(inside.all())
            points += int(inside.sum())
        out[sigma] = (hits / trials, points / (trials * len(case.z)), trials)
    return out


def motion_table(seeds: int, max_motion: float = 0.2, every: int = 5) -> dict:
    """The exploratory translation at which the certificate first holds (checked every 5 mm),
    per σ: median and max over seeds, and how many seeds never certified within max_motion."""
    lay, _, X, f = _paper()
    out = {}
    for sigma in SIGMAS:
        needed, refused = [], 0
        for sd in range(seeds if sigma > 0 else 1):
            rng = np.random.default_rng(100 + sd)
            T, m = views(X, max_motion, sigma, f, rng)
            found = None
            for k in range(every, len(T), every):
                try:
                    est = estimate_desired_depths(
                        Exploration(T[: k + 1], m[: k + 1], lay.s_star, f)
                    )
                except IBVSError:
                    continue
                if certify(lay.s_star, est.z_hat, est.bounds).holds:
                    found = k * STEP_M
                    break
            if found is None:
                refused += 1
            else:
                needed.append(found)
        out[sigma] = (needed, refused, seeds if sigma > 0 else 1)
    return out


# --- the peer's estimator beside ours ---------------------------------------------------------
def peer_table(steps: int = 60) -> dict:
    """machinevision-toolbox-python's IBVS(depthest=True) on the paper layout from a start 5 cm
    to the side; our on-line filter and our off-line triangulation on the SAME camera path
    (the peer's poses) and the same pixels (noise-free: the peer draws no noise)."""
    from scenarios.bench.peers.mvtb import run_mvtb

    lay, case, X, _ = _paper()
    K = lay.intrinsics
    T0 = offset_pose(np.eye(4), [0.05, 0.0, -0.02], np.radians([0.0, 0.0, 5.0]))
    w, h = lay.image[0], lay.image[1]
    req = {
        "points_world": X,
        "T_world_cam0": T0,
        "T_world_cam_star": np.eye(4),
        "fx": K.fx,
        "fy": K.fy,
        "cx": K.cx,
        "cy": K.cy,
        "width": w,
        "height": h,
        "gain": 0.05,
        "steps": steps,
        "depth": None,
        "depthest": True,
        "repeats": 1,
    }
    ans = run_mvtb(req)
    poses = np.array(ans["T_world_cam"])  # poses[k]: before step k
    pix = np.array(ans["pixels"])  # pixels[k] at poses[k]
    kmax = min(len(pix), len(poses) - 1)
    peer_err, ours_on, ours_off = [], [], []
    filt = InverseDepthFilter(float(np.median(case.z_hat)))
    state = filt.initial(lay.s_star, case.z)
    for k in range(kmax):
        P = transform_points(invert(poses[k]), X)
        z_true = P[:, 2]
        s = (pix[k] - [K.cx, K.cy]) / [K.fx, K.fy]
        if k > 0:
            R0 = poses[k - 1][:3, :3]
            tw = np.concatenate(
                [R0.T @ (poses[k][:3, 3] - poses[k - 1][:3, 3]), so3_log(R0.T @ poses[k][:3, :3])]
            )
        else:
            tw = np.zeros(6)
        state = filt.update(state, DepthInput(s, z_true, tw, 1.0, float(k)))
        ours_on.append(np.abs(state.z_hat / z_true - 1).max())
        zp, zt = ans["depth_estimates"][k], np.asarray(ans["depth_true"][k]).ravel()
        peer_err.append(np.nan if zp is None else np.abs(np.asarray(zp).ravel() / zt - 1).max())
        if k >= 2:
            m = (pix[: k + 1] - [K.cx, K.cy]) / [K.fx, K.fy]
            try:
                tri = estimate_desired_depths(Exploration(poses[: k + 1], m, lay.s_star, K.fx))
                ours_off.append(np.abs(tri.z_hat / case.z - 1).max())
            except IBVSError:
                ours_off.append(np.nan)
        else:
            ours_off.append(np.nan)
    return {
        "version": ans.get("version"),
        "peer": peer_err,
        "online": ours_on,
        "offline": ours_off,
        "steps": kmax,
    }


# --- text ---
def _f(x: float) -> str:
    return "—" if not np.isfinite(x) else f"{x:.2e}"


def error_lines(t: dict) -> list[str]:
    lines = [
        "Estimation error on the paper's layout (unstable case's true depths): median over "
        "seeds of max_i |ẑ*_i/z*_i − 1| (and of the worst bound), one view per mm:",
        "",
        "| σ (px) | " + " | ".join(f"{1e3 * b:.0f} mm" for b in BASELINES) + " |",
        "|---|" + "---|" * len(BASELINES),
    ]
    for sigma in SIGMAS:
        cells = [f"{_f(t[(sigma, b)][0])} ({_f(t[(sigma, b)][1])})" for b in BASELINES]
        lines.append(f"| {sigma:g} | " + " | ".join(cells) + " |")
    return lines


def coverage_lines(t: dict) -> list[str]:
    lines = [
        "Bound coverage (every point inside its bound, per trial; baselines 10–100 mm mixed):",
        "",
        "| σ (px) | trials | all points covered | points covered |",
        "|---|---|---|---|",
    ]
    for sigma, (all_, pts, n) in t.items():
        lines.append(f"| {sigma:g} | {n} | {all_:.2%} | {pts:.2%} |")
    return lines


def motion_lines(t: dict) -> list[str]:
    lines = [
        "Exploratory translation needed to certify the paper's layout (checked every 5 mm, "
        "at most 200 mm):",
        "",
        "| σ (px) | seeds | median (mm) | max (mm) | not certified within 200 mm |",
        "|---|---|---|---|---|",
    ]
    for sigma, (needed, refused, n) in t.items():
        med = f"{1e3 * np.median(needed):.0f}" if needed else "—"
        mx = f"{1e3 * np.max(needed):.0f}" if needed else "—"
        lines.append(f"| {sigma:g} | {n} | {med} | {mx} | {refused} |")
    return lines


def peer_lines(t: dict) -> list[str]:
    if t is None:
        return ["(peer not run: --no-peer)"]
    ks = [k for k in (1, 2, 3, 5, 10, 20, 40, t["steps"] - 1) if k < t["steps"]]
    lines = [
        f"Depth error max_i |ẑ_i/z_i − 1| over the iterations, machinevision-toolbox-python "
        f"{t['version']} `IBVS(depthest=True)` and ours on the same camera path (the peer's "
        "poses and pixels, paper layout, start 5 cm aside, gain 0.05, noise-free):",
        "",
        "| iteration | " + " | ".join(str(k) for k in ks) + " |",
        "|---|" + "---|" * len(ks),
    ]
    for key, name in (
        ("peer", "peer (two-frame LS)"),
        ("online", "ours, on-line filter"),
        ("offline", "ours, triangulation + PnP (ẑ*)"),
    ):
        lines.append(f"| {name} | " + " | ".join(_f(t[key][k]) for k in ks) + " |")
    return lines


def headline(margin, err, cov, motion, peer) -> str:
    a = margin["rows"]
    cov_min = min(v[0] for v in cov.values())
    mot = {s: (f"{1e3 * np.median(v[0]):.0f} mm" if v[0] else "none") for s, v in motion.items()}
    parts = [
        f"- Margin interval (`controllers.margin.robustness_margin`, {margin['layouts']} random "
        f"layouts of 4–16 points): upper/lower median {np.median(a[:, 1]):.4f}, max "
        f"{a[:, 1].max():.3f}; the paper's box bound is {np.median(a[:, 2]):.2f}× our certified "
        f"bound (median); {1e3 * np.median(a[:, 3]):.0f} ms per call (median).",
        "- Estimation (triangulation + PnP of s*): error at 50 mm baseline "
        + ", ".join(f"σ={s:g} px: {_f(err[(s, 0.05)][0])}" for s in SIGMAS)
        + ".",
        f"- Bound coverage ≥ {cov_min:.1%} of trials at every σ "
        f"({next(iter(cov.values()))[2]} trials each).",
        "- Motion to certify the paper layout (median): "
        + ", ".join(f"σ={s:g} px: {m}" for s, m in mot.items())
        + ".",
    ]
    if peer is not None:
        k = min(10, peer["steps"] - 1)
        parts.append(
            f"- Peer's two-frame estimator at iteration {k}: {_f(peer['peer'][k])}; "
            f"ours on-line {_f(peer['online'][k])}, off-line {_f(peer['offline'][k])}."
        )
    parts.append("Long tables: [docs/estimation.md](docs/estimation.md).")
    return "\n".join(parts)


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--layouts", type=int, default=1000, help="random layouts (≥ 1000 for the table)"
    )
    ap.add_argument("--trials", type=int, default=1000, help="coverage trials per σ")
    ap.add_argument("--seeds", type=int, default=20, help="seeds per cell of the other tables")
    ap.add_argument("--no-peer", action="store_true", help="skip the peer (needs its env)")
    ap.add_argument("--no-robot", action="store_true", help="skip the Panda rescue runs")
    ap.add_argument("--readme", action="store_true", help="write the README and docs blocks")
    args = ap.parse_args(argv)
    if min(args.layouts, args.trials, args.seeds) < 1:
        ap.error("--layouts, --trials and --seeds must be ≥ 1")
    peer = None
    if not args.no_peer:
        try:
            peer = peer_table()
        except RuntimeError as exc:
            print(f"{ap.prog}: error: {exc}".splitlines()[0], file=sys.stderr)
            return 2
    margin = margin_table(args.layouts)
    err = error_table(args.seeds)
    cov = coverage_table(args.trials)
    motion = motion_table(args.seeds)
    rescue = [] if args.no_robot else rescue_table()
    long = "\n".join(
        [
            *_margin_lines(margin),
            "",
            *error_lines(err),
            "",
            *coverage_lines(cov),
            "",
            *motion_lines(motion),
            "",
            *peer_lines(peer),
        ]
    )
    if rescue:
        long += "\n\n" + "\n".join(rescue_lines(rescue))
    head = headline(margin, err, cov, motion, peer)
    print(long + "\n\n" + head)
    if args.readme:
        write_block("estimation", SCRIPT, head)
        write_block("estimation-tables", SCRIPT, long, readme=DOCS)
    return 0
