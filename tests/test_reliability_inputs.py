"""One input gate, no silent wrong answers, the right diagnosis.

1. Every public function of ``controllers/`` and the ``Scenario`` / ``RunOptions`` constructors
   take numbers through the house converters (``controllers.interaction.as_real``,
   ``as_real_number``, ``as_integer``): strings (numeric ones too), booleans and complex values
   are refused with the parameter's name, integers are integers, and numpy's, Pinocchio's,
   Boost.Python's or the statistics module's own exceptions never escape.
2. Inputs that used to give a silently wrong answer (a twist squared into overflow, a negative
   certificate bound, a NaN bound, a non-rigid PnP start) are refused or answered right.
3. Magnitudes that make the maths meaningless (depths, scales and intrinsics factors of 1e±300)
   are an IllConditionedError naming the magnitude, not "points are collinear".

Each case failed before the gate (a foreign exception, a warning and a truncated value, an
accepted wrong input, or the wrong diagnosis)."""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import replace

import numpy as np
import pytest

from controllers import (
    camera,
    depth,
    estimation,
    ibvs,
    interaction,
    kinematics,
    lie,
    margin,
    outcome,
)
from controllers.errors import (
    ConfigurationError,
    DegenerateLayoutError,
    IBVSError,
    IllConditionedError,
    InvalidInputError,
    NonFiniteError,
    ShapeMismatchError,
)
from sim.robot_description import (
    ARM_JOINT_NAMES,
    FINGER_JOINT_NAMES,
    HAND_LINK,
    panda_urdf_path,
    share_dir,
)

S = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.12], [0.02, 0.03]])
Z = np.array([1.0, 1.1, 0.9, 1.05, 0.95])
FINGERS = {n: 0.02 for n in FINGER_JOINT_NAMES}


def _kin(**kw):
    args = dict(
        urdf_path=panda_urdf_path(),
        package_dir=share_dir(),
        T_hand_cam=np.eye(4),
        arm_joint_names=ARM_JOINT_NAMES,
        hand_link=HAND_LINK,
        locked_joints=FINGERS,
    )
    args.update(kw)
    return kinematics.PandaKinematics.from_urdf(**args)


KIN = _kin()
Q = KIN.q_mid()
T_CAM = KIN.camera_pose(Q)


def _exploration(**kw):
    """A small exact exploration: 6 views along x of the 5 points S at depths Z."""
    X = Z[:, None] * np.c_[S, np.ones(5)]
    T = np.array([lie.offset_pose(np.eye(4), [0.01 * k, 0, 0], [0, 0, 0]) for k in range(6)])
    P = np.einsum("kji,knj->kni", T[:, :3, :3], X[None] - T[:, None, :3, 3])
    args = dict(T_world_cam=T, m=P[..., :2] / P[..., 2:], s_star=S, focal_px=500.0)
    args.update(kw)
    return estimation.Exploration(**args)


EXP = _exploration()


