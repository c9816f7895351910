"""The feature-sensor seam: how the servo loop gets the image points s.

A sensor teaches the desired points once, carefully (noise-free: the desired image is taken
at the desired pose and never re-measured), then measures the current points every step::

    taught = sensor.teach(frame_at_desired_pose)          # Measurement: p* (pixels)
    m = sensor.measure(frame, previous, rng)              # Measurement: p(t), seen

``previous`` is the sensor's last :class:`Measurement` (the taught one at the first step): a
tracker keeps its state in ``Measurement.memo`` and gets it back, so a sensor holds none
itself. Random faults draw from the explicit ``rng``.

Sensors here: :class:`IdealSensor` (the exact projection the rig computes) and
:class:`NoisySensor` (any sensor plus Gaussian pixel noise σ, seeded). The rendered-dot sensor
(OpenCV on the wrist image) is :class:`sim.dot_sensor.DotSensor`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from controllers.errors import InvalidInputError
from controllers.interaction import as_integer, as_real_number
from controllers.rig import Frame, check_joint_speed_limit


@dataclass(frozen=True, eq=False)
class Measurement:
    """Image points of one frame: pixels (n, 2) (NaN where not seen), seen (n,) bool, the
    sensor's own tracking state ``memo`` (opaque to the loop) and ``events``: what a fault
    injector did at this frame (for the recording)."""

    pixels: np.ndarray
    seen: np.ndarray
    memo: Any = None
    events: tuple[str, ...] = ()

    @property
    def complete(self) -> bool:
        return bool(self.seen.all())


@runtime_checkable
class FeatureSensor(Protocol):
    """Teaches s* and measures s (see the module docstring)."""

    needs_image: bool

    def teach(self, frame: Frame) -> Measurement: ...

    def measure(
        self, frame: Frame, previous: Measurement, rng: np.random.Generator
    ) -> Measurement: ...


@dataclass(frozen=True)
class IdealSensor:
    """The exact projection p = K m of the true points (no rendering, no noise)."""

    needs_image: ClassVar[bool] = False

    def teach(self, frame: Frame) -> Measurement:
        return self.measure(frame, None, None)

    def measure(self, frame: Frame, previous, rng) -> Measurement:
        seen = np.asarray(frame.in_view, dtype=bool)
        pixels = np.where(seen[:, None], frame.pixels, np.nan)
        return Measurement(pixels, seen)


#: the largest pixel length (a noise σ, an outlier offset) accepted: beyond it no pixel means
#: anything
MAX_PIXEL_LENGTH = 1e4


def check_pixel_length(value, name: str) -> float:
    """A length in the image (px) named ``name``: a real number, finite, ≥ 0 and at most
    MAX_PIXEL_LENGTH; InvalidInputError otherwise."""
    px = as_real_number(value, name)
    if not (math.isfinite(px) and px >= 0.0):
        raise InvalidInputError(f"{name} must be finite and ≥ 0 px, got {value}")
    if px > MAX_PIXEL_LENGTH:
        raise InvalidInputError(
            f"{name} = {px:g} px is larger than any image (at most {MAX_PIXEL_LENGTH:g} px)"
        )
    return px


def check_noise(sigma_px) -> float:
    """A Gaussian pixel-noise σ (px): see :func:`check_pixel_length`."""
    return check_pixel_length(sigma_px, "pixel noise σ")


@dataclass(frozen=True)
class NoisySensor:
    """``inner`` plus Gaussian pixel noise N(0, σ²) on every coordinate of every measurement
    (drawn from the run's ``rng``); teaching stays noise-free."""

    inner: FeatureSensor
    sigma_px: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma_px", check_noise(self.sigma_px))

    @property
    def needs_image(self) -> bool:
        return self.inner.needs_image

    def teach(self, frame: Frame) -> Measurement:
        return self.inner.teach(frame)

    def measure(self, frame: Frame, previous: Measurement, rng) -> Measurement:
        m = self.inner.measure(frame, previous, rng)
        if self.sigma_px == 0.0:
            return m
        noisy = m.pixels + rng.normal(0.0, self.sigma_px, m.pixels.shape)
        return Measurement(noisy, m.seen, m.memo, m.events)


def with_noise(sensor: FeatureSensor, sigma_px: float) -> FeatureSensor:
    """``sensor`` with pixel noise σ (the sensor itself when σ = 0)."""
    return sensor if check_noise(sigma_px) == 0.0 else NoisySensor(sensor, sigma_px)


# --- faults injected at the sensor ----------------------------------------------------------
# Each fault is a FeatureSensor wrapping another (composable like NoisySensor), drawing from the
# run's rng; teaching stays fault-free. A wrapper keeps its own state beside the inner sensor's
# in ``Measurement.memo`` (a _FaultMemo) and says what it did in ``Measurement.events``; points
# it hides are marked ``seen = False`` (NaN pixels).
@dataclass(frozen=True, eq=False)
class _FaultMemo:
    state: Any
    inner: Any


def _inner_previous(previous: Measurement | None) -> Measurement | None:
    """The inner sensor's view of the previous measurement (its own memo back)."""
    if previous is None or not isinstance(previous.memo, _FaultMemo):
        return previous
    return Measurement(previous.pixels, previous.seen, previous.memo.inner, previous.events)


def _state(previous: Measurement | None, default=None):
    memo = None if previous is None else previous.memo
    return memo.state if isinstance(memo, _FaultMemo) else default


def _wrapped(m: Measurement, state, pixels=None, seen=None, events=()) -> Measurement:
    return Measurement(
        m.pixels if pixels is None else pixels,
        m.seen if seen is None else seen,
        _FaultMemo(state, m.memo),
        m.events + tuple(events),
    )


def _rate(value, name: str) -> float:
    """A probability per frame (or per point and frame) in [0, 1]."""
    r = as_real_number(value, name)
    if not 0.0 <= r <= 1.0:
        raise InvalidInputError(f"{name} must be a number in [0, 1], got {value!r}")
    return r


class _Fault:
    """Shared parts of the fault wrappers: the inner sensor, teaching, the image flag."""

    inner: FeatureSensor

    @property
    def needs_image(self) -> bool:
        return self.inner.needs_image

    def teach(self, frame: Frame) -> Measurement:
        return _wrapped(self.inner.teach(frame), self.initial_state())

    def initial_state(self):
        return None


@dataclass(frozen=True)
class DroppedFrames(_Fault):
    """With probability ``rate`` per frame the new frame does not arrive: the last measurement
    is delivered again (stale), event ``dropped_frame``."""

    inner: FeatureSensor
    rate: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "rate", _rate(self.rate, "drop rate"))

    def teach(self, frame: Frame) -> Measurement:
        m = self.inner.teach(frame)
        return _wrapped(m, (m.pixels, m.seen))

    def measure(self, frame: Frame, previous: Measurement, rng) -> Measurement:
        m = self.inner.measure(frame, _inner_previous(previous), rng)
        last = _state(previous)
        if self.rate > 0.0 and rng.random() < self.rate and last is not None:
            # the tracker keeps the new frame's state; the law sees the stale points
            return _wrapped(m, last, last[0], last[1], ("dropped_frame",))
        return _wrapped(m, (m.pixels, m.seen))


