"""Cost of one 20 ms control period at 640x480: render, dot extraction, physics step.

uv run scenarios/bench.py sim [--frames 200] [--readme]   (--readme: write README block "sim-speed")
"""

from __future__ import annotations

import time

import sim  # noqa: F401
from scenarios.core.cli import OneLineParser, positive_int
from scenarios.core.readme_blocks import write_block
from sim.geometry import look_at_optical
from sim.ik import solve_camera_ik
from sim.perception import DotExtractor
from sim.scene import Q_VIEW
from sim.targets import T_target_cam_facing, default_posts_target, planar_dot_target
from sim.world import World, WorldConfig


def accuracy(target) -> tuple[float, float, int]:
    """Mean and max |detected − projected| (px) over camera poses that see the whole target
    (distances, rolls up to 0.8 rad, off-axis views), and the number of poses."""
    import numpy as np

    errs = []
    with World(WorldConfig(target=target)) as world:
        T_wt = world.T_world_target
        ref = target.T_target_cam_reference
        d = 0.9 if ref is None else float(ref[2, 3])
        poses = [
            T_wt @ T_target_cam_facing(dist, roll)
            for dist, roll in [(d, 0.0), (d - 0.2, 0.3), (d + 0.15, -0.5), (d, 0.8)]
        ]
        for eye_t in [(0.15, 0.05, d), (-0.12, -0.1, d - 0.05), (0.0, -0.2, d + 0.05)]:
            eye = T_wt[:3, :3] @ np.array(eye_t) + T_wt[:3, 3]
            poses.append(look_at_optical(eye, T_wt[:3, 3], up=T_wt[:3, 1]))
        for T in poses:
            ik = solve_camera_ik(world.model, T, Q_VIEW, q_rest=Q_VIEW)
            obs = world.reset(ik.q, render=True)
            proj = world.project_target()
            det = DotExtractor(proj.pixels, (obs.image.shape[1], obs.image.shape[0])).detect(
                obs.image
            )
            errs.append(np.linalg.norm(det.pixels - proj.pixels, axis=1))
    e = np.concatenate(errs)
    return float(np.nanmean(e)), float(np.nanmax(e)), len(poses)


def main(argv: list[str] | None = None) -> int:
    import numpy as np

    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=positive_int, default=200)
    ap.add_argument("--readme", action="store_true", help="write the table into README.md")
    args = ap.parse_args(argv)
    cfg = WorldConfig()
    with World(cfg) as world:
        obs = world.reset(render=True)  # first frame (GL context, texture upload) not timed
        ex = DotExtractor(world.project_target().pixels, (cfg.camera.width, cfg.camera.height))
        det = ex.detect(obs.image)
        cmd = np.array([0.0, 0.0, 0.0, 0.0, 0.05, 0.0, 0.1])
        t_phys, t_render, t_extract = [], [], []
        for k in range(args.frames):
            c = cmd if (k // 50) % 2 == 0 else -cmd
            t0 = time.perf_counter()
            world.step(c)
            t1 = time.perf_counter()
            img = world.render_wrist()
            t2 = time.perf_counter()
            det = ex.detect(img, det)
            t3 = time.perf_counter()
            t_phys.append(t1 - t0)
            t_render.append(t2 - t1)
            t_extract.append(t3 - t2)
    n_sub = round(cfg.control_period / cfg.timestep)
    lines = [
        f"Per {cfg.control_period * 1e3:.0f} ms control period at {cfg.camera.width}×"
        f"{cfg.camera.height}, {args.frames} frames (`uv run scenarios/bench.py sim`):",
        "",
        "| stage | median (ms) | 95th percentile (ms) |",
        "|---|---|---|",
    ]
    for name, t in [
        (f"physics step ({n_sub} substeps of {cfg.timestep * 1e3:.0f} ms)", t_phys),
        ("render wrist image", t_render),
        ("extract dots (tracking)", t_extract),
    ]:
        t = np.array(t) * 1e3
        lines.append(f"| {name} | {np.median(t):.2f} | {np.percentile(t, 95):.2f} |")
    total = np.median(np.array(t_phys) + np.array(t_render) + np.array(t_extract)) * 1e3
    lines.append(f"| total | {total:.2f} | — |")
    lines.append("")
    lines.append(f"Final detection status: {det.status.value}.")
    lines += [
        "",
        "Dot extraction vs the projection of the known 3-D points through K and the true "
        "camera pose:",
        "",
        "| target | poses | mean error (px) | max error (px) |",
        "|---|---|---|---|",
    ]
    for target in (planar_dot_target(), default_posts_target()):
        mean, worst, n = accuracy(target)
        lines.append(f"| {target.name} | {n} | {mean:.3f} | {worst:.3f} |")
    text = "\n".join(lines)
    print(text)
    if args.readme:
        write_block("sim-speed", "scenarios/bench.py sim", text)
    return 0
