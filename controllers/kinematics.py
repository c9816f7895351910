"""Panda kinematics for the eye-in-hand camera (Pinocchio): pose, Jacobian, twist → q̇, IK.

Frames and units (see also :mod:`controllers.camera`):

* ``world``: the world frame. ``T_world_base`` places the robot base (``panda_link0``) in it
  (identity by default: the scene puts the base at the world origin).
* ``hand``: the ``panda_hand`` link frame of the URDF.
* ``cam``: the camera **optical** frame (x right, y down, z forward), rigidly attached to the
  hand by ``T_hand_cam`` (pose of cam in hand, 4×4, metres).
* Transforms are named ``T_a_b``: the pose of frame b in frame a (4×4 homogeneous, metres).
* Twists are ``(v, ω)`` (m/s, rad/s) of the camera frame **expressed in the camera optical
  frame** (Pinocchio's ``LOCAL`` frame of the added camera frame; ``WORLD`` would be the
  velocity of the point at the world origin, which is not what IBVS commands).
* ``q`` (rad) and ``q̇`` (rad/s) are 7-vectors ordered as ``arm_joint_names`` (the names are
  the contract; they are mapped to Pinocchio's indices by name, never by position).

This module imports no MuJoCo and nothing from ``sim``: the URDF path, the package dir, the joint
names, the locked finger positions and ``T_hand_cam`` are arguments (the runner passes them from
``sim.robot_description`` and the scene's ``T_HAND_CAM``).

Usage::

    kin = PandaKinematics.from_urdf(urdf_path, package_dir, T_hand_cam, ARM_JOINT_NAMES,
                                    HAND_LINK, {"panda_finger_joint1": 0.02,
                                                "panda_finger_joint2": 0.02})
    T_world_cam = kin.camera_pose(q)
    res = twist_to_joint_velocities(kin, q, twist_cam, DLSConfig(), dt=0.01)
    res.qdot, res.achieved_twist, res.flags ...
    q0 = inverse_kinematics(kin, T_world_cam_desired, q_init)
"""

from __future__ import annotations

import itertools
import math
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pinocchio as pin

from controllers.arrays import readonly, vector_norm
from controllers.errors import (
    ConfigurationError,
    IKConvergenceError,
    IllConditionedError,
    InvalidInputError,
    NonFiniteError,
    ShapeMismatchError,
)
from controllers.interaction import as_integer, as_real, as_real_number
from controllers.lie import as_transform, offset_pose

__all__ = [
    "CAMERA_FRAME_NAME",
    "DLSConfig",
    "IKConvergenceError",
    "JointVelocityResult",
    "PandaKinematics",
    "benchmark",
    "ik_starts",
    "inverse_kinematics",
    "offset_pose",
    "twist_to_joint_velocities",
]

#: Name of the operational frame added to the Pinocchio model for the camera optical frame.
CAMERA_FRAME_NAME = "camera_optical"


# --------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------


def _as_vector(x: object, n: int, name: str) -> np.ndarray:
    a = as_real(x, name)
    if a.shape != (n,):
        raise ShapeMismatchError(f"{name} must have shape ({n},), got {a.shape}")
    if not np.isfinite(a).all():
        raise NonFiniteError(f"{name} holds NaN or inf: {a}")
    return a


