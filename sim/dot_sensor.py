"""The rendered-dot feature sensor: OpenCV on the wrist image (:mod:`sim.perception`).

A :class:`controllers.sensors.FeatureSensor`. ``teach`` extracts the desired points from the
image at the desired pose (noise-free, ordered against the exact projection of that frame);
``measure`` orders the first frame geometrically against the taught points and tracks from the
previous detection afterwards. The tracker's state travels in ``Measurement.memo`` (the
extractor and the last detection), so the sensor itself holds none.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from controllers.errors import ConfigurationError
from controllers.rig import Frame
from controllers.sensors import Measurement
from sim.perception import Detection, DetectionStatus, DotExtractor, ExtractorConfig


@dataclass(frozen=True, eq=False)
class _Track:
    extractor: DotExtractor
    last: Detection | None


@dataclass(frozen=True)
class DotSensor:
    """Dots extracted from rendered W×H wrist images (see the module docstring)."""

    width: int
    height: int
    config: ExtractorConfig = field(default_factory=ExtractorConfig)
    needs_image: ClassVar[bool] = True

    def _detect(self, frame: Frame, track: _Track) -> Measurement:
        if frame.image is None:
            raise ConfigurationError("the dot sensor needs a rendered image (rig image=True)")
        det = track.extractor.detect(frame.image, track.last)
        seen = (
            np.zeros(det.seen.shape, bool) if det.status is DetectionStatus.UNMATCHED else det.seen
        )
        return Measurement(np.array(det.pixels), np.array(seen), _Track(track.extractor, det))

    def teach(self, frame: Frame) -> Measurement:
        extractor = DotExtractor(frame.pixels, (self.width, self.height), self.config)
        m = self._detect(frame, _Track(extractor, None))
        if not m.complete:
            raise ConfigurationError(
                "could not extract the desired points at the desired pose: "
                f"{m.memo.last.status.value} ({int(m.seen.sum())} of {len(m.seen)} found)"
            )
        # the first measurement is ordered geometrically against the taught points
        return Measurement(m.pixels, m.seen, _Track(extractor, None))

    def measure(self, frame: Frame, previous: Measurement, rng) -> Measurement:
        return self._detect(frame, previous.memo)
