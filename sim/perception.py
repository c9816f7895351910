"""Dot extraction with OpenCV: sub-pixel centres, in the target's order, lost points explicit.

Pipeline per frame (640×480: ~1–2 ms): grey → Otsu threshold → external contours of dark
blobs → filters (area, circularity, convexity, a bright ring around the blob, not touching the
image border) → intensity-weighted moments on the grey image (sub-pixel, ~0.05 px on renders).

Correspondence (everything in IBVS: a swapped pair diverges in a few steps):

* first frame (``previous is None``): *geometric ordering* against the known layout
  (``reference_pixels``, e.g. the desired image points s* or the projection at a nominal pose).
  Every similarity sending the two farthest reference points onto an ordered pair of detections
  is tried; the reference is mapped, matched one-to-one to the detections, and scored by the
  residual of the best orientation-preserving affine fit. It works for any in-plane rotation
  of an asymmetric layout; for symmetric layouts the candidate with the smaller rotation wins
  and near-ties are refused (``UNMATCHED``), never guessed. All n points must be seen.
* next frames: nearest neighbour to the previous positions within a gate, one-to-one (the
  inter-frame motion must stay below ``gate_fraction`` × the smallest point spacing; beyond,
  points are reported lost, and with fewer than 3 left the status is ``UNMATCHED``).

A point that is not found (cut by the border, occluded, dropped) is reported ``seen = False``
with NaN pixels, and the status is ``LOST``. Faults for experiments (noise, drops) are
injected through :class:`Faults` and an explicit ``numpy.random.Generator``.
"""

from __future__ import annotations

import enum
import itertools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from controllers.errors import ConfigurationError, InvalidInputError, ShapeMismatchError


def _unmatched(n: int, n_candidates: int) -> Detection:
    """A detection that reports nothing: no unambiguous correspondence."""
    nan = np.full((n, 2), np.nan)
    return Detection(
        nan,
        np.zeros(n, bool),
        DetectionStatus.UNMATCHED,
        nan.copy(),
        n_candidates,
        np.zeros(n, bool),
    )


def _median(a: np.ndarray) -> float:
    """np.median of a 1-D array, without its per-call overhead (same value)."""
    k = a.size // 2
    if a.size % 2:
        return float(np.partition(a, k)[k])
    part = np.partition(a, (k - 1, k))
    return float((part[k - 1] + part[k]) / 2)


def previous_radius(previous: Detection | None, default: float = 20.0) -> float:
    """The dot radius (px) a previous detection measured (``default`` if unknown)."""
    r = math.nan if previous is None else previous.blob_radius_px
    return r if math.isfinite(r) else default


class DetectionStatus(enum.Enum):
    OK = "ok"  # every point seen, in the target's order
    LOST = "lost"  # at least one point not seen (see ``seen``); the others are in order
    UNMATCHED = "unmatched"  # first frame: no unambiguous correspondence (nothing reported)


@dataclass(frozen=True, eq=False)
class Detection:
    """Ordered image points of one frame.

    ``pixels`` (n, 2) (u right, v down; NaN where not seen), ``seen`` (n,) bool, ``status``;
    ``tracked`` (n, 2): last known position of every point (for the tracker, not a measurement);
    ``n_candidates``: blobs that passed the filters; ``found`` (n,): found by the extractor
    (``seen`` additionally reflects injected drops); ``blob_radius_px``: see the field.

    Tracking frames are searched only in a window around the previous positions (margin: the
    tracking gate plus three dot radii), which gives the same result as the whole image for
    every dot within the gate, at a fraction of the cost.
    """

    pixels: np.ndarray
    seen: np.ndarray
    status: DetectionStatus
    tracked: np.ndarray
    n_candidates: int
    found: np.ndarray
    #: largest equivalent radius (px) of the matched dots: sizes the next frame's search window
    blob_radius_px: float = math.nan

    @property
    def ok(self) -> bool:
        return self.status is DetectionStatus.OK