# --------------------------------------------------------------------------------------------
# the kinematic model
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PandaKinematics:
    """The Panda arm (fingers locked) with the camera optical frame on the hand, in Pinocchio.

    Build it with :meth:`from_urdf`. Immutable from the outside: the Pinocchio model is private
    and the private ``Data`` is a scratch workspace fully recomputed from ``q`` on every call,
    so results never depend on call order (not thread-safe: one object per thread).

    Attributes:
        arm_joint_names: the 7 arm joint names; the order of every ``q``/``q̇`` and of the
            Jacobian columns.
        pin_q_index: Pinocchio ``q`` index of each name in ``arm_joint_names``.
        q_lower, q_upper: joint position limits from the URDF (rad), ordered as the names.
        v_max: joint velocity limits from the URDF (rad/s), ordered as the names.
        T_hand_cam: pose of the camera optical frame in the hand link frame (4×4, m).
        T_world_base: pose of the robot base (``panda_link0``) in the world (4×4, m).
        locked_joints: the locked (finger) joints and their positions (m for the prismatic
            fingers).
    """

    arm_joint_names: tuple[str, ...]
    pin_q_index: tuple[int, ...]
    q_lower: np.ndarray
    q_upper: np.ndarray
    v_max: np.ndarray
    T_hand_cam: np.ndarray
    T_world_base: np.ndarray
    hand_link: str
    locked_joints: Mapping[str, float]
    _model: pin.Model = field(repr=False)
    _data: pin.Data = field(repr=False)
    _frame_id: int = field(repr=False)
    _perm: np.ndarray | None = field(repr=False)  # names-order -> pinocchio-order, or None
    _T_world_base_se3: pin.SE3 | None = field(repr=False)  # None when identity

    # ---- construction ----------------------------------------------------------------------

    @classmethod
    def from_urdf(
        cls,
        urdf_path: str | Path,
        package_dir: str | Path | Sequence[str | Path],
        T_hand_cam: np.ndarray,
        arm_joint_names: Sequence[str],
        hand_link: str,
        locked_joints: Mapping[str, float],
        T_world_base: np.ndarray | None = None,
    ) -> PandaKinematics:
        """Load the URDF, lock ``locked_joints`` at their positions, add the camera frame.

        Args:
            urdf_path: the Panda URDF.
            package_dir: the folder(s) ``package://`` URIs resolve against (only meshes use
                them; kinematics does not need them, but they are passed for consistency).
            T_hand_cam: pose of the camera optical frame in ``hand_link`` (4×4, m).
            arm_joint_names: the 7 revolute arm joints, in the order the caller uses for q.
            hand_link: the URDF link the camera is attached to (e.g. ``panda_hand``).
            locked_joints: every other joint, name → locked position (e.g. the two fingers).
            T_world_base: pose of the base in the world (4×4); identity when omitted.

        Raises:
            ConfigurationError: missing file, unknown/duplicate joint or link names, joints
                neither arm nor locked, a locked position outside the URDF limits.
            ShapeMismatchError, NonFiniteError, InvalidInputError: a bad transform.
        """
        T_hand_cam = as_transform(T_hand_cam, "T_hand_cam")
        T_wb = np.eye(4) if T_world_base is None else as_transform(T_world_base, "T_world_base")
        if not isinstance(urdf_path, str | os.PathLike):
            raise ConfigurationError(f"urdf_path must be a path, got {urdf_path!r}")
        urdf_path = Path(urdf_path)
        if not urdf_path.is_file():
            raise ConfigurationError(f"URDF not found: {urdf_path}")
        names = _names(arm_joint_names, "arm joint names")
        if len(names) != 7:
            raise ConfigurationError(f"the Panda has 7 arm joints, got {len(names)}: {names}")
        if len(set(names)) != len(names):
            raise ConfigurationError(f"duplicate arm joint names: {names}")
        if not isinstance(hand_link, str):
            raise ConfigurationError(f"hand_link must be a link name (str), got {hand_link!r}")
        if not isinstance(locked_joints, Mapping):
            raise ConfigurationError(
                f"locked_joints must map joint names to positions, got {locked_joints!r}"
            )
        locked = {
            k: as_real_number(v, f"locked position of {k!r}")
            for k, v in zip(_names(locked_joints, "locked joint names"), locked_joints.values())
        }
        if set(locked) & set(names):
            raise ConfigurationError(
                f"joints both arm and locked: {sorted(set(locked) & set(names))}"
            )
        del package_dir  # kinematics needs no meshes; accepted for the runner's uniform call

        try:
            full = pin.buildModelFromUrdf(str(urdf_path))
        except (ValueError, RuntimeError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ConfigurationError(f"the urdf {urdf_path} cannot be read: {first}") from None
        model = _reduced_model(full, names, locked)
        pin_idx = _arm_q_indices(model, names)
        fid = _add_camera_frame(model, hand_link, T_hand_cam)
        idx = np.array(pin_idx)
        lower, upper, vmax = _joint_limits(model, idx)

        identity_perm = pin_idx == list(range(7))
        perm = None if identity_perm else idx
        return cls(
            arm_joint_names=names,
            pin_q_index=tuple(pin_idx),
            q_lower=readonly(lower),
            q_upper=readonly(upper),
            v_max=readonly(vmax),
            T_hand_cam=readonly(T_hand_cam),
            T_world_base=readonly(T_wb),
            hand_link=hand_link,
            locked_joints=MappingProxyType(dict(locked)),
            _model=model,
            _data=model.createData(),
            _frame_id=int(fid),
            _perm=perm,
            _T_world_base_se3=None if np.array_equal(T_wb, np.eye(4)) else pin.SE3(T_wb),
        )

    # ---- basic queries ---------------------------------------------------------------------

    @property
    def nq(self) -> int:
        """Number of configuration variables of the reduced model (7: fingers locked)."""
        return int(self._model.nq)

    def q_index(self, joint_name: str) -> int:
        """Index of ``joint_name`` in this object's ``q`` vectors (= position in the names)."""
        try:
            return self.arm_joint_names.index(joint_name)
        except ValueError:
            raise ConfigurationError(
                f"{joint_name!r} is not an arm joint; arm joints: {self.arm_joint_names}"
            ) from None

    def q_mid(self) -> np.ndarray:
        """Middle of the joint range (rad), ordered as ``arm_joint_names``."""
        return 0.5 * (self.q_lower + self.q_upper)

    def _to_pin(self, q: np.ndarray) -> np.ndarray:
        if self._perm is None:
            return q
        qp = np.empty(7)
        qp[self._perm] = q
        return qp

    def _check_q(self, q: object) -> np.ndarray:
        return _as_vector(q, 7, "q")

    def _camera_se3(self, q_pin: np.ndarray) -> pin.SE3:
        """Pose of the camera in the base frame (SE3) at pinocchio-ordered q."""
        pin.forwardKinematics(self._model, self._data, q_pin)
        return pin.updateFramePlacement(self._model, self._data, self._frame_id)

    def _jacobian_pin(self, q_pin: np.ndarray) -> np.ndarray:
        """6×7 LOCAL Jacobian with columns in arm_joint_names order."""
        J = pin.computeFrameJacobian(self._model, self._data, q_pin, self._frame_id, pin.LOCAL)
        if self._perm is not None:
            return J[:, self._perm]
        return np.array(J)

    # ---- public kinematics -----------------------------------------------------------------

    def camera_pose(self, q: np.ndarray) -> np.ndarray:
        """T_world_cam (4×4, m): pose of the camera optical frame in the world at ``q`` (rad)."""
        M = self._camera_se3(self._to_pin(self._check_q(q)))
        if self._T_world_base_se3 is not None:
            M = self._T_world_base_se3 * M
        return np.array(M.homogeneous)

    def hand_pose(self, q: np.ndarray) -> np.ndarray:
        """T_world_hand (4×4, m): pose of the hand link in the world at ``q`` (rad)."""
        return self.camera_pose(q) @ np.linalg.inv(self.T_hand_cam)

    def link_poses(self, q: np.ndarray, links: Sequence[str]) -> dict[str, np.ndarray]:
        """T_world_link (4×4, m) of the named URDF links at ``q`` (for drawing the robot)."""
        qp = self._to_pin(self._check_q(q))
        names = _names(links, "links")
        pin.framesForwardKinematics(self._model, self._data, qp)
        out = {}
        for name in names:
            if not self._model.existFrame(name):
                raise ConfigurationError(f"no link {name!r} in the model")
            M = self._data.oMf[self._model.getFrameId(name)]
            if self._T_world_base_se3 is not None:
                M = self._T_world_base_se3 * M
            out[name] = np.array(M.homogeneous)
        return out

    def camera_jacobian(self, q: np.ndarray) -> np.ndarray:
        """6×7 Jacobian of the camera in its own optical frame (Pinocchio LOCAL).

        ``J(q) @ q̇`` is the camera twist ``[v; ω]`` (m/s; rad/s) expressed in the optical
        frame, for ``q̇`` (rad/s) ordered as ``arm_joint_names``.
        """
        return self._jacobian_pin(self._to_pin(self._check_q(q)))

    def camera_jacobian_world(self, q: np.ndarray) -> np.ndarray:
        """6×7 Pinocchio WORLD Jacobian of the camera frame (base frame axes; linear part is the
        velocity of the point at the base origin). Provided for comparison only: it is **not**
        the camera twist IBVS commands."""
        qp = self._to_pin(self._check_q(q))
        J = pin.computeFrameJacobian(self._model, self._data, qp, self._frame_id, pin.WORLD)
        return J[:, self._perm] if self._perm is not None else np.array(J)

    def within_limits(self, q: np.ndarray, tol: float = 0.0) -> bool:
        """True when every joint of ``q`` (rad) is within its URDF limits (± ``tol`` rad)."""
        q = self._check_q(q)
        tol = as_real_number(tol, "tol")
        if not (math.isfinite(tol) and tol >= 0):
            raise InvalidInputError(f"tol must be finite and ≥ 0 rad, got {tol}")
        return bool(np.all(q >= self.q_lower - tol) and np.all(q <= self.q_upper + tol))


# --------------------------------------------------------------------------------------------
# twist → joint velocities
# --------------------------------------------------------------------------------------------


def _names(names: object, what: str) -> tuple[str, ...]:
    """A sequence of names (str) as a tuple: one bare string is not a sequence of names."""
    try:
        if isinstance(names, str | bytes):
            raise TypeError
        out = tuple(names)
    except TypeError:
        raise ConfigurationError(f"{what} must be a sequence of names, got {names!r}") from None
    bad = [n for n in out if not isinstance(n, str)]
    if bad:
        raise ConfigurationError(f"{what} must be strings, got {bad!r}")
    return out


def _reduced_model(full: pin.Model, names: tuple[str, ...], locked: dict[str, float]):
    """The URDF model with the ``locked`` joints fixed at their positions (checked against the
    URDF: every joint is an arm joint or a locked one, locked positions within limits)."""
    full_names = list(full.names)
    for n in (*names, *locked):
        if n not in full_names:
            raise ConfigurationError(f"joint {n!r} is not in the URDF (joints: {full_names[1:]})")
    unknown = [n for n in full_names[1:] if n not in names and n not in locked]
    if unknown:
        raise ConfigurationError(f"URDF joints {unknown} are neither arm joints nor locked joints")
    q_ref = pin.neutral(full)
    lock_ids = []
    for n, val in locked.items():
        jid = full.getJointId(n)
        j = full.joints[jid]
        if j.nq != 1:
            raise ConfigurationError(f"locked joint {n!r} has nq={j.nq}; only 1-DoF supported")
        lo, hi = full.lowerPositionLimit[j.idx_q], full.upperPositionLimit[j.idx_q]
        if not (math.isfinite(val) and lo - 1e-12 <= val <= hi + 1e-12):
            raise ConfigurationError(
                f"locked position of {n!r} = {val} is outside its URDF limits [{lo}, {hi}]"
            )
        q_ref[j.idx_q] = val
        lock_ids.append(jid)
    model = pin.buildReducedModel(full, lock_ids, q_ref) if lock_ids else full
    if model.nq != 7 or model.nv != 7:
        raise ConfigurationError(f"reduced model has nq={model.nq}, nv={model.nv}; expected 7")
    return model


def _arm_q_indices(model: pin.Model, names: tuple[str, ...]) -> list[int]:
    """Pinocchio's q index of each arm joint, in the caller's order (1-DoF joints only)."""
    out = []
    for n in names:
        j = model.joints[model.getJointId(n)]
        if j.nq != 1 or j.nv != 1:
            raise ConfigurationError(f"arm joint {n!r} is not a 1-DoF joint (nq={j.nq})")
        out.append(int(j.idx_q))
    return out


def _add_camera_frame(model: pin.Model, hand_link: str, T_hand_cam: np.ndarray) -> int:
    """Add the camera's optical frame, rigidly on ``hand_link``; its frame id."""
    if not model.existFrame(hand_link):
        raise ConfigurationError(f"link {hand_link!r} is not a frame of the URDF model")
    hid = model.getFrameId(hand_link)
    hand = model.frames[hid]
    placement = hand.placement * pin.SE3(T_hand_cam)
    frame = pin.Frame(CAMERA_FRAME_NAME, hand.parentJoint, hid, placement, pin.FrameType.OP_FRAME)
    return int(model.addFrame(frame))


def _joint_limits(model: pin.Model, idx: np.ndarray):
    """(lower, upper, v_max) of the arm joints from the URDF, checked finite and ordered."""
    lower = model.lowerPositionLimit[idx]
    upper = model.upperPositionLimit[idx]
    vmax = model.velocityLimit[idx]
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower < upper)):
        raise ConfigurationError(f"bad URDF position limits: lower={lower}, upper={upper}")
    if not (np.all(np.isfinite(vmax)) and np.all(vmax > 0)):
        raise ConfigurationError(f"bad URDF velocity limits: {vmax}")
    return lower, upper, vmax


