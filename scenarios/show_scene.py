"""Write PNGs of the overview camera and of the wrist camera seeing each target.

    uv run scenarios/show_scene.py [--out out/show_scene]

For each target (planar textured, non-planar posts) the robot is put (by IK) at the target's
desired camera pose; the wrist image is saved raw and annotated (detected dots in green, exact
projection through K and T_world_cam as red crosses).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import sim  # noqa: F401  (sets MUJOCO_GL before MuJoCo is imported)
from scenarios.cli import OneLineParser, out_dir
from sim.ik import solve_camera_ik
from sim.perception import DotExtractor
from sim.scene import Q_VIEW
from sim.targets import default_posts_target, planar_dot_target
from sim.world import World, WorldConfig


def main(argv: list[str] | None = None) -> int:
    import cv2
    import numpy as np

    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=out_dir, default=Path("out/show_scene"))
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for target in (planar_dot_target(), default_posts_target()):
        with World(WorldConfig(target=target)) as world:
            ref = target.T_target_cam_reference
            T_des = (
                world.T_world_cam_facing_target(0.9) if ref is None else world.T_world_target @ ref
            )
            ik = solve_camera_ik(world.model, T_des, Q_VIEW, q_rest=Q_VIEW)
            obs = world.reset(ik.q, render=True)
            proj = world.project_target()
            det = DotExtractor(proj.pixels, (obs.image.shape[1], obs.image.shape[0])).detect(
                obs.image
            )
            err = np.linalg.norm(det.pixels - proj.pixels, axis=1)
            over = world.render_overview()
            wrist = obs.image.copy()
            cv2.imwrite(str(args.out / f"{target.name}_overview.png"), over[:, :, ::-1])
            cv2.imwrite(str(args.out / f"{target.name}_wrist.png"), wrist[:, :, ::-1])
            ann = np.ascontiguousarray(wrist[:, :, ::-1])
            for i, (p, s) in enumerate(zip(proj.pixels, det.seen)):
                c = tuple(round(v) for v in p)
                cv2.drawMarker(ann, c, (0, 0, 255), cv2.MARKER_CROSS, 14, 1)
                if s:
                    d = tuple(round(v) for v in det.pixels[i])
                    cv2.circle(ann, d, 9, (0, 200, 0), 1)
                cv2.putText(
                    ann,
                    str(i),
                    (c[0] + 8, c[1] - 8),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.45,
                    (255, 0, 0),
                    1,
                )
            cv2.imwrite(str(args.out / f"{target.name}_wrist_annotated.png"), ann)
            print(
                f"{target.name}: IK converged={ik.converged}, depths Z = "
                f"{np.array2string(proj.depths, precision=3)} m, detection {det.status.value}, "
                f"mean error {np.nanmean(err):.3f} px"
            )
    print(f"wrote PNGs to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