@dataclass(frozen=True)
class Occlusion(_Fault):
    """With probability ``rate`` per frame (when none is occluded) one dot, drawn at random,
    disappears for ``frames`` frames: seen False, NaN pixels, event ``occluded:<i>``. The loop's
    rule then ends the run as features_lost (an incomplete measurement is not servoed on)."""

    inner: FeatureSensor
    rate: float
    frames: int = 5

    def __post_init__(self) -> None:
        object.__setattr__(self, "rate", _rate(self.rate, "occlusion rate"))
        object.__setattr__(self, "frames", as_integer(self.frames, "occlusion frames", 1))

    def initial_state(self):
        return (-1, 0)  # (dot, frames left)

    def measure(self, frame: Frame, previous: Measurement, rng) -> Measurement:
        m = self.inner.measure(frame, _inner_previous(previous), rng)
        dot, left = _state(previous, (-1, 0))
        if left == 0 and self.rate > 0.0 and rng.random() < self.rate:
            dot, left = int(rng.integers(len(m.seen))), self.frames
        if left == 0:
            return _wrapped(m, (-1, 0))
        seen = m.seen.copy()
        seen[dot] = False
        pixels = m.pixels.copy()
        pixels[dot] = np.nan
        return _wrapped(m, (dot, left - 1), pixels, seen, (f"occluded:{dot}",))


