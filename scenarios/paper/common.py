"""The paper's settings (section IV) for the reproduction scripts, read from the scenario files.

The free-flying-camera settings are those of ``scenarios/cases/free_paper_stable.toml`` and
``free_paper_unstable.toml``, the one source (the paper gives neither λ nor the iteration
period):
  * λ = 5 s⁻¹ and Δt = 0.04 s (a 25 Hz camera), so λΔt = 0.2 per iteration: near s* the
    discrete loop is e_{k+1} = (I + λΔt Q) e_k; the eigenvalues −1 of Q shrink the error by
    20 % per iteration and a positive eigenvalue λ+ grows it by ≈ λΔt·λ+ per iteration, so the
    divergence time scales as 1/(λΔt λ+).
  * initial displacement (paper, section IV-C): t = (−1, −1, −1) mm, θu = (0.48°, 0.96°, 1.44°)
    (the extracted text reads "t = − 0,001 0,001 0,001 meters": the sign pattern is lost;
    we take all three components at −1 mm).
  * the outcome criteria (a camera 0.5 m off has diverged) and the 3000-iteration budget.
The pixel noise of Fig. 4, σ = 1 px (seeded), is the ``[sensor]`` of
``scenarios/cases/paper_unstable_noise.toml`` (the same figure on the Panda).

Single runs go through the one runner (:func:`scenarios.core.runner.run`) on these scenarios,
varied with :func:`dataclasses.replace`; batches call :func:`controllers.batch.servo_batch`
with :func:`batch_problem` and :func:`batch_settings` of the same scenario (the runner's K, K̂,
λ, Δt and criteria). Also here: the camera of Figs. 1–2 (:data:`K500`), the Rerun recording of
a finished run, and the panels of Figs. 3–4.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from controllers.depth import as_depth_source
from controllers.errors import ConfigurationError
from controllers.ibvs import ConstantGain
from controllers.lie import invert, offset_pose
from controllers.servo import Trace
from scenarios.core.runner import RunResult, estimated_intrinsics
from scenarios.core.scenario import Scenario
from scenarios.core.scenario_file import load_case

#: the paper's two depth sets (section IV-C)
CASES = ("stable", "unstable")

#: Figs. 1–2: a 500×500 px image with K = [[500, 0, 250], [0, 500, 250], [0, 0, 1]] (the paper
#: gives no intrinsics: a 53° field of view, chosen)
K500 = np.array([[500.0, 0.0, 250.0], [0.0, 500.0, 250.0], [0.0, 0.0, 1.0]])


def free_paper(case: str, **changes) -> Scenario:
    """The paper's ``case`` ("stable" / "unstable") on the free-flying camera, i.e.
    ``scenarios/cases/free_paper_<case>.toml``, with ``changes`` to its fields
    (:func:`dataclasses.replace`, validated again)."""
    if case not in CASES:
        raise ConfigurationError(f"paper case must be one of {CASES}, got {case!r}")
    scn = load_case(f"free_paper_{case}")
    return replace(scn, **changes) if changes else scn


def fig4_noise_px() -> float:
    """σ (px) of Fig. 4: the ``[sensor]`` noise of ``scenarios/cases/paper_unstable_noise.toml``."""
    return load_case("paper_unstable_noise").noise_px


def constant_gain(scn: Scenario) -> float:
    """λ (1/s) of the scenario's law, which must be a constant gain (the paper's eq. 6; the
    batch takes nothing else)."""
    if not isinstance(scn.gain, ConstantGain):
        raise ConfigurationError(f"{scn.name}: the paper's law has a constant gain, got {scn.gain}")
    return scn.gain.lam


def settings(scn: Scenario, steps: int | None = None) -> dict:
    """The loop settings of a free-camera scenario as the runner uses them (for the JSON and
    the claims table): λ, Δt, the start (m, deg), the criteria with the budget ``steps``
    (default: the scenario's)."""
    steps = scn.steps if steps is None else int(steps)
    return {
        "lambda": constant_gain(scn),
        "dt": scn.control_period,
        "t0_m": list(scn.initial_translation),
        "r0_deg": [math.degrees(a) for a in scn.initial_rotation],
        "criteria": scn.rule(steps, rendered=False).criteria.to_dict(),
    }


def batch_problem(scn: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X, ẑ*, T0) of a free-camera scenario in its desired camera frame, as
    :func:`controllers.batch.servo_batch` takes them: the target points (n, 3), the assumed
    desired depths (n,) of the scenario's depth model (held fixed by the batch unless it is
    given ``depth_ratio``) and the start pose (4×4)."""
    X = scn.target.points_in(invert(scn.T_world_cam_star) @ scn.T_world_target)
    z_hat_star = as_depth_source(scn.depth).initial(X[:, :2] / X[:, 2:], X[:, 2]).z_hat
    T0 = offset_pose(np.eye(4), scn.initial_translation, scn.initial_rotation)
    return X, np.asarray(z_hat_star, dtype=float), T0


def batch_settings(scn: Scenario, steps: int | None = None) -> dict:
    """The keyword arguments of :func:`controllers.batch.servo_batch` that the scenario fixes,
    as the runner reads them: K, image size, λ, Δt, L̂, K̂ and the outcome criteria with the
    budget ``steps`` (default: the scenario's). Noise, seeds and depth ratios are the batch's."""
    if scn.world != "free_camera" or scn.hold_convergence:
        raise ConfigurationError(
            f"{scn.name}: the batch runs the free camera without hold_to_end, got world "
            f"{scn.world!r}, hold_to_end {scn.hold_convergence}"
        )
    if not all(math.isinf(v) for v in (scn.limit.max_linear, scn.limit.max_angular)):
        raise ConfigurationError(f"{scn.name}: the batch has no twist saturation, got {scn.limit}")
    steps = scn.steps if steps is None else int(steps)
    return {
        "intrinsics": scn.camera.intrinsics,
        "width": scn.camera.width,
        "height": scn.camera.height,
        "lam": constant_gain(scn),
        "dt": scn.control_period,
        "criteria": scn.rule(steps, rendered=False).criteria,
        "choice": scn.choice,
        "intrinsics_hat": estimated_intrinsics(scn),
    }


def record_run(res: RunResult, scn: Scenario, path: Path) -> Path:
    """A finished free-camera run of ``scn`` as a Rerun recording named after the file, through
    the project's one recorder and layout (:func:`scenarios.recording.record_result`: timeline
    ``step``, mm and degrees, the events and the outcome at their steps; no robot)."""
    from scenarios.recording import record_result

    size = (scn.camera.width, scn.camera.height)
    points = scn.target.points_in(scn.T_world_target)
    return record_result(res.result, Path(path), Path(path).stem, size, points)


def plot_run(ax_row, trace: Trace, title: str) -> None:
    """Four panels like the paper's Figs. 3–4: ν (mm/s), ω (deg/s), t (mm), θu (deg), x y z in
    the project's colours (scenarios.core.palette.XYZ), against the iteration."""
    from scenarios.core import palette as fg

    ks = np.arange(trace.iterations)
    panels = [
        (1e3 * trace.twist[:, :3], ["ν_x", "ν_y", "ν_z"], "translation velocity (mm/s)"),
        (np.degrees(trace.twist[:, 3:]), ["ω_x", "ω_y", "ω_z"], "rotation velocity (deg/s)"),
        (1e3 * trace.translation_error, ["t_x", "t_y", "t_z"], "translation error (mm)"),
        (np.degrees(trace.rotation_error), ["u_xθ", "u_yθ", "u_zθ"], "rotation error (deg)"),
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
