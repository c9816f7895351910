"""Shared settings and helpers of the paper-reproduction scenarios (section IV of the paper).

Free-camera settings (the paper gives neither λ nor the iteration period):
  * λ = 5 s⁻¹ and Δt = 0.04 s (a 25 Hz camera), so λΔt = 0.2 per iteration: near s* the
    discrete loop is e_{k+1} = (I + λΔt Q) e_k; the eigenvalues −1 of Q shrink the error by
    20 % per iteration and a positive eigenvalue λ+ grows it by ≈ λΔt·λ+ per iteration, so the
    divergence time scales as 1/(λΔt λ+).
  * initial displacement (paper, section IV-C): t = (−1, −1, −1) mm, θu = (0.48°, 0.96°, 1.44°)
    (the extracted text reads "t = − 0,001 0,001 0,001 meters": the sign pattern is lost;
    we take all three components at −1 mm).
  * pixel noise σ = 1 px, seeded, for the Fig. 4 runs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.errors import ConfigurationError
from controllers.outcome import DEPARTURE_FACTOR, OutcomeCriteria
from controllers.outcome import departure_iteration as outcome_departure
from controllers.paper import PaperLayout
from scenarios.core import jsonio
from scenarios.paper.free_camera import (
    FreeCameraConfig,
    FreeCameraRun,
    FreeCameraScene,
    initial_pose,
)

LAM = 5.0
DT = 0.04
T_INIT = np.array([-1e-3, -1e-3, -1e-3])
R_INIT_DEG = np.array([0.48, 0.96, 1.44])
NOISE_PX = 1.0
MAX_ITERATIONS = 3000


def criteria(max_iterations: int = MAX_ITERATIONS) -> OutcomeCriteria:
    """The outcome criteria of the free-camera scenarios: the monitor's defaults
    (controllers.outcome.OutcomeCriteria), but a camera 0.5 m off has diverged."""
    return OutcomeCriteria(max_translation=0.5, max_iterations=max_iterations)


def config(noise_px: float = 0.0, seed: int = 0, max_iterations: int = MAX_ITERATIONS):
    return FreeCameraConfig(
        lam=LAM, dt=DT, noise_px=noise_px, seed=seed, criteria=criteria(max_iterations)
    )


def initial_camera_pose() -> np.ndarray:
    return initial_pose(T_INIT, np.radians(R_INIT_DEG))


def scene(layout: PaperLayout, case: str, intrinsics_hat=None) -> FreeCameraScene:
    c = layout.case(case)
    w, h, _ = layout.image
    return FreeCameraScene(
        c.points_camera(layout.s_star), c.z_hat, layout.intrinsics, w, h, intrinsics_hat
    )


def departure_iteration(run: FreeCameraRun, factor: float = DEPARTURE_FACTOR) -> int | None:
    """controllers.outcome.departure_iteration of a free-camera run."""
    return outcome_departure(np.linalg.norm(run.translation, axis=1), factor)


def write_json(path: Path, data) -> None:
    """Strict JSON through a temporary name (scenarios.core.jsonio)."""
    jsonio.write_json(path, data)


def log_run_rrd(run: FreeCameraRun, path: Path, name: str, scene: FreeCameraScene) -> Path:
    """Write a run as a Rerun recording through the project's one recorder and layout
    (scenarios.recording.record_result): timeline ``step``, mm and degrees, the recording
    named ``name``, the events and the outcome at their steps; no robot."""
    from scenarios.recording import record_result

    if run.result is None:
        raise ConfigurationError(f"run {name!r} carries no servo result to record")
    return record_result(run.result, path, name, (scene.width, scene.height), scene.points)


def plot_run(ax_row, run: FreeCameraRun, title: str) -> None:
    """Four panels like the paper's Figs. 3–4: ν (mm/s), ω (deg/s), t (mm), θu (deg), x y z in
    the project's colours (scenarios.core.palette.XYZ), against the iteration."""
    from scenarios.core import palette as fg

    ks = np.arange(run.iterations)
    panels = [
        (1e3 * run.v[:, :3], ["ν_x", "ν_y", "ν_z"], "translation velocity (mm/s)"),
        (np.degrees(run.v[:, 3:]), ["ω_x", "ω_y", "ω_z"], "rotation velocity (deg/s)"),
        (1e3 * run.translation, ["t_x", "t_y", "t_z"], "translation error (mm)"),
        (np.degrees(run.thetau), ["u_xθ", "u_yθ", "u_zθ"], "rotation error (deg)"),
    ]
    for ax, (data, labels, ylabel) in zip(ax_row, panels):
        for j in range(3):
            ax.plot(ks, data[:, j], label=labels[j], lw=1.2, color=fg.XYZ[j])
        ax.set_xlabel("iteration")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=9, loc="best", handlelength=1.2)
        ax.grid(alpha=0.3)
    if title:
        ax_row[0].set_title(title, loc="left")