@dataclass(frozen=True)
class DLSConfig:
    """Gains and limits of :func:`twist_to_joint_velocities`.

    Damping (adaptive, Nakamura & Hanafusa 1986 / Maciejewski & Klein 1988 / Chiaverini 1997):
    with σ_min the smallest singular value of the 6×7 LOCAL Jacobian (mixed units: m/rad for
    the linear rows, 1 for the angular ones)::

        ρ² = damping²                                          if σ_min ≥ sigma_threshold
        ρ² = damping² + (1 − (σ_min/sigma_threshold)²)·max_damping²   otherwise

    Attributes:
        damping: constant damping ρ₀ (≥ 0). 0 gives the exact pseudo-inverse away from
            singularities.
        max_damping: extra damping reached at σ_min = 0 (≥ 0).
        sigma_threshold: σ_min below which the adaptive damping acts and the result is flagged
            ``singular`` (> 0).
        velocity_limit_fraction: fraction (0, 1] of the URDF joint velocity limits allowed; q̇
            is scaled uniformly (direction kept) to respect them.
        joint_limit_margin: width (rad) of the zone inside each joint limit where the
            null-space avoidance acts and ``near_joint_limit`` is flagged (≥ 0).
        joint_limit_gain: gain (1/s) of the null-space push out of the margin zone (≥ 0).
        posture_gain: gain (1/s) of an optional null-space attraction to ``posture`` (≥ 0).
        posture: optional rest posture (rad, 7, ordered as arm_joint_names); None: mid-range.
        clamp_position_limits: with ``dt`` given, clamp per joint so that q + q̇·dt stays
            within the limits (reported as ``position_clamped``; this changes the direction).
    """

    damping: float = 0.0
    max_damping: float = 0.05
    sigma_threshold: float = 0.05
    velocity_limit_fraction: float = 1.0
    joint_limit_margin: float = 0.1
    joint_limit_gain: float = 2.0
    posture_gain: float = 0.0
    posture: tuple[float, ...] | None = None
    clamp_position_limits: bool = True

    def __post_init__(self) -> None:
        vals = {
            "damping": self.damping,
            "max_damping": self.max_damping,
            "sigma_threshold": self.sigma_threshold,
            "velocity_limit_fraction": self.velocity_limit_fraction,
            "joint_limit_margin": self.joint_limit_margin,
            "joint_limit_gain": self.joint_limit_gain,
            "posture_gain": self.posture_gain,
        }
        for k, v in vals.items():
            v = as_real_number(v, f"DLSConfig.{k}")
            if not math.isfinite(v):
                raise ConfigurationError(f"DLSConfig.{k} must be finite, got {v}")
            if v < 0:
                raise ConfigurationError(f"DLSConfig.{k} must be >= 0, got {v}")
            object.__setattr__(self, k, v)
        if self.sigma_threshold <= 0:
            raise ConfigurationError(
                f"DLSConfig.sigma_threshold must be > 0, got {self.sigma_threshold}"
            )
        if not (0.0 < self.velocity_limit_fraction <= 1.0):
            raise ConfigurationError(
                "DLSConfig.velocity_limit_fraction must be in (0, 1], got "
                f"{self.velocity_limit_fraction}"
            )
        if not isinstance(self.clamp_position_limits, bool | np.bool_):
            raise ConfigurationError(
                "DLSConfig.clamp_position_limits must be True or False, got "
                f"{self.clamp_position_limits!r}"
            )
        if self.posture is not None:
            p = as_real(self.posture, "DLSConfig.posture")
            if p.shape != (7,) or not np.all(np.isfinite(p)):
                raise ConfigurationError(f"DLSConfig.posture must be 7 finite angles, got {p}")
            object.__setattr__(self, "posture", tuple(p.tolist()))


