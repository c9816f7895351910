"""Cost of one 20 ms control period at 640x480: render, dot extraction, physics step.

uv run scenarios/bench_sim.py [--frames 200] [--readme]   (--readme: write README block "sim-speed")
"""

from __future__ import annotations

import argparse
import time

import sim  # noqa: F401
from scenarios.readme_blocks import write_block
from sim.perception import DotExtractor
from sim.world import World, WorldConfig


def main(argv: list[str] | None = None) -> int:
    import numpy as np

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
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
        f"{cfg.camera.height}, {args.frames} frames (`uv run scenarios/bench_sim.py`):",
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
    text = "\n".join(lines)
    print(text)
    if args.readme:
        write_block("sim-speed", "scenarios/bench_sim.py", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
