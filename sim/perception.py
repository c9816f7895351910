"""Dot extraction with OpenCV: sub-pixel centres, in the target's order, lost points explicit.

Pipeline per frame (640×480, tracking window: ~0.4 ms warm, ~0.8 ms right after a render):
grey → Otsu threshold → outer contours of dark blobs → per blob, a few OpenCV calls and integer
tests, no array work: not touching the image border nor cut by the search window, a bright ring
around its box (box sums of an integral image), no hole, area, circularity, convexity and an
ellipse test (area vs the ellipse of the same second moments: rejects squares, rings, cut
dots) → intensity-weighted moments on the grey image (sub-pixel, ~0.05 px on renders).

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

#: rows 1 and x (x = 0, 1, ...): moments of small patches as matrix products
_BASIS = np.vstack([np.ones(4096), np.arange(4096.0)])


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


def _median_rows(a: np.ndarray) -> np.ndarray:
    """np.median(a, axis=0) of an (m, 2) array, without its per-call overhead (same value)."""
    return np.array([_median(a[:, 0]), _median(a[:, 1])])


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
    #: A / area of the ellipse of the same second moments (1 for an ellipse, 0.955 for a
    #: square), less 2 px² / A for the digitised boundary
    min_ellipse_fill: float = 0.99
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
        if not all(
            0 < v <= 1 for v in (self.min_circularity, self.min_convexity, self.min_ellipse_fill)
        ):
            raise ConfigurationError("circularity/convexity/ellipse thresholds must be in (0, 1]")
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
        if tracking and not seen.all():  # carry the lost points along with the seen ones
            shift = _median_rows(pixels[seen] - previous.tracked[seen]) if seen.any() else 0.0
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
        (u0, v0), (u1, v1) = previous.tracked.min(0).tolist(), previous.tracked.max(0).tolist()
        W, H = self._size
        x0 = max(math.floor(u0) - margin, 0)
        y0 = max(math.floor(v0) - margin, 0)
        x1 = min(math.ceil(u1) + margin + 1, W)
        y1 = min(math.ceil(v1) + margin + 1, H)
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
        _, binary = cv2.threshold(grey, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
        # two-level hierarchy: outer boundaries of dark components (level 0) and their holes;
        # a dot is an outer boundary (nested inside a bright region, itself possibly a hole).
        contours, hierarchy = cv2.findContours(binary, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
        out: list[tuple[float, float]] = []
        radii: list[float] = []
        if hierarchy is None:
            return np.zeros((0, 2)), np.zeros(0)
        dark = cv2.integral(binary)  # 255 × the dark pixels above-left of each pixel
        greyf, grey_sum = grey.astype(np.float32), cv2.integral(grey)
        # per blob: integer tests on its box, then one OpenCV call per measure (no array work)
        for c, parent in zip(contours, hierarchy[0, :, 3].tolist()):
            if parent != -1:
                continue  # a hole's boundary
            box = cv2.boundingRect(c)
            n_dark = self._ringed(box, dark, (ox, oy))
            if n_dark < 0:
                continue
            mom = cv2.moments(c)  # of the boundary polygon (through the edge pixels' centres)
            if n_dark < mom["m00"] or not self._round(c, mom):
                continue  # a hole (ring) leaves fewer dark pixels than the polygon's area
            centre = self._weighted_centre(greyf, grey_sum, *box)
            if centre is not None:
                out.append((centre[0] + ox, centre[1] + oy))
                radii.append(math.sqrt(mom["m00"] / math.pi))
        return np.array(out, dtype=float).reshape(-1, 2), np.array(radii, dtype=float)

    def _ringed(self, box, dark: np.ndarray, origin: tuple[int, int]) -> int:
        """The number of dark pixels in a box (x, y, w, h in the window) that may hold a dot,
        else -1. It may if not cut by (nor touching) the image border, where the centroid
        would be biased; and if a ring of width k around it lies inside the window (so the box
        is not cut by the window either: such a dot is outside the tracking gate) and is
        mostly bright (``dark``: integral image of the binary, 255 per dark pixel), i.e. a
        dark dot on a bright background."""
        x, y, w, h = box
        k = max(2, round(0.35 * max(w, h)))
        x0, y0, x1, y1, X1, Y1 = x - k, y - k, x + w + k, y + h + k, x + w, y + h
        if x0 < 0 or y0 < 0 or y1 >= dark.shape[0] or x1 >= dark.shape[1]:
            return -1
        m, (ox, oy), (W, H) = self._cfg.border_margin, origin, self._size
        if x + ox < m or y + oy < m or X1 + ox > W - m or Y1 + oy > H - m:
            return -1
        s = dark.item
        inner = s(Y1, X1) - s(y, X1) - s(Y1, x) + s(y, x)
        ring = s(y1, x1) - s(y0, x1) - s(y1, x0) + s(y0, x0) - inner
        n_ring = (x1 - x0) * (y1 - y0) - w * h
        return inner // 255 if ring <= (1.0 - self._cfg.ring_min_bright) * 255.0 * n_ring else -1

    def _round(self, contour: np.ndarray, mom: dict) -> bool:
        """Area within limits and the shape of a (possibly foreshortened) disc: round (4πA/P²),
        convex (A / hull area), and a filled ellipse: an ellipse has area 4π√det C (C: second
        moments / area), a square or any parallelogram 0.955 of that, a ring, crescent or cut
        dot less; the boundary's digitisation costs a disc up to ~1.5 px² (the limit is
        relaxed by 2 px² / A)."""
        cfg, area = self._cfg, mom["m00"]
        if area < cfg.min_area or area > self._max_area:
            return False
        det = (mom["mu20"] * mom["mu02"] - mom["mu11"] ** 2) / area**2
        if det <= 0 or area / (4.0 * math.pi * math.sqrt(det)) < cfg.min_ellipse_fill - 2.0 / area:
            return False
        perim = cv2.arcLength(contour, True)
        if perim <= 0 or 4.0 * math.pi * area / (perim * perim) < cfg.min_circularity:
            return False
        hull = cv2.contourArea(cv2.convexHull(contour))
        return hull > 0 and area / hull >= cfg.min_convexity

    # --- internals ----------------------------------------------------------------------
    @staticmethod
    def _weighted_centre(grey, grey_sum, x, y, w, h, p: int = 2) -> tuple[float, float] | None:
        """Intensity-weighted centre of the blob in box (x, y, w, h) grown by p, in the window
        (the ring test made sure it fits), on ``grey`` (float32). Weight: white − grey, clipped
        at 0; white is the mean grey of the grown box's outer frame (p px off the blob: clear
        of its anti-aliased edge; ``grey_sum``: integral image of the grey window), so edge
        pixels weigh partially. Σ clip(white − g)·(1, x, y) = white·Σ(1, x, y) −
        Σ min(g, white)·(1, x, y): the first in closed form, the second one truncation and
        two small matrix products."""
        x0, y0, x1, y1 = x - p, y - p, x + w + p, y + h + p
        s = grey_sum.item
        frame = s(y1, x1) - s(y0, x1) - s(y1, x0) + s(y0, x0)
        frame -= s(y1 - 1, x1 - 1) - s(y0 + 1, x1 - 1) - s(y1 - 1, x0 + 1) + s(y0 + 1, x0 + 1)
        white = frame / (2 * (x1 - x0 + y1 - y0) - 4)
        g = grey[y0:y1, x0:x1]
        trunc = cv2.threshold(g, white, 0, cv2.THRESH_TRUNC)[1]
        m = _BASIS[:, : y1 - y0] @ trunc @ _BASIS[:, : x1 - x0].T  # [[Σt, Σtx], [Σty, Σtxy]]
        n = white * (x1 - x0) * (y1 - y0)
        m00 = n - m[0, 0]
        if m00 <= 0:
            return None  # nothing darker than the surround
        m10 = n * (x1 - x0 - 1) / 2 - m[0, 1]
        m01 = n * (y1 - y0 - 1) / 2 - m[1, 0]
        return x0 + m10 / m00, y0 + m01 / m00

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
                shift = _median_rows(pixels[seen] - last[seen])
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
