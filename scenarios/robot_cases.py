"""The robot scenarios in Python (data only): the paper's cases, the planar-normal cases, the
IBVS demo.

The scenarios that run are the files ``scenarios/cases/*.toml`` (``uv run scenarios/run.py``);
these factories are their reference twins — ``tests/test_scenario_files.py`` checks each file
equals its factory field by field — and :func:`planar_normal_choices` is how the planar files'
n̂ were chosen (the same test checks they are still in their regions of the map).
``scenarios/bench_loop.py`` uses :func:`ibvs_demo`. The desired optical camera pose is the
scene's comfortable default (:func:`sim.scene.default_T_world_cam`: 0.9 m from the target).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.depth import ConstantDepth, ExactDepth, PlanarDepth
from controllers.ibvs import AdaptiveGain, ConstantGain, InteractionChoice, TwistLimit
from controllers.lie import invert
from controllers.outcome import Outcome, OutcomeCriteria
from controllers.paper import load_paper_layout
from controllers.stability import q11_matrix
from scenarios.scenario import Scenario
from sim.scene import CameraConfig, default_T_world_cam
from sim.targets import T_target_cam_facing, Target, planar_dot_target

#: Gain of the paper scenarios, 1/s: with the 20 ms period λT = 0.2 per iteration, the same
#: as the free-flying camera reference (scenarios/paper_common.py: λ = 5 s⁻¹, Δt = 40 ms).
PAPER_GAIN = 10.0
PAPER_STEPS = 2000
#: True plane normal of the planar scenarios in the desired camera frame (section IV-A).
TRUE_NORMAL_THETA, TRUE_NORMAL_PHI = 0.0, math.pi / 6
PLANAR_DISTANCE = 0.75
#: Outcome criteria of the runs that start ~1 mm / ~1° from the goal (paper and planar cases):
#: converged below 0.05 px (ideal features), diverged past 50 × the minimum error and 30 px or
#: 0.3 m, stalled when ‖v‖ < 1e-4.
NEAR_GOAL_CRITERIA = OutcomeCriteria(
    feature_tol_px=0.05,
    translation_tol=5e-5,
    rotation_tol=math.radians(0.005),
    dwell=20,
    twist_dead=1e-4,
    divergence_factor=50.0,
    divergence_floor_px=30.0,
    max_translation=0.3,
)  # m, distance of the planar target's centre along the optical axis


#: Rendered-feature tolerances (px, m, rad, dead twist) of the near-goal cases: sub-pixel
#: detection noise through an ill-conditioned L̂⁺ keeps the camera moving by millimetres.
RENDERED_NEAR_GOAL = (1.5, 3e-3, math.radians(0.25), 1e-3)


def _paper_scenario(
    case: str,
    name: str,
    description: str,
    *,
    noise_px=0.0,
    intrinsics=(1.0, 1.0, 1.0, 1.0),
    expected=None,
) -> Scenario:
    layout = load_paper_layout()
    depth_case = layout.case(case)
    target = Target.from_camera_points(depth_case.points_camera(layout.s_star), name="paper_posts")
    T_world_cam_star = default_T_world_cam()
    T_world_target = T_world_cam_star @ invert(target.T_target_cam_reference)
    w, h, fovy = layout.image
    return Scenario(
        name=name,
        description=description,
        target=target,
        T_world_target=T_world_target,
        T_world_cam_star=T_world_cam_star,
        depth=ConstantDepth(float(depth_case.z_hat[0])),
        gain=ConstantGain(PAPER_GAIN),
        camera=CameraConfig(width=int(w), height=int(h), fovy_deg=float(fovy)),
        intrinsics_factors=intrinsics,
        noise_px=noise_px,
        steps=PAPER_STEPS,
        criteria=NEAR_GOAL_CRITERIA,
        expected=expected,
        hold_convergence=True,
        # rendered features: ~0.1 px detection noise through the ill-conditioned L̂⁺ of this
        # layout (μ_i ≈ 3–6) keeps the camera jittering ~1–2 mm around the goal
        rendered_tolerance=RENDERED_NEAR_GOAL,
    )


def paper_stable() -> list[Scenario]:
    return [
        _paper_scenario(
            "stable",
            "paper_stable",
            "Paper IV-C stable case: z* = (0.91, 0.83, 0.87, 0.86, 0.91, 0.89) m, "
            "uniform ẑ = 0.88 m "
            "(max error 6 %), start ~1 mm / ~1° away.",
            expected=Outcome.CONVERGED,
        )
    ]


def paper_unstable() -> list[Scenario]:
    return [
        _paper_scenario(
            "unstable",
            "paper_unstable",
            "Paper IV-C unstable case: z = (0.94, 0.85, 0.94, 0.85, 0.95, 0.94) m, "
            "uniform ẑ = 0.91 m "
            "(max error 8 %, one positive eigenvalue), start ~1 mm / ~1° away.",
            expected=Outcome.DIVERGED,
        )
    ]


def paper_unstable_noise() -> list[Scenario]:
    return [
        _paper_scenario(
            "unstable",
            "paper_unstable_noise",
            "Paper IV-C unstable case with σ = 1 px Gaussian image noise (Fig. 4).",
            noise_px=1.0,
        )
    ]


def paper_stable_intrinsics() -> list[Scenario]:
    return [
        _paper_scenario(
            "stable",
            "paper_stable_intrinsics",
            "Paper IV-C stable case with a +10 % error on the focal lengths (K̂: fx, fy × 1.1): the "
            "paper says it becomes unstable; the prediction says what holds here.",
            intrinsics=(1.1, 1.1, 1.0, 1.0),
        )
    ]


# --- planar target, assumed plane normal n̂ ------------------------------------------------------
def planar_setup():
    """The planar target tilted so that its normal in the desired camera frame is n(0, π/6)."""
    target = planar_dot_target()
    T_world_cam_star = default_T_world_cam()
    beta = TRUE_NORMAL_PHI
    c, s = math.cos(beta), math.sin(beta)
    R_cam_target = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ np.diag([1.0, -1.0, -1.0])
    T_cam_target = np.eye(4)
    T_cam_target[:3, :3] = R_cam_target
    T_cam_target[:3, 3] = [0.0, 0.0, PLANAR_DISTANCE]
    return target, T_world_cam_star, T_world_cam_star @ T_cam_target, T_cam_target


def planar_normal_choices(step_deg: float = 2.0, green_band=(15.0, 40.0)) -> dict:
    """n̂ in the green and in the red region of this layout's map (section IV-A, Fig. 1).

    Green: among the stable n̂ between ``green_band`` degrees from the true normal, the one
    with the most negative max Re eig(Q11) (a clear, not marginal, case); red: the unstable n̂
    nearest to the true normal. Grid of ``step_deg``; eig(Q11) of every cell at once.
    """
    target, _, _, T_cam_target = planar_setup()
    X = target.points_in(T_cam_target)
    s_star, z = X[:, :2] / X[:, 2:], X[:, 2]
    grid = np.radians(np.arange(-88.0, 88.0 + 1e-9, step_deg))
    th, ph = np.meshgrid(grid, grid, indexing="ij")
    n_hat = np.stack([np.cos(th) * np.sin(ph), np.sin(th) * np.sin(ph), np.cos(ph)], -1)
    m = np.c_[s_star, np.ones(len(s_star))]
    denom = n_hat @ m.T
    valid = np.all(denom > 1e-9, axis=-1)
    z_hat = np.where(valid[..., None], 1.0 / np.where(denom > 1e-9, denom, 1.0), 1.0)
    max_real = np.linalg.eigvals(q11_matrix(s_star, z, z_hat)).real.max(axis=-1)
    stable = valid & (max_real < 0)
    unstable = valid & ~stable
    true_n = np.array([math.sin(TRUE_NORMAL_PHI), 0.0, math.cos(TRUE_NORMAL_PHI)])
    ang = np.degrees(np.arccos(np.clip(n_hat @ true_n, -1, 1)))
    band = stable & (ang >= green_band[0]) & (ang <= green_band[1])
    ig = np.unravel_index(np.argmin(np.where(band, max_real, np.inf)), ang.shape)
    ir = np.unravel_index(np.argmin(np.where(unstable, ang, np.inf)), ang.shape)
    return {
        "green": (float(th[ig]), float(ph[ig]), float(ang[ig])),
        "red": (float(th[ir]), float(ph[ir]), float(ang[ir])),
        "fractions": {
            "stable": float(stable.mean()),
            "unstable": float(unstable.mean()),
            "discarded": float((~valid).mean()),
        },
    }


def planar_normals() -> list[Scenario]:
    target, T_world_cam_star, T_world_target, _ = planar_setup()
    choice = planar_normal_choices()
    out = []
    for region, expected in (("green", Outcome.CONVERGED), ("red", None)):
        th, ph, ang = choice[region]
        out.append(
            Scenario(
                name=f"planar_{region}",
                description=(
                    "Planar target, true normal n(θ=0°, φ=30°); assumed plane "
                    f"n̂(θ̂={math.degrees(th):.0f}°,"
                    f" φ̂={math.degrees(ph):.0f}°), {ang:.0f}° off, in the {region} region of this "
                    "layout's stability map."
                ),
                target=target,
                T_world_target=T_world_target,
                T_world_cam_star=T_world_cam_star,
                depth=PlanarDepth(th, ph, distance=0.8),
                gain=ConstantGain(PAPER_GAIN),
                steps=PAPER_STEPS,
                initial_translation=(0.01, -0.01, 0.01),
                initial_rotation=tuple(math.radians(a) for a in (1.0, -1.0, 2.0)),
                criteria=NEAR_GOAL_CRITERIA,
                expected=expected,
                hold_convergence=True,
                rendered_tolerance=RENDERED_NEAR_GOAL,
            )
        )
    return out


# --- a normal IBVS demo: large displacement ------------------------------------------------------
def ibvs_demo() -> list[Scenario]:
    target = planar_dot_target()
    T_world_cam_star = default_T_world_cam()
    T_world_target = T_world_cam_star @ invert(T_target_cam_facing(0.6))
    out = []
    for depth, dname in ((ExactDepth(), "exact"), (ConstantDepth(1.0), "constant")):
        for choice in InteractionChoice:
            out.append(
                Scenario(
                    name=f"demo_{dname}_{choice.value}",
                    description=(
                        f"Large displacement (6 cm, 25° about the optical axis), {dname} "
                        f"depths, {choice.value} interaction matrix."
                    ),
                    target=target,
                    T_world_target=T_world_target,
                    T_world_cam_star=T_world_cam_star,
                    depth=depth,
                    choice=choice,
                    gain=AdaptiveGain(lambda_0=4.0, lambda_inf=1.0, slope=30.0),
                    limit=TwistLimit(0.15, 0.5),
                    camera=CameraConfig(fovy_deg=60.0),
                    initial_translation=(0.04, -0.03, -0.03),
                    initial_rotation=tuple(math.radians(a) for a in (4.0, -5.0, 25.0)),
                    steps=400,
                    criteria=OutcomeCriteria(
                        feature_tol_px=0.5,
                        translation_tol=5e-4,
                        rotation_tol=math.radians(0.05),
                        dwell=10,
                        twist_dead=1e-5,
                        max_translation=0.5,
                    ),
                    expected=Outcome.CONVERGED,
                )
            )
    return out
