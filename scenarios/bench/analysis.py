"""Benchmark of the analysis and the free camera (prints; not a test).

1. 16-point Fig. 1 map at 0.5° (361×361): vectorized planar_stability_map (best of 5) vs
   the per-cell eigenvalue loop planar_stability_map_loop (best of 2) on every
   ``--loop-stride``-th row and column of the same grid, extrapolated per cell to the full
   grid (said so in the output); the ratio is printed.
2. Free-camera cost per iteration (6 points, the paper's stable case, noise-free and σ = 1 px).
3. Batch throughput of simulate_batch (run-iterations per second).

    uv run scenarios/bench.py analysis
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from controllers.maps import planar_stability_map, planar_stability_map_loop
from controllers.paper import load_paper_layout
from scenarios.core.cli import OneLineParser, out_dir, positive_int
from scenarios.core.jsonio import write_json
from scenarios.paper import common as pc
from scenarios.paper import fig1_planar_maps as f1
from scenarios.paper.free_camera import simulate, simulate_batch


def run_all(loop_stride: int = 9, repeats: int = 5, seed: int = 0) -> dict:
    th, ph = f1.grids(0.5)
    P = f1.POINTS[:16]
    rng = np.random.default_rng(seed)
    t_vec = np.inf
    for _ in range(repeats):  # best of ``repeats``: robust to other load on the machine
        t = time.perf_counter()
        planar_stability_map(P, f1.K500, f1.N_TRUE, f1.D_TRUE, th, ph)
        t_vec = min(t_vec, time.perf_counter() - t)
    # the reference loop (one eigen-decomposition of Q per cell) on every loop_stride-th
    # row and column of the same grid, best of 2, extrapolated per cell to the full grid
    ths, phs = th[::loop_stride], ph[::loop_stride]
    t_loop_sample = np.inf
    for _ in range(2):
        t = time.perf_counter()
        planar_stability_map_loop(P, f1.K500, f1.N_TRUE, f1.D_TRUE, ths, phs)
        t_loop_sample = min(t_loop_sample, time.perf_counter() - t)
    loop_cells = ths.size * phs.size
    t_loop = t_loop_sample / loop_cells * th.size * ph.size
    layout = load_paper_layout()
    sc = pc.scene(layout, "stable")
    T0 = pc.initial_camera_pose()
    per_it = {}
    for noise in (0.0, 1.0):
        cfg = pc.config(noise, seed=1, max_iterations=2000)
        best = np.inf
        for _ in range(3):
            t = time.perf_counter()
            run = simulate(sc, T0, cfg)
            best = min(best, (time.perf_counter() - t) / run.iterations)
        per_it["noise" if noise else "clean"] = {"us": 1e6 * best, "iterations": run.iterations}
    B, N = 256, 500
    t = time.perf_counter()
    res = simulate_batch(
        sc.points,
        np.tile(sc.z_hat_star, (B, 1)) * (1 + rng.uniform(-0.05, 0.05, (B, 6))),
        T0,
        sc.intrinsics,
        sc.width,
        sc.height,
        pc.config(0.0, max_iterations=N),
        check_every=10,  # decided runs leave the working set: measure the useful work
    )
    t_b = time.perf_counter() - t
    n_it = int(res.iterations.sum())
    return {
        "map_cells": int(th.size * ph.size),
        "map_vectorized_s": t_vec,
        "map_loop_sampled_cells": loop_cells,
        "map_loop_sample_s": t_loop_sample,
        "map_loop_extrapolated_s": t_loop,
        "map_speedup": t_loop / t_vec,
        "free_camera_us_per_iteration": per_it,
        "batch_runs": B,
        "batch_iterations": N,
        "batch_s": t_b,
        "batch_run_iterations_per_s": n_it / t_b,
        "batch_us_per_run_iteration": 1e6 * t_b / n_it,
    }


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=out_dir, default=Path("out/bench"))
    ap.add_argument("--loop-stride", type=positive_int, default=9)
    args = ap.parse_args(argv)
    r = run_all(args.loop_stride)
    print(
        f"16-point map 361×361 ({r['map_cells']} cells): vectorized {r['map_vectorized_s']:.3f} s"
        f" | per-cell loop {r['map_loop_extrapolated_s']:.1f} s (extrapolated from "
        f"{r['map_loop_sampled_cells']} cells of a sub-grid, {r['map_loop_sample_s']:.2f} s)"
        f" | speed-up {r['map_speedup']:.0f}×"
    )
    fc = r["free_camera_us_per_iteration"]
    print(
        f"free camera, 6 points: {fc['clean']['us']:.1f} µs/iteration noise-free, "
        f"{fc['noise']['us']:.1f} µs/iteration with σ = 1 px"
    )
    print(
        f"batch: {r['batch_runs']} runs × {r['batch_iterations']} iterations in "
        f"{r['batch_s']:.2f} s = {r['batch_run_iterations_per_s']:.0f} run-iterations/s "
        f"({r['batch_us_per_run_iteration']:.2f} µs per run-iteration)"
    )
    args.out.mkdir(parents=True, exist_ok=True)
    write_json((args.out / "bench_analysis.json"), r)
    return 0