@dataclass(frozen=True)
class ExtractorConfig:
    """Blob filters and tracking gates (pixels unless stated)."""

    min_area: float = 12.0
    max_area_fraction: float = 0.05  # of the image area
    min_circularity: float = 0.75  # 4πA/P²
    min_convexity: float = 0.9  # A / hull area
    border_margin: int = 2  # a blob whose box comes closer than this to the border is cut
    ring_min_bright: float = 0.9  # fraction of bright pixels in the ring around the blob
    gate_fraction: float = 0.4  # tracking gate, × the smallest distance between points
    max_gate: float = 40.0
    max_affine_residual: float = 0.06  # first frame, × the RMS radius of the layout
    ambiguity_ratio: float = 2.0  # second-best / best residual below this → rotation tie-break
    max_rotation_tie: float = math.radians(10.0)  # tie-break needs rotations this far apart

    def __post_init__(self) -> None:
        if self.min_area <= 0 or not (0 < self.max_area_fraction < 1):
            raise ConfigurationError("bad blob area limits")
        if not (0 < self.min_circularity <= 1 and 0 < self.min_convexity <= 1):
            raise ConfigurationError("circularity/convexity thresholds must be in (0, 1]")
        if self.border_margin < 0 or self.gate_fraction <= 0 or self.max_gate <= 0:
            raise ConfigurationError("border margin and gates must be positive")


@dataclass(frozen=True)
class Faults:
    """Injected measurement faults: Gaussian pixel noise (std, px), random and forced drops."""

    noise_std_px: float = 0.0
    drop_probability: float = 0.0
    dropped: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.noise_std_px < 0 or not (0 <= self.drop_probability <= 1):
            raise ConfigurationError(f"bad faults {self}")

    @property
    def active(self) -> bool:
        return self.noise_std_px > 0 or self.drop_probability > 0 or bool(self.dropped)


