"""The IBVS law: sign conventions (it converges), L̂ choices, gains, saturation."""

import math

import numpy as np
import pytest

from controllers.camera import project
from controllers.errors import ConfigurationError, InvalidInputError, ShapeMismatchError
from controllers.ibvs import (
    AdaptiveGain,
    ConstantGain,
    IBVSLaw,
    InteractionChoice,
    TwistLimit,
)
from controllers.lie import invert, pose_error, se3_exp, transform_points

# target points in the desired camera frame (optical), non-planar
X_STAR = np.array(
    [[-0.1, -0.1, 0.9], [0.12, -0.08, 0.85], [0.1, 0.11, 0.95], [-0.09, 0.1, 0.88], [0.0, 0.0, 0.8]]
)


def servo(law, T_star_c, z_hat_fn, iterations=200, dt=0.1):
    """Free camera: T_star_c is the pose of the current camera in the desired camera frame."""
    for _ in range(iterations):
        s, z = project(transform_points(invert(T_star_c), X_STAR))
        cmd = law.compute(s, z_hat_fn(s, z))
        T_star_c = T_star_c @ se3_exp(cmd.v * dt)
    return T_star_c, cmd


@pytest.mark.parametrize("choice", list(InteractionChoice))
def test_law_converges_with_exact_depths(choice):
    s_star, z_star = project(X_STAR)
    law = IBVSLaw(s_star, z_star, choice=choice, gain=ConstantGain(1.0))
    T0 = se3_exp(np.array([0.02, -0.01, 0.03, 0.02, -0.03, 0.05]))
    T, cmd = servo(law, T0, lambda s, z: z)
    t, r = pose_error(np.eye(4), T)
    assert np.linalg.norm(t) < 1e-6 and np.linalg.norm(r) < 1e-6
    assert np.linalg.norm(cmd.error) < 1e-7


def test_first_step_reduces_error_from_a_pure_translation():
    """Sign smoke: moving the camera +x shifts the points −x; the law commands −x back."""
    s_star, z_star = project(X_STAR)
    law = IBVSLaw(s_star, z_star)
    s, _ = project(transform_points(invert(se3_exp(np.array([0.01, 0, 0, 0, 0, 0]))), X_STAR))
    cmd = law.compute(s)
    assert cmd.v[0] < 0 and abs(cmd.v[0]) > 10 * np.abs(cmd.v[1:3]).max()


def test_desired_choice_uses_precomputed_pinv():
    s_star, z_star = project(X_STAR)
    law = IBVSLaw(s_star, np.full(5, 0.9))
    assert law.interaction_pinv(s_star + 0.01, None) is law.L_star_pinv
    assert not law.L_star_pinv.flags.writeable
    with pytest.raises(InvalidInputError):
        IBVSLaw(s_star, z_star, choice="current").compute(s_star)


def test_adaptive_gain_matches_visp_form():
    g = AdaptiveGain(lambda_0=4.0, lambda_inf=0.4, slope=30.0)
    assert g(0.0) == pytest.approx(4.0)
    assert g(1e6) == pytest.approx(0.4)
    h = 1e-7
    assert (g(h) - g(0.0)) / h == pytest.approx(-30.0, rel=1e-4)
    assert g(0.1) == pytest.approx(3.6 * math.exp(-30 * 0.1 / 3.6) + 0.4)
    with pytest.raises(InvalidInputError):
        AdaptiveGain(0.1, 0.4, 1.0)


def test_saturation_keeps_direction():
    lim = TwistLimit(max_linear=0.1, max_angular=0.2)
    v = np.array([0.3, 0.0, 0.4, 0.1, 0.0, 0.0])
    out, k = lim.apply(v)
    assert k == pytest.approx(0.2)
    assert np.linalg.norm(out[:3]) == pytest.approx(0.1)
    np.testing.assert_allclose(np.cross(out[:3], v[:3]), 0.0, atol=1e-15)
    np.testing.assert_allclose(out / np.linalg.norm(out), v / np.linalg.norm(v))
    small = np.array([0.01, 0, 0, 0, 0.01, 0])
    assert lim.apply(small)[1] == 1.0


def test_bad_configuration():
    s_star, z_star = project(X_STAR)
    with pytest.raises(ConfigurationError, match="unknown interaction matrix"):
        IBVSLaw(s_star, z_star, choice="median")
    with pytest.raises(ShapeMismatchError):
        IBVSLaw(s_star, z_star).compute(s_star[:4])
    with pytest.raises(InvalidInputError):
        ConstantGain(-1.0)
