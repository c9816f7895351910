"""Write PNGs of the overview camera and of the wrist camera seeing each target.

    uv run scenarios/show_scene.py [--out out/show_scene]

For each target (planar textured, non-planar posts) the robot is put (by IK) at the target's
desired camera pose; the wrist image is saved raw and annotated (detected dots in green, exact
projection through K and T_world_cam as blue crosses, 1-based numbers, a legend in the corner;
colours of scenarios.core.palette).
"""

from __future__ import annotations

from pathlib import Path

import sim  # noqa: F401  (sets MUJOCO_GL before MuJoCo is imported)
from scenarios.core.cli import OneLineParser, out_dir
from sim.ik import solve_camera_ik
from sim.perception import DotExtractor
from sim.scene import Q_VIEW
from sim.targets import default_posts_target, planar_dot_target
from sim.world import World, WorldConfig


def _bgr(hex_colour: str) -> tuple[int, int, int]:
    from scenarios.core import palette as fg

    r, g, b = fg.rgb(hex_colour)
    return b, g, r


def annotate(rgb, exact, detected, seen):
    """The wrist image (BGR for OpenCV) with the exact projection (cross), the detected dot
    (circle) and the 1-based point number, and a legend box in the top-left corner."""
    import cv2
    import numpy as np

    from scenarios.core import palette as fg

    ann = np.ascontiguousarray(rgb[:, :, ::-1])
    cross, circle = _bgr(fg.XYZ[0]), _bgr(fg.CURRENT)
    for i, (p, s) in enumerate(zip(exact, seen)):
        c = tuple(round(v) for v in p)
        cv2.drawMarker(ann, c, cross, cv2.MARKER_CROSS, 16, 2)
        if s:
            cv2.circle(ann, tuple(round(v) for v in detected[i]), 10, circle, 2)
        cv2.putText(ann, str(i + 1), (c[0] + 9, c[1] - 9), cv2.FONT_HERSHEY_SIMPLEX, 0.6, circle, 2)
    cv2.rectangle(ann, (4, 4), (292, 66), (255, 255, 255), -1)
    cv2.drawMarker(ann, (18, 20), cross, cv2.MARKER_CROSS, 14, 2)
    cv2.putText(
        ann,
        "exact projection (K, T_world_cam)",
        (32, 25),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.45,
        (0, 0, 0),
        1,
    )
    cv2.circle(ann, (18, 44), 8, circle, 2)
    cv2.putText(
        ann,
        "detected dot; k = point number",
        (32, 49),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.45,
        (0, 0, 0),
        1,
    )
    return ann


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
            ann = annotate(wrist, proj.pixels, det.pixels, det.seen)
            cv2.imwrite(str(args.out / f"{target.name}_wrist_annotated.png"), ann)
            print(
                f"{target.name}: IK converged={ik.converged}, depths Z = "
                f"{np.array2string(proj.depths, precision=3)} m, detection {det.status.value}, "
                f"mean error {np.nanmean(err):.3f} px"
            )
    print(f"wrote PNGs to {args.out}")
    return 0