@dataclass(frozen=True)
class JointVelocityResult:
    """Output of :func:`twist_to_joint_velocities` (arrays are read-only).

    Attributes:
        qdot: joint velocities (rad/s, 7, ordered as ``arm_joint_names``) to command.
        achieved_twist: ``J(q) @ qdot`` = the camera twist (v m/s, ω rad/s) in the optical
            frame that ``qdot`` actually produces (differs from the request when damped,
            scaled or clamped).
        requested_twist: the input twist (optical frame).
        sigma_min: smallest singular value of J (mixed units, see :class:`DLSConfig`).
        damping: the ρ actually used (ρ² = damping² + adaptive term).
        velocity_scale: uniform factor (0, 1] applied to the task velocity (DLS solution) to
            respect the velocity limits.
        null_space_scale: factor [0, 1] applied to the null-space (limit avoidance/posture)
            velocity so that the sum stays within the velocity limits.
        velocity_saturated: the velocity limits scaled q̇ down (scale < 1).
        near_joint_limit: a joint is within ``joint_limit_margin`` of a limit.
        position_clamped: a joint was clamped so that q + q̇·dt stays within its limits.
        singular: σ_min < ``sigma_threshold`` (adaptive damping active).
    """

    qdot: np.ndarray
    achieved_twist: np.ndarray
    requested_twist: np.ndarray
    sigma_min: float
    damping: float
    velocity_scale: float
    null_space_scale: float
    velocity_saturated: bool
    near_joint_limit: bool
    position_clamped: bool
    singular: bool

    @property
    def twist_error(self) -> float:
        """‖achieved − requested‖ / max(‖requested‖, 1e-12) (relative, mixed units)."""
        n = vector_norm(self.requested_twist)
        return vector_norm(self.achieved_twist - self.requested_twist) / max(n, 1e-12)