def _refused(fn, kind=(InvalidInputError, ConfigurationError), match=None):
    """fn raises ``kind`` (a project error, by default an input or configuration error: both
    ValueErrors) and no warning; the message mentioning ``match`` (case-insensitive)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a ComplexWarning (truncation) is a failure
        with pytest.raises(IBVSError) as info:
            fn()
    assert isinstance(info.value, kind), f"{type(info.value).__name__}: {info.value}"
    assert isinstance(info.value, ValueError) or kind is IBVSError
    if match is not None:
        assert match.lower() in str(info.value).lower(), str(info.value)
    return info.value


# --- 1. the converters themselves ------------------------------------------------------------
@pytest.mark.parametrize(
    "x",
    [["1", "2"], "1", np.array(["1.5"]), [True, False], True, np.array([1, "a"], dtype=object),
     np.array([1.0, None], dtype=object), [[1.0, 2.0], [3.0]], {"a": 1}, [1.0, 2j], None],
    ids=["numeric strings", "a string", "str array", "bools", "True", "object str",
         "object None", "ragged", "dict", "complex", "None"],
)  # fmt: skip
def test_as_real_refuses_what_is_not_an_array_of_real_numbers(x):
    _refused(lambda: interaction.as_real(x, "the_name"), match="the_name")


def test_as_real_keeps_real_arrays():
    for x in ([1, 2], (1.5, 2.5), np.arange(3), np.array([1.0, 2.0], dtype=object), 3):
        a = interaction.as_real(x, "x")
        assert a.dtype == float and np.array_equal(a, np.asarray(x, dtype=float))


@pytest.mark.parametrize("v", ["1", True, np.True_, 1j, None, [1.0], np.array([1.0])])
def test_as_real_number_refuses_non_numbers(v):
    _refused(lambda: interaction.as_real_number(v, "the_name"), match="the_name")


@pytest.mark.parametrize("v", [1.5, math.nan, math.inf, "3", True, -1, None, 2.0])
def test_as_integer_refuses_what_is_not_an_integer(v):
    _refused(lambda: interaction.as_integer(v, "the_count", 0), match="the_count")


def test_as_integer_keeps_integers():
    assert interaction.as_integer(np.int64(3), "n", 1) == 3
    assert interaction.as_integer(0, "n", 0) == 0


# --- 1. kinematics -----------------------------------------------------------------------------
def _garbage_urdf():
    import tempfile
    from pathlib import Path

    p = Path(tempfile.mkdtemp()) / "garbage.urdf"
    p.write_text("this is <not a robot")
    return p


KINEMATICS_CASES = {
    "q string": (lambda: KIN.camera_pose("abcdefg"), "q"),
    "q numeric strings": (lambda: KIN.camera_pose(["0"] * 7), "q"),
    "q dict": (lambda: KIN.camera_pose({"a": 1}), "q"),
    "q ragged": (lambda: KIN.camera_jacobian([[0.0] * 7, [0.0]]), "q"),
    "q complex pose": (lambda: KIN.camera_pose(Q + 1j), "complex"),
    "q complex jacobian": (lambda: KIN.camera_jacobian(Q + 0j), "complex"),
    "q complex world jacobian": (lambda: KIN.camera_jacobian_world(Q + 0j), "complex"),
    "q bools": (lambda: KIN.camera_pose([True] * 7), "q"),
    "twist complex": (
        lambda: kinematics.twist_to_joint_velocities(KIN, Q, np.zeros(6) + 0j),
        "complex",
    ),
    "twist strings": (
        lambda: kinematics.twist_to_joint_velocities(KIN, Q, ["0"] * 6),
        "twist",
    ),
    "dt string": (
        lambda: kinematics.twist_to_joint_velocities(KIN, Q, np.zeros(6), dt="0.01"),
        "dt",
    ),
    "dt True": (lambda: kinematics.twist_to_joint_velocities(KIN, Q, np.zeros(6), dt=True), "dt"),
    "dt complex": (
        lambda: kinematics.twist_to_joint_velocities(KIN, Q, np.zeros(6), dt=0.01j),
        "dt",
    ),
    "config not a DLSConfig": (
        lambda: kinematics.twist_to_joint_velocities(KIN, Q, np.zeros(6), "fast"),
        "config",
    ),
    "DLS damping string": (lambda: kinematics.DLSConfig(damping="0.1"), "damping"),
    "DLS damping complex": (lambda: kinematics.DLSConfig(damping=0.1j), "damping"),
    "DLS damping True": (lambda: kinematics.DLSConfig(max_damping=True), "max_damping"),
    "DLS posture strings": (lambda: kinematics.DLSConfig(posture=("0",) * 7), "posture"),
    "DLS clamp string": (lambda: kinematics.DLSConfig(clamp_position_limits="no"), "clamp"),
    "IK tol string": (
        lambda: kinematics.inverse_kinematics(KIN, T_CAM, Q, tol_translation="1e-9"),
        "tol_translation",
    ),
    "IK fractional max_iterations": (
        lambda: kinematics.inverse_kinematics(KIN, T_CAM, Q, max_iterations=1.5),
        "max_iterations",
    ),
    "IK NaN max_iterations": (
        lambda: kinematics.inverse_kinematics(KIN, T_CAM, Q, max_iterations=math.nan),
        "max_iterations",
    ),
    "IK fractional restarts": (
        lambda: kinematics.inverse_kinematics(KIN, T_CAM, Q, restarts=1.5),
        "restarts",
    ),
    "IK negative seed": (lambda: kinematics.inverse_kinematics(KIN, T_CAM, Q, seed=-1), "seed"),
    "IK fractional seed": (lambda: kinematics.inverse_kinematics(KIN, T_CAM, Q, seed=0.5), "seed"),
    "link_poses not names": (lambda: KIN.link_poses(Q, [1]), "link"),
    "link_poses one string": (lambda: KIN.link_poses(Q, HAND_LINK), "link"),
    "within_limits tol string": (lambda: KIN.within_limits(Q, tol="0.1"), "tol"),
    "from_urdf hand_link int": (lambda: _kin(hand_link=5), "hand_link"),
    "from_urdf joint name int": (
        lambda: _kin(arm_joint_names=(*ARM_JOINT_NAMES[:6], 7)),
        "joint",
    ),
    "from_urdf locked string": (
        lambda: _kin(locked_joints={n: "0.02" for n in FINGER_JOINT_NAMES}),
        "locked",
    ),
    "from_urdf locked None": (lambda: _kin(locked_joints=None), "locked_joints"),
    "from_urdf path None": (lambda: _kin(urdf_path=None), "urdf"),
    "from_urdf garbage": (lambda: _kin(urdf_path=_garbage_urdf()), "urdf"),
    "benchmark n=0": (lambda: kinematics.benchmark(KIN, n=0), "n"),
    "benchmark n fractional": (lambda: kinematics.benchmark(KIN, n=1.5), "n"),
    "benchmark negative seed": (lambda: kinematics.benchmark(KIN, n=1, seed=-1), "seed"),
    "offset_pose strings": (lambda: lie.offset_pose(T_CAM, "abc", [0, 0, 0]), "translation"),
    "offset_pose complex": (lambda: lie.offset_pose(T_CAM, [0, 0, 1j], [0, 0, 0]), "complex"),
}


@pytest.mark.parametrize("case", list(KINEMATICS_CASES), ids=list(KINEMATICS_CASES))
def test_kinematics_inputs_go_through_the_gate(case):
    fn, match = KINEMATICS_CASES[case]
    _refused(fn, match=match)


# --- 1. margin, estimation -------------------------------------------------------------------
ANALYSIS_CASES = {
    "margin negative directions": (
        lambda: margin.robustness_margin(S, Z, search_directions=-1),
        "search_directions",
    ),
    "margin fractional directions": (
        lambda: margin.robustness_margin(S, Z, search_directions=1.5),
        "search_directions",
    ),
    "margin fractional refine": (lambda: margin.robustness_margin(S, Z, refine=2.5), "refine"),
    "margin negative seed": (lambda: margin.robustness_margin(S, Z, seed=-1), "seed"),
    "certified margin seed": (lambda: margin.certified_margin(S, Z, seed=-3), "seed"),
    "vertex_signs 0": (lambda: margin.vertex_signs(0), "n"),
    "vertex_signs string": (lambda: margin.vertex_signs("3"), "n"),
    "lyapunov_bound junk": (lambda: margin.lyapunov_bound("abc"), "M"),
    "lyapunov_bound P shape": (lambda: margin.lyapunov_bound(np.ones((4, 3, 3)), np.eye(2)), "P"),
    "certifies strings": (
        lambda: margin.robustness_margin(S, Z, search_directions=1, refine=1).certifies(
            ["0.01"] * 5
        ),
        "bounds",
    ),
    "chi2 alpha 0": (lambda: estimation.chi2_upper_factor(10, 0), "alpha"),
    "chi2 alpha 1": (lambda: estimation.chi2_upper_factor(10, 1.0), "alpha"),
    "chi2 alpha nan": (lambda: estimation.chi2_upper_factor(10, math.nan), "alpha"),
    "chi2 dof fractional": (lambda: estimation.chi2_upper_factor(2.5), "dof"),
    "chi2 dof negative": (lambda: estimation.chi2_upper_factor(-1), "dof"),
    "bound_factor 0": (lambda: estimation.bound_factor(0), "n"),
    "bound_factor alpha": (lambda: estimation.bound_factor(5, 0.0), "alpha"),
    "ratio_bound nan": (lambda: estimation.ratio_bound([math.nan], 1), "rel"),
    "ratio_bound negative": (lambda: estimation.ratio_bound([-0.1], 1), "rel"),
    "ratio_bound strings": (lambda: estimation.ratio_bound(["0.1"], 1), "rel"),
    "certify negative bounds": (lambda: estimation.certify(S, Z, -np.ones(5)), "bounds"),
    "certify NaN bounds": (lambda: estimation.certify(S, Z, np.full(5, math.nan)), "bounds"),
    "certify string bounds": (lambda: estimation.certify(S, Z, ["0.01"] * 5), "bounds"),
    "certify complex bounds": (lambda: estimation.certify(S, Z, np.ones(5) + 0j), "complex"),
    "pnp non-rigid start": (
        lambda: estimation.pnp(S, Z[:, None] * np.c_[S, np.ones(5)], 2 * np.eye(4)),
        "T_init",
    ),
    "pnp negative iterations": (
        lambda: estimation.pnp(S, Z[:, None] * np.c_[S, np.ones(5)], np.eye(4), iterations=-1),
        "iterations",
    ),
    "pnp string points": (lambda: estimation.pnp(S, [["1", "2", "3"]] * 5, np.eye(4)), "X_world"),
    "triangulate negative iterations": (
        lambda: estimation.triangulate(EXP, iterations=-2),
        "iterations",
    ),
    "estimate alpha": (lambda: estimation.estimate_desired_depths(EXP, alpha=2.0), "alpha"),
    "plan string motion": (
        lambda: estimation.ExplorationPlan(max_motion_m="0.05"),
        "max_motion_m",
    ),
    "plan string method": (lambda: estimation.ExplorationPlan(method=1), "method"),
    "plan fractional check_every": (
        lambda: estimation.ExplorationPlan(check_every=1.5),
        "check_every",
    ),
    "plan string check_every": (lambda: estimation.ExplorationPlan(check_every="5"), "check_every"),
    "plan True check_every": (lambda: estimation.ExplorationPlan(check_every=True), "check_every"),
    "plan fractional min_views": (lambda: estimation.ExplorationPlan(min_views=2.5), "min_views"),
    "exploration complex poses": (
        lambda: _exploration(T_world_cam=EXP.T_world_cam + 0j),
        "complex",
    ),
    "exploration complex points": (lambda: _exploration(m=EXP.m + 0j), "complex"),
    "exploration non-rigid poses": (
        lambda: _exploration(T_world_cam=EXP.T_world_cam * 2.0),
        "T_world_cam",
    ),
    "exploration focal -5": (lambda: _exploration(focal_px=-5.0), "focal_px"),
    "exploration focal nan": (lambda: _exploration(focal_px=math.nan), "focal_px"),
    "exploration focal string": (lambda: _exploration(focal_px="500"), "focal_px"),
    "filter string prior": (lambda: estimation.InverseDepthFilter("1.0"), "prior_depth_m"),
    "filter fractional certify_every": (
        lambda: estimation.InverseDepthFilter(1.0, certify_every=1.5),
        "certify_every",
    ),
    "filter alpha": (lambda: estimation.InverseDepthFilter(1.0, alpha=1.5), "alpha"),
    "filter negative process": (lambda: estimation.InverseDepthFilter(1.0, process=-1), "process"),
    "carried points junk": (lambda: estimation.CarriedDepths((("a", "b", "c"),)), "points"),
}


@pytest.mark.parametrize("case", list(ANALYSIS_CASES), ids=list(ANALYSIS_CASES))
def test_margin_and_estimation_inputs_go_through_the_gate(case):
    fn, match = ANALYSIS_CASES[case]
    _refused(fn, match=match)


# --- 1. gains, limits, the law, depth models, the other modules --------------------------------
def _source(fn):
    return depth.CallableSource(fn, "f").initial(S, Z)


LAW_CASES = {
    "ConstantGain True": (lambda: ibvs.ConstantGain(True), "gain"),
    "ConstantGain string": (lambda: ibvs.ConstantGain("1"), "gain"),
    "ConstantGain complex": (lambda: ibvs.ConstantGain(1j), "gain"),
    "AdaptiveGain string": (lambda: ibvs.AdaptiveGain("4", 0.5, 30), "lambda_0"),
    "AdaptiveGain complex": (lambda: ibvs.AdaptiveGain(4, 0.5j, 30), "lambda_inf"),
    "AdaptiveGain True": (lambda: ibvs.AdaptiveGain(4, 0.5, True), "slope"),
    "TwistLimit string": (lambda: ibvs.TwistLimit("1", 1), "max_linear"),
    "TwistLimit complex": (lambda: ibvs.TwistLimit(1, 1j), "max_angular"),
    "TwistLimit True": (lambda: ibvs.TwistLimit(True, 1), "max_linear"),
    "TwistLimit apply strings": (lambda: ibvs.TwistLimit(1, 1).apply(["0"] * 6), "twist"),
    "TwistLimit apply shape": (lambda: ibvs.TwistLimit(1, 1).apply(np.zeros(3)), "twist"),
    "law compute complex": (lambda: ibvs.IBVSLaw(S, Z).compute(S + 0j), "complex"),
    "law compute strings": (lambda: ibvs.IBVSLaw(S, Z).compute(S.astype(str)), "s"),
    "law current complex depths": (
        lambda: ibvs.IBVSLaw(S, Z, choice="current").compute(S, Z + 0j),
        "complex",
    ),
    "depth callable wrong shape": (lambda: _source(lambda s, z: np.ones(3)), "ẑ"),
    "depth callable dict": (lambda: _source(lambda s, z: {"z": 1.0}), "ẑ"),
    "depth callable complex": (lambda: _source(lambda s, z: z + 0j), "complex"),
    "depth callable string": (lambda: _source(lambda s, z: "1"), "ẑ"),
    "planar_depths strings": (lambda: depth.planar_depths(S, ["0", "0", "1"], 1.0), "normal"),
    "plane_normal complex": (lambda: depth.plane_normal(1j, 0.0), "complex"),
    "draw fractional n": (lambda: depth.PerturbedDepth.draw(2.5, 0.1, 0), "n"),
    "intrinsics scaled string": (
        lambda: camera.Intrinsics(500, 500, 320, 240).scaled(fx="1.1"),
        "fx",
    ),
    "project strings": (lambda: camera.project([["1", "2", "3"]]), "points"),
    "project complex": (lambda: camera.project(np.ones((2, 3)) + 0j), "complex"),
    "in_image strings": (lambda: camera.in_image([["1", "2"]], [1.0], 640, 480), "pixels"),
    "in_image fractional width": (lambda: camera.in_image([[1, 2]], [1.0], 640.5, 480), "width"),
    "rotation_angle complex": (lambda: lie.rotation_angle(np.eye(3) + 0j), "complex"),
    "se3_exp numeric strings": (lambda: lie.se3_exp(["0"] * 6), "twist"),
    "se3_exp complex": (lambda: lie.se3_exp(np.zeros(6) + 0j), "complex"),
    "criteria string": (lambda: outcome.OutcomeCriteria(feature_tol_px="0.5"), "feature_tol_px"),
    "criteria fractional dwell": (lambda: outcome.OutcomeCriteria(dwell=2.5), "dwell"),
    "criteria NaN max_iterations": (
        lambda: outcome.OutcomeCriteria(max_iterations=math.nan),
        "max_iterations",
    ),
    "classify complex": (
        lambda: outcome.classify_series(
            *(np.zeros(3) + 0j,) * 5, np.ones(3, bool), outcome.OutcomeCriteria()
        ),
        "complex",
    ),
    "departure strings": (lambda: outcome.departure_iteration(["1", "2"]), "translation"),
    "monitor numeric string": (
        lambda: outcome.update(
            outcome.MonitorState(),
            outcome.MonitorSample(0, "1.0", 0.0, 0.0, 0.0, 1.0, True),
            outcome.OutcomeCriteria(),
        ),
        "feature_error_px",
    ),
    "monitor visible string": (
        lambda: outcome.update(
            outcome.MonitorState(),
            outcome.MonitorSample(0, 1.0, 0.0, 0.0, 0.0, 1.0, "no"),
            outcome.OutcomeCriteria(),
        ),
        "all_visible",
    ),
    "rule without criteria": (lambda: outcome.OutcomeRule(criteria=None), "criteria"),
    "finish fractional iteration": (
        lambda: outcome.finish(outcome.MonitorState(), outcome.Outcome.ERROR, 2.5),
        "iteration",
    ),
    "normalizing map strings": (
        lambda: camera.apply_normalizing_map(
            [["1", "2"]], camera.normalizing_map(np.diag([500.0, 500, 1]))
        ),
        "pixels",
    ),
    "carried depths complex twist": (
        lambda: estimation.CarriedDepths(((0.0, 0.0, 1.0),) * 3).update(
            depth.DepthState(np.ones(3), np.eye(4)),
            depth.DepthInput(S[:3], np.ones(3), np.zeros(6) + 0j, 0.1, 0.0),
        ),
        "complex",
    ),
}


@pytest.mark.parametrize("case", list(LAW_CASES), ids=list(LAW_CASES))
def test_law_depth_and_geometry_inputs_go_through_the_gate(case):
    fn, match = LAW_CASES[case]
    _refused(fn, match=match)


def test_batch_and_paper_inputs_go_through_the_gate():
    from controllers.batch import servo_batch

    K = camera.Intrinsics.from_fovy(45.0, 640, 480)
    X = Z[:, None] * np.c_[S, np.ones(5)]
    crit = outcome.OutcomeCriteria(max_iterations=5)
    kw = dict(lam=1.0, dt=0.1, criteria=crit)
    _refused(lambda: servo_batch(X, Z, np.eye(4), K, 640, 480, **{**kw, "lam": "1"}), match="λ")
    _refused(lambda: servo_batch(X, Z, np.eye(4), K, 640, 480, **{**kw, "dt": True}), match="Δt")
    _refused(lambda: servo_batch(X + 0j, Z, np.eye(4), K, 640, 480, **kw), match="complex")
    _refused(
        lambda: servo_batch(X, Z, np.eye(4), K, 640, 480, **kw, check_every=2.5),
        match="check_every",
    )
    _refused(
        lambda: servo_batch(X, Z, np.eye(4), K, 640, 480, **kw, noise_px=1.0, seeds=[1.5]),
        match="seeds",
    )
    _refused(lambda: servo_batch(X, Z, np.eye(4), "K", 640, 480, **kw), match="intrinsics")


# --- 1. Scenario and RunOptions ----------------------------------------------------------------
def _scenario(**fields):
    from scenarios.core.scenario import Scenario

    X = Z[:, None] * np.c_[S, np.ones(5)]
    fields.setdefault("world", "free_camera")
    return Scenario.from_points("t", fields.pop("points", X), depth.ExactDepth(), **fields)


SCENARIO_CASES = {
    "string period": (lambda: _scenario(control_period="0.02"), "control_period"),
    "True period": (lambda: _scenario(control_period=True), "control_period"),
    "string translations": (lambda: _scenario(initial_translation=("a", "b", "c")), "initial"),
    "numeric string translations": (
        lambda: _scenario(initial_translation=("0", "0", "0.001")),
        "initial_translation",
    ),
    "complex rotation": (lambda: _scenario(initial_rotation=(0, 0, 1j)), "complex"),
    "criteria None": (lambda: _scenario(criteria=None), "criteria"),
    "camera None": (lambda: _scenario(camera=None), "camera"),
    "dls None": (lambda: _scenario(dls=None), "dls"),
    "steps fractional": (lambda: _scenario(steps=10.5), "steps"),
    "hold_convergence string": (lambda: _scenario(hold_convergence="yes"), "hold_convergence"),
    "estimation junk": (lambda: _scenario(estimation="offline"), "estimation"),
    "faults junk": (lambda: _scenario(faults={"drop_rate": 0.1}), "faults"),
    "integrator junk": (lambda: _scenario(integrator=3), "integrator"),
    "complex points": (lambda: _scenario(points=Z[:, None] * np.c_[S, np.ones(5)] + 0j), "complex"),
}


@pytest.mark.parametrize("case", list(SCENARIO_CASES), ids=list(SCENARIO_CASES))
def test_scenario_fields_go_through_the_gate(case):
    fn, match = SCENARIO_CASES[case]
    _refused(fn, IBVSError, match=match)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"sinks": "x"}, "sinks"),
        ({"noise_px": "1"}, "noise"),
        ({"noise_px": True}, "noise"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"steps": 1.5}, "steps"),
        ({"steps": 0}, "steps"),
        ({"image_every": 0}, "image_every"),
        ({"out": 5}, "out"),
        ({"out": ""}, "out"),
        ({"record": "yes"}, "record"),
        ({"quiet": None}, "quiet"),
    ],
)
def test_run_options_are_checked_when_made(kw, match):
    from scenarios.core.plan import RunOptions

    _refused(lambda: RunOptions(**kw), IBVSError, match=match)


def test_valid_run_options_and_scenarios_are_unchanged():
    from pathlib import Path

    from scenarios.core.plan import RunOptions

    opts = RunOptions(out=Path("x"), steps=np.int64(3), seed=2, noise_px=0.5)
    assert opts.steps == 3 and opts.seed == 2 and opts.noise_px == 0.5
    scn = _scenario(steps=12, control_period=0.05, initial_translation=[0, 0, 1e-3])
    assert scn.control_period == 0.05 and scn.initial_translation == (0.0, 0.0, 1e-3)
    assert replace(scn, steps=20).steps == 20


# --- 2. silent wrong answers --------------------------------------------------------------------
def test_a_huge_twist_is_saturated_not_zeroed():
    lim = ibvs.TwistLimit(0.25, 0.6)
    v = np.array([1e300, -2e300, 5e299, 1e299, 0.0, -3e299])
    out, k = lim.apply(v)
    assert np.all(np.isfinite(out)) and 0.0 < k < 1.0
    nl, na = np.linalg.norm(out[:3]), np.linalg.norm(out[3:])
    assert max(nl / 0.25, na / 0.6) == pytest.approx(1.0)
    np.testing.assert_allclose(out / np.linalg.norm(out), (v / 1e300) / np.linalg.norm(v / 1e300))


def test_a_huge_gain_moves_the_camera_at_the_limit():
    law = ibvs.IBVSLaw(S, Z, gain=1e300, limit=ibvs.TwistLimit(0.25, 0.6))
    cmd = law.compute(S + 0.01)
    assert np.all(np.isfinite(cmd.v)) and np.linalg.norm(cmd.v) > 0.1
    ref = ibvs.IBVSLaw(S, Z, gain=1.0).compute(S + 0.01)
    cos = cmd.v @ ref.v / (np.linalg.norm(cmd.v) * np.linalg.norm(ref.v))
    assert cos == pytest.approx(1.0)


def test_a_twist_whose_norm_overflows_is_refused():
    _refused(lambda: ibvs.TwistLimit(1, 1).apply(np.full(6, 1.5e308)), IllConditionedError, "norm")
    _refused(lambda: ibvs.TwistLimit(1, 1).apply(np.r_[np.inf, np.zeros(5)]), NonFiniteError)
    _refused(
        lambda: kinematics.twist_to_joint_velocities(KIN, Q, np.full(6, 1.5e308)),
        IllConditionedError,
        "norm",
    )
    _refused(lambda: ibvs.IBVSLaw(S, Z, gain=1e300).compute(S + 1e10), IllConditionedError)


def test_a_huge_twist_maps_to_finite_joint_velocities_in_its_direction():
    v = np.array([1e308, 0.0, 0.0, 0.0, 0.0, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = kinematics.twist_to_joint_velocities(KIN, Q, v)
    assert np.all(np.isfinite(res.qdot)) and np.all(np.abs(res.qdot) <= KIN.v_max * (1 + 1e-12))
    assert res.velocity_saturated and np.isfinite(res.twist_error)
    a = res.achieved_twist
    assert a[0] > 0 and np.linalg.norm(a[1:]) < 1e-9 * a[0]
    small = kinematics.twist_to_joint_velocities(KIN, Q, v / 1e308 * 10.0)
    np.testing.assert_allclose(res.qdot, small.qdot, rtol=1e-9, atol=1e-12)


def test_negative_or_nan_bounds_never_certify():
    assert not estimation.certify(S, Z, np.full(5, np.inf)).holds  # unbounded: an answer
    _refused(lambda: estimation.certify(S, Z, -np.ones(5)), match="bounds")


def test_nan_rel_sd_and_nan_alpha_are_refused_not_answered():
    _refused(lambda: estimation.ratio_bound([np.nan], 1), NonFiniteError)
    _refused(lambda: estimation.chi2_upper_factor(10, np.nan), match="alpha")
    assert math.isfinite(estimation.chi2_upper_factor(10)) and estimation.bound_factor(6) > 3


# --- 3. the right diagnosis -------------------------------------------------------------------
@pytest.mark.parametrize(
    "fn",
    [
        lambda: depth.ConstantDepth(1e300),
        lambda: depth.ConstantDepth(1e-300),
        lambda: depth.ScaledDepth(1e300),
        lambda: depth.ScaledDepth(1e-300),
        lambda: depth.ExplicitDepth((1e300,) * 5),
        lambda: depth.PlanarDepth(0.1, 0.2, 1e-300),
        lambda: depth.PerturbedDepth((1e300,) * 5),
        lambda: estimation.InverseDepthFilter(1e300),
        lambda: ibvs.IBVSLaw(S, Z * 1e300),
        lambda: ibvs.IBVSLaw(S, Z * 1e-300),
        lambda: ibvs.IBVSLaw(S, Z, choice="current").compute(S, Z * 1e300),
        lambda: ibvs.IBVSLaw(S * 1e-300, Z),
        lambda: camera.Intrinsics(500, 500, 320, 240).scaled(fx=1e300),
        lambda: camera.Intrinsics(500, 500, 320, 240).scaled(cy=1e-300),
        lambda: _scenario(intrinsics_factors=(1e300, 1.0, 1.0, 1.0)),
        lambda: _scenario(intrinsics_factors=(1.0, 1e-300, 1.0, 1.0)),
        lambda: _source(lambda s, z: 1e300 * z),
    ],
    ids=["const 1e300", "const 1e-300", "scale 1e300", "scale 1e-300", "explicit", "plane",
         "perturbed", "filter prior", "law ẑ* 1e300", "law ẑ* 1e-300", "law ẑ(t) 1e300",
         "law s 1e-300", "K̂ fx", "K̂ cy", "scenario fx", "scenario fy", "callable"],
)  # fmt: skip
def test_extreme_magnitudes_are_ill_conditioned_not_collinear(fn):
    err = _refused(fn, IllConditionedError)
    assert "collinear" not in str(err) and re.search(r"e[+-]\d{3}", str(err)), str(err)


def test_a_truly_degenerate_layout_is_still_degenerate():
    line = np.c_[np.linspace(-0.1, 0.1, 3), np.linspace(-0.1, 0.1, 3)]
    _refused(lambda: ibvs.IBVSLaw(line, np.ones(3)), DegenerateLayoutError, "collinear")
    _refused(lambda: ibvs.IBVSLaw(np.full((5, 2), 0.05), Z), DegenerateLayoutError, "coincident")


def test_depths_within_the_range_are_unchanged():
    assert depth.ConstantDepth(1e-9).value == 1e-9 and depth.ScaledDepth(1e9).scale == 1e9
    law = ibvs.IBVSLaw(S, Z * 1e3)
    assert np.all(np.isfinite(law.compute(S + 0.01).v))


def test_shape_errors_of_a_depth_callable_are_shape_errors():
    _refused(lambda: _source(lambda s, z: np.ones(3)), ShapeMismatchError)
    assert np.allclose(_source(lambda s, z: 0.9).z_hat, 0.9)  # a constant broadcasts
