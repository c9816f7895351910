"""The paper's free-flying camera (section IV-C): a world with no physics, pure numpy.

n points X_i fixed in the world, a pinhole camera (K, W×H) whose pose T_world_cam is moved by
the body twist v = (ν, ω) (optical frame) held for one period Δt::

    T ← T · exp(Δt v^)                  integrator "exp" (exact for a constant twist)
    T ← trnorm(T · (I + Δt v^))         integrator "first_order" (Corke's SE3.Delta update)

It is a :class:`controllers.rig.CameraRig`: the servo loop drives it exactly as it drives the
Panda. It knows nothing of IBVS. Projection and visibility are the house's
(:func:`controllers.camera.project_to_pixels`, :func:`controllers.camera.in_image`, margin 0:
ideal points).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.arrays import readonly
from controllers.camera import Intrinsics, in_image, project_to_pixels
from controllers.errors import ConfigurationError, InvalidInputError, ShapeMismatchError
from controllers.lie import as_transform, se3_exp, skew
from controllers.rig import Frame, RigCommand

INTEGRATORS = ("exp", "first_order")


def trnorm(T: np.ndarray) -> np.ndarray:
    """Re-orthonormalise a pose as Corke's spatialmath ``trnorm``: n = o × a, o = a × n, unit
    columns (n, o, a), translation kept."""
    o, a = T[:3, 1], T[:3, 2]
    n = np.cross(o, a)
    o = np.cross(a, n)
    out = T.copy()
    out[:3, 0] = n / np.linalg.norm(n)
    out[:3, 1] = o / np.linalg.norm(o)
    out[:3, 2] = a / np.linalg.norm(a)
    return out


def first_order_step(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """trnorm(T · (I + ξ^)) for a twist increment ξ = Δt v (the toolbox's ``T @ SE3.Delta``)."""
    D = np.eye(4)
    D[:3, :3] += skew(xi[3:])
    D[:3, 3] = xi[:3]
    return trnorm(T @ D)


class FreeCamera:
    """A free-flying pinhole camera looking at fixed points (see the module docstring).

    ``points_world`` (n ≥ 3, 3) in metres; ``intrinsics`` K; image ``width`` × ``height``;
    ``control_period`` Δt (s); ``integrator`` "exp" or "first_order".
    """

    def __init__(
        self,
        points_world: np.ndarray,
        intrinsics: Intrinsics,
        width: int,
        height: int,
        control_period: float,
        integrator: str = "exp",
    ) -> None:
        X = np.array(points_world, dtype=float)
        if X.ndim != 2 or X.shape[1] != 3 or X.shape[0] < 3:
            raise ShapeMismatchError(f"points_world must be (n ≥ 3, 3), got {X.shape}")
        if not np.all(np.isfinite(X)):
            raise InvalidInputError("points_world holds NaN or inf")
        if not isinstance(intrinsics, Intrinsics):
            raise ConfigurationError(f"intrinsics must be an Intrinsics, got {intrinsics!r}")
        if int(width) <= 0 or int(height) <= 0:
            raise InvalidInputError(f"image size must be positive, got {width}×{height}")
        if not (math.isfinite(control_period) and control_period > 0):
            raise InvalidInputError(
                f"control period Δt must be finite and > 0, got {control_period}"
            )
        if integrator not in INTEGRATORS:
            raise ConfigurationError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        self.points_world = readonly(X)
        self.intrinsics = intrinsics
        self.width, self.height = int(width), int(height)
        self.control_period = float(control_period)
        self.integrator = integrator
        self._K = intrinsics.K
        self._T = np.eye(4)
        self._time = 0.0

    def _frame(self) -> Frame:
        T = self._T
        P = (self.points_world - T[:3, 3]) @ T[:3, :3]
        pixels, Z = project_to_pixels(P, self._K)
        visible = in_image(pixels, Z, self.width, self.height)
        return Frame(self._time, T, P, pixels, visible)  # T is never changed in place

    def reset(self, T_world_cam: np.ndarray, image: bool = False) -> Frame:
        """Put the camera at ``T_world_cam`` (optical frame), time 0."""
        if image:
            raise ConfigurationError("the free-flying camera renders no image: use IdealSensor")
        self._T = as_transform(T_world_cam, "T_world_cam")
        self._time = 0.0
        return self._frame()

    def plan(self, frame: Frame, twist: np.ndarray) -> RigCommand:
        """A free camera does what it is told: the achieved twist is the requested one."""
        return RigCommand(twist, twist)

    def advance(self, command: RigCommand, image: bool = False) -> Frame:
        xi = self.control_period * np.asarray(command.achieved, dtype=float)
        if self.integrator == "exp":
            self._T = self._T @ se3_exp(xi)
        else:
            self._T = first_order_step(self._T, xi)
        self._time += self.control_period
        return self._frame()

    def close(self) -> None:
        pass