def _dls_solve(
    J: np.ndarray, twist: np.ndarray, cfg: DLSConfig
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """DLS via the SVD: q̇ = Σ σᵢ/(σᵢ²+ρ²)(uᵢᵀv) vᵢ. Returns (q̇, null basis 7×k, σ_min, ρ)."""
    U, s, Vt = np.linalg.svd(J, full_matrices=True)  # J = U diag(s) Vt[:6]
    sigma_min = float(s[-1])
    rho2 = cfg.damping * cfg.damping
    if sigma_min < cfg.sigma_threshold:
        r = sigma_min / cfg.sigma_threshold
        rho2 += (1.0 - r * r) * cfg.max_damping * cfg.max_damping
    if rho2 == 0.0:
        ok = s > 1e-12
        gain = np.where(ok, 1.0 / np.where(ok, s, 1.0), 0.0)
    else:
        gain = s / (s * s + rho2)
    qdot = Vt[:6].T @ (gain * (U.T @ twist))
    return qdot, Vt[6:].T, sigma_min, math.sqrt(rho2)


#: twists with a larger entry are solved in units of that entry (no overflow in Uᵀv)
_TWIST_PLAIN = 1e150


def _twist_unit(v: np.ndarray) -> float:
    """1 for an ordinary twist; the largest |entry| of a huge one (the DLS map is linear, so it
    is solved for v / c). A twist whose norm exceeds double precision is refused."""
    m = float(np.max(np.abs(v)))
    if m <= _TWIST_PLAIN:
        return 1.0
    if math.isinf(vector_norm(v)):
        raise IllConditionedError(
            f"the twist's norm overflows double precision (largest entry {m:.3g}): no joint "
            "velocities can be computed (a gain or a twist in the wrong units?)"
        )
    return m


def _add_null_space(kin, q, qdot, null, zones, vlim, cfg: DLSConfig):
    """The secondary task in the exact null space of J (push out of the joint-limit margin
    zone, optional posture), added only within the velocity budget the primary task leaves:
    (q̇ + k·N q̇₀, k)."""
    below, above = zones
    lo, hi, m = kin.q_lower, kin.q_upper, cfg.joint_limit_margin
    q0 = np.zeros(7)
    if (below.any() or above.any()) and cfg.joint_limit_gain > 0.0:
        q0 = np.where(below, (lo + m) - q, q0)
        q0 = np.where(above, (hi - m) - q, q0)
        q0 *= cfg.joint_limit_gain
    if cfg.posture_gain > 0.0:
        target = kin.q_mid() if cfg.posture is None else np.asarray(cfg.posture)
        q0 = q0 + cfg.posture_gain * (target - q)
    qn = null @ (null.T @ q0)
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(qn > 0, (vlim - qdot) / qn, np.where(qn < 0, (-vlim - qdot) / qn, 1.0))
    k = float(np.clip(np.min(room), 0.0, 1.0))
    return qdot + k * qn, k


def twist_to_joint_velocities(
    kin: PandaKinematics,
    q: np.ndarray,
    twist_cam: np.ndarray,
    config: DLSConfig | None = None,
    dt: float | None = None,
) -> JointVelocityResult:
    """Map a camera twist to joint velocities by adaptive damped least squares.

    ``q̇ = Jᵀ(JJᵀ + ρ²I)⁻¹ v + N q̇₀``, with J the 6×7 LOCAL camera Jacobian, v = (v, ω) the
    requested twist of the camera **in its optical frame** (m/s, rad/s), ρ adaptive (see
    :class:`DLSConfig`), N the projector onto the exact null space of J (so the secondary task
    never disturbs the twist) and q̇₀ a joint-limit avoidance (+ optional posture) velocity.
    The task part is scaled uniformly to the joint velocity limits (direction kept), the
    null-space part is added within the remaining budget, and, when ``dt``
    (s) is given and ``clamp_position_limits`` is set, clamped per joint so that q + q̇·dt
    stays within the joint limits (reported).

    Args:
        kin: the kinematic model.
        q: joint positions (rad, 7, ordered as ``kin.arm_joint_names``).
        twist_cam: requested camera twist (6,) = (v, ω) in the optical frame.
        config: gains and limits; defaults to ``DLSConfig()``.
        dt: control period (s) for the position-limit clamp; None: no clamp.
    """
    cfg = DLSConfig() if config is None else config
    if not isinstance(cfg, DLSConfig):
        raise ConfigurationError(f"config must be a DLSConfig, got {cfg!r}")
    q = kin._check_q(q)
    v = _as_vector(twist_cam, 6, "twist_cam")
    if dt is not None:
        dt = as_real_number(dt, "dt")
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidInputError(f"dt must be a finite positive number of seconds, got {dt}")
    c = _twist_unit(v)

    J = kin._jacobian_pin(kin._to_pin(q))
    qdot, null, sigma_min, rho = _dls_solve(J, v if c == 1.0 else v / c, cfg)

    lo, hi = kin.q_lower, kin.q_upper
    m = cfg.joint_limit_margin
    below = q < lo + m
    above = q > hi - m
    near = bool(below.any() or above.any())

    # primary task: uniform scaling to the velocity limits (keeps the direction)
    # (a huge twist was solved in units of c, the map being linear: scaled back without overflow)
    vlim = cfg.velocity_limit_fraction * kin.v_max
    ratio_c = float(np.max(np.abs(qdot) / vlim))
    ratio = ratio_c * c
    scale = 1.0 if ratio <= 1.0 else 1.0 / ratio
    if ratio > 1.0:
        qdot = qdot * scale if c == 1.0 else qdot / ratio_c
    elif c != 1.0:
        qdot = qdot * c

    null_scale = 1.0
    if near or cfg.posture_gain > 0.0:
        qdot, null_scale = _add_null_space(kin, q, qdot, null, (below, above), vlim, cfg)

    clamped = False
    if dt is not None and cfg.clamp_position_limits:
        q_next = q + qdot * dt
        if np.any(q_next > hi) or np.any(q_next < lo):
            qdot = np.clip(qdot, np.minimum((lo - q) / dt, 0.0), np.maximum((hi - q) / dt, 0.0))
            clamped = True

    qdot = readonly(qdot)
    return JointVelocityResult(
        qdot=qdot,
        achieved_twist=readonly(J @ qdot),
        requested_twist=readonly(v),
        sigma_min=sigma_min,
        damping=rho,
        velocity_scale=scale,
        null_space_scale=null_scale,
        velocity_saturated=scale < 1.0,
        near_joint_limit=near,
        position_clamped=clamped,
        singular=sigma_min < cfg.sigma_threshold,
    )


# --------------------------------------------------------------------------------------------
# poses, errors, inverse kinematics
# --------------------------------------------------------------------------------------------


def inverse_kinematics(
    kin: PandaKinematics,
    T_world_cam_desired: np.ndarray,
    q_init: np.ndarray,
    *,
    tol_translation: float = 1e-9,
    tol_rotation: float = 1e-9,
    max_iterations: int = 200,
    restarts: int = 8,
    seed: int = 0,
) -> np.ndarray:
    """Joint positions (rad, 7, ordered as the names) putting the camera at a pose.

    Damped Gauss–Newton on the SE(3) error e = log6(T_cam(q)⁻¹ T_world_cam_desired) (twist in
    the current optical frame), with joint limits enforced by clipping each step. Starts from
    ``q_init``; when that attempt stalls (e.g. at a joint limit) it retries from up to
    ``restarts`` other starts, made one at a time (:func:`ik_starts`: the middle of the joint
    ranges, then configurations drawn within the limits, deterministic under ``seed``). The
    returned q is within the URDF limits.

    Raises:
        IKConvergenceError: no attempt reached ``tol_translation`` (m) and ``tol_rotation``
            (rad); carries the best residual and configuration.
    """
    T_des = as_transform(T_world_cam_desired, "T_world_cam_desired")
    q0 = kin._check_q(q_init)
    tol_translation = as_real_number(tol_translation, "tol_translation")
    tol_rotation = as_real_number(tol_rotation, "tol_rotation")
    if not (tol_translation > 0 and tol_rotation > 0):
        raise InvalidInputError(f"IK tolerances must be > 0, got {tol_translation}, {tol_rotation}")
    max_iterations = as_integer(max_iterations, "IK max_iterations", 1)
    restarts = as_integer(restarts, "IK restarts", 0)
    seed = as_integer(seed, "IK seed", 0)
    M_des = pin.SE3(T_des)
    if kin._T_world_base_se3 is not None:
        M_des = kin._T_world_base_se3.actInv(M_des)  # desired pose in the base frame
    lo, hi = kin.q_lower, kin.q_upper

    best: tuple[float, np.ndarray, tuple[float, float]] | None = None
    attempts = 0
    for start in ik_starts(kin, q0, restarts, seed):
        attempts += 1
        q = start.copy()
        lam = 1e-6
        err = _ik_error(kin, q, M_des)
        cost = _ik_cost(err)
        for _ in range(max_iterations):
            et, er = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
            if et < tol_translation and er < tol_rotation:
                return q
            qp = kin._to_pin(q)
            M = kin._camera_se3(qp)
            iMd = M.actInv(M_des)
            J = pin.Jlog6(iMd.inverse()) @ kin._jacobian_pin(qp)
            A = J @ J.T + lam * np.eye(6)
            dq = J.T @ np.linalg.solve(A, err)
            q_new = np.clip(q + dq, lo, hi)
            err_new = _ik_error(kin, q_new, M_des)
            cost_new = _ik_cost(err_new)
            if cost_new < cost:
                q, err, cost = q_new, err_new, cost_new
                lam = max(lam * 0.3, 1e-12)
            else:
                lam *= 10.0
                if lam > 1e4:
                    break  # stalled (joint limit or unreachable)
        et, er = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
        if et < tol_translation and er < tol_rotation:
            return q
        if best is None or cost < best[0]:
            best = (cost, q, (et, er))
    assert best is not None
    raise IKConvergenceError(
        f"inverse kinematics did not reach the camera pose within {tol_translation:g} m / "
        f"{tol_rotation:g} rad after {attempts} attempts of {max_iterations} iterations; "
        f"best residual {best[2][0]:.3g} m / {best[2][1]:.3g} rad (pose unreachable or blocked "
        "by joint limits)",
        residual=best[2],
        q_best=readonly(best[1]),
    )


def ik_starts(kin: PandaKinematics, q_init, restarts: int, seed: int) -> Iterator[np.ndarray]:
    """The starts of :func:`inverse_kinematics`, made lazily (``restarts`` may be huge): q_init
    clipped into the limits, then ``restarts`` others that differ from it and from each other —
    the middle of the joint ranges first (far from every limit, where a start at a limit
    stalls the clipped steps), then configurations drawn uniformly within the limits from
    ``default_rng(seed)``."""
    q0 = np.clip(kin._check_q(q_init), kin.q_lower, kin.q_upper)
    restarts = as_integer(restarts, "IK restarts", 0)
    yield q0
    mid = kin.q_mid()
    rng = np.random.default_rng(as_integer(seed, "IK seed", 0))
    others = itertools.chain(
        [mid], (rng.uniform(kin.q_lower, kin.q_upper) for _ in itertools.count())
    )
    made = 0
    for q in others:
        if made == restarts:
            return
        if np.array_equal(q, q0):
            continue
        made += 1
        yield q


def _ik_error(kin: PandaKinematics, q: np.ndarray, M_des: pin.SE3) -> np.ndarray:
    M = kin._camera_se3(kin._to_pin(q))
    return pin.log6(M.actInv(M_des)).vector


def _ik_cost(err: np.ndarray) -> float:
    return float(err @ err)


# --------------------------------------------------------------------------------------------
# benchmark
# --------------------------------------------------------------------------------------------


def benchmark(kin: PandaKinematics, n: int = 2000, seed: int = 0) -> dict[str, float]:
    """Mean cost per call (µs) of the Jacobian alone, the camera pose, and Jacobian + DLS
    (:func:`twist_to_joint_velocities` with ``dt``), on random configurations and twists."""
    n = as_integer(n, "benchmark n (calls)", 1)
    rng = np.random.default_rng(as_integer(seed, "benchmark seed", 0))
    qs = rng.uniform(kin.q_lower, kin.q_upper, size=(n, 7))
    vs = rng.normal(scale=0.05, size=(n, 6))
    cfg = DLSConfig()
    out: dict[str, float] = {}
    t = time.perf_counter()
    for q in qs:
        kin.camera_jacobian(q)
    out["jacobian_us"] = (time.perf_counter() - t) / n * 1e6
    t = time.perf_counter()
    for q in qs:
        kin.camera_pose(q)
    out["camera_pose_us"] = (time.perf_counter() - t) / n * 1e6
    t = time.perf_counter()
    for q, v in zip(qs, vs):
        twist_to_joint_velocities(kin, q, v, cfg, dt=0.01)
    out["jacobian_plus_dls_us"] = (time.perf_counter() - t) / n * 1e6
    return out
