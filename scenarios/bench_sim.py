"""Cost of one 20 ms control period at 640x480: render, dot extraction, physics step.

uv run scenarios/bench_sim.py [--frames 200]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import sim  # noqa: F401
from sim.perception import DotExtractor
from sim.world import World, WorldConfig


def main(argv: list[str] | None = None) -> int:
    import numpy as np

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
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
    print(
        f"per {cfg.control_period * 1e3:.0f} ms control period, {cfg.camera.width}x"
        f"{cfg.camera.height}, {args.frames} frames (median / 95th percentile):"
    )
    for name, t in [
        ("physics step", t_phys),
        ("render wrist", t_render),
        ("extract dots", t_extract),
    ]:
        t = np.array(t) * 1e3
        extra = f" ({n_sub} substeps of {cfg.timestep * 1e3:.0f} ms)" if name[0] == "p" else ""
        print(f"  {name:13s} {np.median(t):6.2f} ms / {np.percentile(t, 95):6.2f} ms{extra}")
    total = np.median(np.array(t_phys) + np.array(t_render) + np.array(t_extract)) * 1e3
    print(f"  {'total':13s} {total:6.2f} ms  (final detection: {det.status.value})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