@dataclass(frozen=True)
class Latency(_Fault):
    """One-frame camera latency: the measurement of the previous frame is delivered (event
    ``latency``); the first frame, with nothing earlier, is delivered as is."""

    inner: FeatureSensor

    def measure(self, frame: Frame, previous: Measurement, rng) -> Measurement:
        m = self.inner.measure(frame, _inner_previous(previous), rng)
        late = _state(previous)
        if late is None:
            return _wrapped(m, m)
        return _wrapped(m, m, late.pixels, late.seen, ("latency",))


@dataclass(frozen=True)
class Outliers(_Fault):
    """With probability ``rate`` per point and frame, a detection is off by ``magnitude_px``
    pixels in a random direction (event ``outlier:<i>``); the point stays seen."""

    inner: FeatureSensor
    rate: float
    magnitude_px: float = 3.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "rate", _rate(self.rate, "outlier rate"))
        object.__setattr__(
            self, "magnitude_px", check_pixel_length(self.magnitude_px, "outlier offset")
        )

    def measure(self, frame: Frame, previous: Measurement, rng) -> Measurement:
        m = self.inner.measure(frame, _inner_previous(previous), rng)
        if self.rate == 0.0:
            return _wrapped(m, None)
        hit = (rng.random(len(m.seen)) < self.rate) & m.seen
        if not hit.any():
            return _wrapped(m, None)
        angle = rng.uniform(0.0, 2.0 * math.pi, int(hit.sum()))
        pixels = m.pixels.copy()
        pixels[hit] += self.magnitude_px * np.c_[np.cos(angle), np.sin(angle)]
        return _wrapped(m, None, pixels, None, tuple(f"outlier:{i}" for i in np.flatnonzero(hit)))


@dataclass(frozen=True)
class FaultConfig:
    """The faults of a scenario (all off by default): per-frame rates in [0, 1].

    drop_rate: a frame does not arrive (the last measurement again); occlusion_rate /
    occlusion_frames: a random dot hidden for k frames; latency_frames: 0 or 1 (one-frame
    camera latency); outlier_rate / outlier_px: a detection off by a few pixels;
    joint_velocity_limit: |q̇_i| clipped to this (rad/s) at the Panda rig (None: the arm's own
    limits only)."""

    drop_rate: float = 0.0
    occlusion_rate: float = 0.0
    occlusion_frames: int = 5
    latency_frames: int = 0
    outlier_rate: float = 0.0
    outlier_px: float = 3.0
    joint_velocity_limit: float | None = None

    def __post_init__(self) -> None:
        for key in ("drop_rate", "occlusion_rate", "outlier_rate"):
            object.__setattr__(self, key, _rate(getattr(self, key), key))
        object.__setattr__(
            self, "occlusion_frames", as_integer(self.occlusion_frames, "occlusion_frames", 1)
        )
        if as_integer(self.latency_frames, "latency_frames") not in (0, 1):
            raise InvalidInputError(f"latency_frames must be 0 or 1, got {self.latency_frames!r}")
        object.__setattr__(self, "outlier_px", check_pixel_length(self.outlier_px, "outlier_px"))
        if self.joint_velocity_limit is not None:
            limit = check_joint_speed_limit(self.joint_velocity_limit, "joint_velocity_limit")
            object.__setattr__(self, "joint_velocity_limit", limit)

    @property
    def sensor_faults(self) -> bool:
        return bool(
            self.drop_rate or self.occlusion_rate or self.latency_frames or self.outlier_rate
        )

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)


def with_faults(sensor: FeatureSensor, faults: FaultConfig | None) -> FeatureSensor:
    """``sensor`` behind the configured fault wrappers (order: latency of the whole camera
    pipeline outermost, then dropped frames, occlusion and outliers at the detector)."""
    if faults is None:
        return sensor
    if faults.outlier_rate:
        sensor = Outliers(sensor, faults.outlier_rate, faults.outlier_px)
    if faults.occlusion_rate:
        sensor = Occlusion(sensor, faults.occlusion_rate, faults.occlusion_frames)
    if faults.drop_rate:
        sensor = DroppedFrames(sensor, faults.drop_rate)
    if faults.latency_frames:
        sensor = Latency(sensor)
    return sensor