class DotExtractor:
    """Extract the n dots of a target from wrist images, in the target's order.

    ``reference_pixels`` (n, 2): the layout the first frame is ordered against (any rotation,
    scale and moderate perspective). Stateless: tracking state is the ``previous`` Detection
    passed in, so the same inputs always give the same output.
    """

    def __init__(
        self,
        reference_pixels: np.ndarray,
        image_size: tuple[int, int],
        config: ExtractorConfig = ExtractorConfig(),
        faults: Faults = Faults(),
    ) -> None:
        ref = np.array(reference_pixels, dtype=float)
        if ref.ndim != 2 or ref.shape[1] != 2 or len(ref) < 3:
            raise ShapeMismatchError(f"reference_pixels must be (n >= 3, 2), got {ref.shape}")
        if not np.all(np.isfinite(ref)):
            raise InvalidInputError("reference_pixels must be finite")
        width, height = (int(v) for v in image_size)
        if width <= 0 or height <= 0:
            raise InvalidInputError(f"bad image size {image_size}")
        if any(i < 0 or i >= len(ref) for i in faults.dropped):
            raise ConfigurationError(f"dropped indices out of range: {faults.dropped}")
        ref.setflags(write=False)
        self._ref = ref
        self._size = (width, height)
        self._cfg = config
        self._faults = faults
        d = np.linalg.norm(ref[:, None] - ref[None], axis=-1)
        self._pair = np.unravel_index(np.argmax(d), d.shape)
        self._ref_rms = float(np.sqrt(((ref - ref.mean(0)) ** 2).sum(1).mean()))
        self._max_area = config.max_area_fraction * width * height

    @property
    def n_points(self) -> int:
        return len(self._ref)

    @property
    def reference_pixels(self) -> np.ndarray:
        return self._ref

    # --- public -------------------------------------------------------------------------
    def detect(
        self,
        image: np.ndarray,
        previous: Detection | None = None,
        rng: np.random.Generator | None = None,
    ) -> Detection:
        """Ordered dots of ``image`` (H, W, 3 uint8 RGB or H, W grey).

        ``previous`` None (or UNMATCHED) → first-frame geometric ordering; else tracking.
        ``rng`` is required when faults are configured (noise / random drops).
        """
        if (
            self._faults.active
            and (self._faults.noise_std_px > 0 or self._faults.drop_probability > 0)
            and rng is None
        ):
            raise ConfigurationError("faults with noise or random drops need an rng")
        n = self.n_points
        tracking = previous is not None and previous.status is not DetectionStatus.UNMATCHED
        gate = self._gate(previous.tracked) if tracking else math.nan
        roi = self._search_window(previous, gate) if tracking else None
        centres, radii = self._blobs(image, roi)
        if not tracking:
            order = self._initial_order(centres)
            if order is None:
                return _unmatched(n, len(centres))
            pixels = centres[order]
            seen = np.ones(n, bool)
        else:
            if previous.tracked.shape != (n, 2):
                raise ShapeMismatchError("previous detection is for another target")
            pixels, seen = self._track(centres, previous.tracked, previous.found, gate)
            if seen.sum() < min(3, n):
                # too few points to keep the correspondence: say so, re-initialise later
                return _unmatched(n, len(centres))
        tracked = pixels.copy()
        found = seen.copy()
        if previous is not None and previous.status is not DetectionStatus.UNMATCHED:
            shift = (
                np.median(pixels[seen] - previous.tracked[seen], axis=0)
                if seen.any()
                else np.zeros(2)
            )
            tracked[~seen] = previous.tracked[~seen] + shift
        pixels, seen = self._apply_faults(pixels, seen, rng)
        pixels[~seen] = np.nan
        status = DetectionStatus.OK if seen.all() else DetectionStatus.LOST
        # any blob that passed the filters is dot-like; a larger one only widens the next window
        radius = float(radii.max()) if len(radii) else previous_radius(previous)
        return Detection(pixels, seen, status, tracked, len(centres), found, radius)

    def candidates(self, image: np.ndarray) -> np.ndarray:
        """Sub-pixel centres (m, 2) of every dark, round blob fully inside the image."""
        return self._blobs(image, None)[0]

    def _gate(self, last: np.ndarray) -> float:
        """Tracking gate (px): a fraction of the smallest distance between points, capped."""
        n = len(last)
        d_pts = np.linalg.norm(last[:, None] - last[None], axis=-1) + np.eye(n) * 1e9
        return min(self._cfg.max_gate, self._cfg.gate_fraction * float(d_pts.min()))

    def _search_window(self, previous: Detection, gate: float) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1): the previous positions' box, grown so that every dot the tracker
        may match (seen points within the gate; lost ones within half a gate of their shifted
        position, the shift being at most a gate) lies inside with its bright ring."""
        r = previous_radius(previous)
        margin = math.ceil(1.5 * gate + 2.5 * r + 4.0)
        t = previous.tracked
        W, H = self._size
        x0 = max(math.floor(np.min(t[:, 0])) - margin, 0)
        y0 = max(math.floor(np.min(t[:, 1])) - margin, 0)
        x1 = min(math.ceil(np.max(t[:, 0])) + margin + 1, W)
        y1 = min(math.ceil(np.max(t[:, 1])) + margin + 1, H)
        if x1 - x0 < 8 or y1 - y0 < 8:
            return (0, 0, W, H)
        return (x0, y0, x1, y1)

    def _blobs(self, image: np.ndarray, roi) -> tuple[np.ndarray, np.ndarray]:
        """Centres (m, 2, full-image pixels) and equivalent radii (m,) of the dots in ``roi``."""
        img = np.asarray(image)
        if img.ndim not in (2, 3):
            raise ShapeMismatchError(f"image must be (H, W, 3) or (H, W), got {img.shape}")
        if img.dtype != np.uint8:
            raise InvalidInputError(f"image must be uint8, got {img.dtype}")
        H, W = img.shape[:2]
        if (W, H) != self._size:
            raise ShapeMismatchError(f"image is {W}x{H}, extractor expects {self._size}")
        ox, oy, x_end, y_end = (0, 0, W, H) if roi is None else roi
        sub = img[oy:y_end, ox:x_end]
        grey = cv2.cvtColor(sub, cv2.COLOR_RGB2GRAY) if sub.ndim == 3 else sub
        Hs, Ws = grey.shape
        thr, binary = cv2.threshold(grey, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
        # two-level hierarchy: outer boundaries of dark components (level 0) and their holes;
        # a dot is an outer boundary (nested inside a bright region, itself possibly a hole).
        contours, hierarchy = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        cfg = self._cfg
        m = cfg.border_margin
        out = []
        radii = []
        if hierarchy is None:
            return np.zeros((0, 2)), np.zeros(0)
        for idx, c in enumerate(contours):
            if hierarchy[0, idx, 3] != -1 or len(c) < 5:
                continue  # a hole boundary, or too small to be a dot
            x, y, w, h = cv2.boundingRect(c)
            X, Y = x + ox, y + oy
            if X < m or Y < m or X + w > W - m or Y + h > H - m:
                continue  # cut by (or touching) the border: centroid would be biased
            if x < 1 or y < 1 or x + w > Ws - 1 or y + h > Hs - 1:
                continue  # cut by the search window (then it is outside the tracking gate)
            area = cv2.contourArea(c)
            if area < cfg.min_area or area > self._max_area:
                continue
            perim = cv2.arcLength(c, True)
            if perim <= 0 or 4.0 * math.pi * area / (perim * perim) < cfg.min_circularity:
                continue
            hull = cv2.contourArea(cv2.convexHull(c))
            if hull <= 0 or area / hull < cfg.min_convexity:
                continue
            k = max(2, round(0.35 * max(w, h)))
            x0, y0, x1, y1 = x - k, y - k, x + w + k, y + h + k
            if x0 < 0 or y0 < 0 or x1 > Ws or y1 > Hs:
                continue
            ring = binary[y0:y1, x0:x1]
            inner = ring[k:-k, k:-k]
            n_ring = ring.size - inner.size
            dark_ring = int(np.count_nonzero(ring)) - int(np.count_nonzero(inner))
            if n_ring <= 0 or 1.0 - dark_ring / n_ring < cfg.ring_min_bright:
                continue  # not a dark dot on a bright background
            centre = self._weighted_centre(grey, binary, x, y, w, h, thr)
            if centre is not None:
                out.append(centre + np.array([ox, oy], dtype=float))
                radii.append(math.sqrt(area / math.pi))
        return np.array(out, dtype=float).reshape(-1, 2), np.array(radii, dtype=float)

    # --- internals ----------------------------------------------------------------------
    @staticmethod
    def _weighted_centre(grey, binary, x, y, w, h, thr) -> np.ndarray | None:
        p = 2
        x0, y0 = max(x - p, 0), max(y - p, 0)
        x1, y1 = min(x + w + p, grey.shape[1]), min(y + h + p, grey.shape[0])
        roi = grey[y0:y1, x0:x1].astype(np.float32)
        # white level: the bright pixels of the ROI (anti-aliased edge pixels weigh partially)
        bright = roi[binary[y0:y1, x0:x1] == 0]
        white = _median(bright) if bright.size else float(thr) * 2.0
        wgt = np.clip(white - roi, 0.0, None)
        mom = cv2.moments(wgt, binaryImage=False)
        if mom["m00"] <= 0:
            return None
        return np.array([x0 + mom["m10"] / mom["m00"], y0 + mom["m01"] / mom["m00"]])

    def _initial_order(self, centres: np.ndarray) -> np.ndarray | None:
        n, ref, cfg = self.n_points, self._ref, self._cfg
        m = len(centres)
        if m < n:
            return None
        a, b = self._pair
        ra, rb = complex(*ref[a]), complex(*ref[b])
        refc = ref[:, 0] + 1j * ref[:, 1]
        detc = centres[:, 0] + 1j * centres[:, 1]
        results: dict[tuple[int, ...], tuple[float, float]] = {}
        for c, d in itertools.permutations(range(m), 2):
            alpha = (detc[d] - detc[c]) / (rb - ra)
            mapped = alpha * (refc - ra) + detc[c]
            dist = np.abs(mapped[:, None] - detc[None, :])
            assign = np.argmin(dist, axis=1)
            if len(set(assign.tolist())) < n:
                continue
            key = tuple(assign.tolist())
            if key in results:
                continue
            res = self._affine_residual(ref, centres[assign])
            if res is None:
                continue
            results[key] = (res, abs(math.atan2(alpha.imag, alpha.real)))
        if not results:
            return None
        ranked = sorted(results.items(), key=lambda kv: kv[1][0])
        best_key, (best_res, best_rot) = ranked[0]
        if best_res > cfg.max_affine_residual:
            return None
        for key, (res, rot) in ranked[1:]:
            if res > cfg.ambiguity_ratio * best_res + 1e-3:
                break
            # a rival fits (almost) as well: keep the smaller rotation if clearly smaller
            if abs(rot - best_rot) < cfg.max_rotation_tie:
                return None
            if rot < best_rot:
                best_key, best_rot = key, rot
        return np.array(best_key)

    def _affine_residual(self, ref: np.ndarray, det: np.ndarray) -> float | None:
        """RMS residual of the LS affine det ≈ A ref + t, / layout RMS radius; None if mirrored."""
        X = np.c_[ref, np.ones(len(ref))]
        sol, *_ = np.linalg.lstsq(X, det, rcond=None)
        A = sol[:2].T
        if np.linalg.det(A) <= 0:
            return None
        r = X @ sol - det
        scale = math.sqrt(abs(np.linalg.det(A)))
        return float(np.sqrt((r**2).sum(1).mean())) / (scale * self._ref_rms)

    def _track(
        self, centres: np.ndarray, last: np.ndarray, was_seen: np.ndarray, gate: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Nearest neighbour, one-to-one, within a gate. Points seen in the previous frame are
        matched first; their median motion carries the lost points' last positions along before
        those are matched (a lost point is only re-acquired near where it should be)."""
        n = self.n_points
        pixels = np.full((n, 2), np.nan)
        seen = np.zeros(n, bool)
        if len(centres) == 0:
            return pixels, seen
        used: set[int] = set()
        self._greedy(centres, last, np.flatnonzero(was_seen), gate, pixels, seen, used)
        lost = np.flatnonzero(~was_seen)
        if len(lost):
            if seen.sum() >= 2:
                shift = np.median(pixels[seen] - last[seen], axis=0)
            else:
                shift = np.zeros(2)
            self._greedy(centres, last + shift, lost, 0.5 * gate, pixels, seen, used)
        return pixels, seen

    @staticmethod
    def _greedy(centres, predicted, idx, gate, pixels, seen, used) -> None:
        if len(idx) == 0:
            return
        dist = np.linalg.norm(predicted[idx][:, None] - centres[None], axis=-1)
        for flat in np.argsort(dist, axis=None):
            k, j = divmod(int(flat), len(centres))
            if dist[k, j] > gate:
                break
            i = idx[k]
            if seen[i] or j in used:
                continue
            pixels[i] = centres[j]
            seen[i] = True
            used.add(j)

    def _apply_faults(self, pixels, seen, rng):
        f = self._faults
        pixels = pixels.copy()
        seen = seen.copy()
        if f.dropped:
            seen[list(f.dropped)] = False
        if f.drop_probability > 0:
            seen &= rng.random(len(seen)) >= f.drop_probability
        if f.noise_std_px > 0:
            pixels = pixels + rng.normal(0.0, f.noise_std_px, size=pixels.shape)
        return pixels, seen
