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
from controllers.rig import Frame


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


def check_noise(sigma_px: float) -> float:
    """A pixel-noise σ: finite and ≥ 0 (px)."""
    try:
        s = float(sigma_px)
    except (TypeError, ValueError):
        raise InvalidInputError(f"pixel noise σ must be a number, got {sigma_px!r}") from None
    if not (math.isfinite(s) and s >= 0.0):
        raise InvalidInputError(f"pixel noise σ must be finite and ≥ 0 px, got {sigma_px}")
    return s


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
