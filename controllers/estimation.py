"""Depth estimation from a known camera motion, with bounds certified against the margin.

The paper's future work (section V): "the off-line estimation of the depth distribution with a
precision bounded by those obtained from the sufficient condition". The robot is calibrated,
so the camera poses T_world_cam_k of an exploratory motion are known (forward kinematics).

Off-line (:func:`estimate_desired_depths`):

1. **Triangulation.** Each tracked point X_i (world) minimises its reprojection error over the
   K views, m_ik − π(R_kᵀ(X_i − c_k)) (normalized coordinates through K̂): a linear ray
   intersection, then Gauss–Newton. Cov(X_i) = σ̂² (J_iᵀJ_i)⁻¹, where the pixel noise σ̂ is
   **estimated from the residuals** (RSS / (2nK − 3n)), raised to its one-sided upper
   confidence limit (χ² quantile, Wilson–Hilferty): never assumed.
2. **ẑ\\* for the law.** The law's ẑ* are the depths at the desired pose, which IBVS does not
   know: a PnP of the taught s* against the triangulated points gives it (Gauss–Newton on the
   pose with the interaction matrix as Jacobian, ξ = −L⁺(s − s*)), and ẑ*_i is the depth of
   X_i there. The bound carries over by first-order propagation through that PnP:
   Cov(ẑ*) = Σ_i G_i Cov(X_i) G_iᵀ with G = ∂ẑ*/∂X by central differences of the PnP.
3. **Bound.** b_i = k σ_i (1 + k σ_i) on |ẑ*_i/z*_i − 1| with σ_i = sd(ẑ*_i)/ẑ*_i, k the
   two-sided normal quantile at 1 − α/n (Bonferroni over the n points, α = ``alpha``) and the
   second-order term for the 1/(1 + ε) nonlinearity of the ratio.

The certificate (:func:`certify`): every b_i is below the certified margin ρ_lo of
:func:`controllers.margin.certified_margin` **at the estimate** (the box |γ_i − 1| ≤ ρ_lo
around ẑ*, computed from Â = A(ẑ*, s*), holds the true γ when every bound holds). CURRENT and
MEAN L̂ use ẑ(t): :class:`CarriedDepths` carries the triangulated points along the camera's
own motion (the twist the rig achieved), with the bound of the same propagation.

On-line (:class:`InverseDepthFilter`): a per-point recursive estimator of the inverse depth
ρ_i = 1/Z_i from the measured image motion and the twist (ṡ_i = ρ_i C_i ν + B_i ω, eqs. 3–4),
with the prediction ρ̇ = ρ²ν_z + ρ(y ω_x − x ω_y) between samples: a scalar Kalman/RLS filter
per point, the noise level estimated from the innovations. It is a
:class:`controllers.depth.DepthSource`: it updates CURRENT/MEAN L̂ through the loop's depth
seam, and its memo carries the bounds and the per-step certificate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from controllers.arrays import readonly
from controllers.depth import DepthInput, DepthState
from controllers.errors import (
    DegenerateLayoutError,
    InvalidInputError,
    NonFiniteError,
    ShapeMismatchError,
)
from controllers.interaction import (
    B_matrix,
    C_matrix,
    as_depths,
    as_integer,
    as_points,
    as_real,
    as_real_number,
    check_scale,
    interaction_matrix,
    least_squares,
)
from controllers.lie import as_transform, invert, se3_exp, transform_points
from controllers.margin import certified_margin

#: family-wise miss probability of the per-point bounds (Bonferroni over the points)
ALPHA = 1e-3
#: the bounds never go below the arithmetic's own precision (noise-free data: σ̂ ≈ 1e-16)
BOUND_FLOOR = 1e-9


def check_alpha(alpha, name: str = "alpha") -> float:
    """A miss probability: a real number in the open interval (0, 1)."""
    a = as_real_number(alpha, name)
    if not 0.0 < a < 1.0:
        raise InvalidInputError(f"{name} must be a probability in (0, 1), got {alpha!r}")
    return a


def chi2_upper_factor(dof: int, alpha: float = ALPHA) -> float:
    """sqrt(ν / χ²_ν(α)): σ̂ times this is a one-sided (1 − α) upper limit of σ (Wilson–Hilferty
    approximation of the χ² quantile; stdlib only). ν = 0 degrees of freedom: no limit (inf)."""
    dof = as_integer(dof, "degrees of freedom dof", 0)
    alpha = check_alpha(alpha)
    if dof < 1:
        return math.inf
    zq = NormalDist().inv_cdf(alpha)
    c = 2.0 / (9.0 * dof)
    q = dof * (1.0 - c + zq * math.sqrt(c)) ** 3
    return math.sqrt(dof / q) if q > 0 else math.inf


def bound_factor(n: int, alpha: float = ALPHA) -> float:
    """k: two-sided normal quantile at 1 − α/n (each of n points misses with ≤ α/n)."""
    n = as_integer(n, "number of points n", 1)
    return NormalDist().inv_cdf(1.0 - check_alpha(alpha) / (2.0 * n))


def ratio_bound(rel_sd: np.ndarray, n: int, alpha: float = ALPHA) -> np.ndarray:
    """b = kσ(1 + kσ): a bound on |ẑ/z − 1| from the relative standard deviation σ ≥ 0 of ẑ
    (σ = inf: no bound, b = inf; NaN is refused, never passed on as a bound)."""
    sd = as_real(rel_sd, "relative standard deviation rel_sd")
    if np.any(np.isnan(sd)):
        raise NonFiniteError("relative standard deviation rel_sd holds NaN: no bound")
    if np.any(sd < 0):
        raise InvalidInputError(f"relative standard deviation rel_sd must be ≥ 0, got {sd}")
    e = bound_factor(n, alpha) * sd
    return e * (1.0 + e) + BOUND_FLOOR


# --- the plan of an exploration ---------------------------------------------------------------
METHODS = ("offline", "online")


@dataclass(frozen=True)
class ExplorationPlan:
    """How certify-then-servo explores before servoing.

    method: "offline" (triangulation + PnP, :func:`estimate_desired_depths`) or "online"
    (:class:`InverseDepthFilter`, then CURRENT/MEAN L̂ from it); max_motion_m: the allowed
    exploratory translation (m); speed_m_s: its speed; check_every: the certificate is checked
    every this many views (from ``min_views`` on); alpha: the family-wise miss probability of
    the bounds; image_margin_px: the planned motion keeps every point this far inside the image.
    """

    method: str = "offline"
    max_motion_m: float = 0.05
    speed_m_s: float = 0.05
    check_every: int = 5
    min_views: int = 5
    alpha: float = ALPHA
    image_margin_px: float = 25.0

    def __post_init__(self) -> None:
        if not isinstance(self.method, str) or self.method not in METHODS:
            raise InvalidInputError(
                f"estimation method must be one of {METHODS}, got {self.method!r}"
            )
        for key in ("max_motion_m", "speed_m_s", "alpha", "image_margin_px"):
            v = as_real_number(getattr(self, key), f"estimation {key}")
            if not (math.isfinite(v) and v > 0):
                raise InvalidInputError(f"estimation {key} must be finite and > 0, got {v}")
            object.__setattr__(self, key, v)
        object.__setattr__(self, "alpha", check_alpha(self.alpha, "estimation alpha"))
        object.__setattr__(
            self, "check_every", as_integer(self.check_every, "estimation check_every", 1)
        )
        object.__setattr__(self, "min_views", as_integer(self.min_views, "estimation min_views", 2))


# --- the data of an exploration -------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Exploration:
    """What an exploratory motion gave: the known camera poses T_world_cam (K, 4, 4), the
    measured normalized points m (K, n, 2) (ŝ = K̂⁻¹p, every point seen), the taught desired
    points s_star (n, 2) (normalized) and the focal length f (px) to express noise in pixels."""

    T_world_cam: np.ndarray
    m: np.ndarray
    s_star: np.ndarray
    focal_px: float

    def __post_init__(self) -> None:
        T = as_real(self.T_world_cam, "T_world_cam")
        m = as_real(self.m, "m")
        if T.ndim != 3 or T.shape[1:] != (4, 4) or m.ndim != 3 or m.shape[0] != T.shape[0]:
            raise ShapeMismatchError(
                f"an exploration needs K poses (K, 4, 4) and K measurements (K, n, 2); got "
                f"{T.shape} and {m.shape}"
            )
        if T.shape[0] < 2:
            raise InvalidInputError(f"triangulation needs ≥ 2 views, got {T.shape[0]}")
        for k, T_k in enumerate(T):
            as_transform(T_k, f"T_world_cam[{k}]")  # rigid, finite
        s = as_points(self.s_star, "s_star")
        if not np.all(np.isfinite(m)) or m.shape[1:] != s.shape:
            raise InvalidInputError("every point must be measured (finite) in every view")
        f = as_real_number(self.focal_px, "focal_px")
        if not (math.isfinite(f) and f > 0):
            raise InvalidInputError(f"focal_px must be a finite focal length > 0 px, got {f}")
        for key, val in (("T_world_cam", T), ("m", m), ("s_star", s)):
            object.__setattr__(self, key, readonly(val))
        object.__setattr__(self, "focal_px", f)

    @property
    def views(self) -> int:
        return self.m.shape[0]

    @property
    def baseline_m(self) -> float:
        """The largest distance between two camera centres of the exploration (m)."""
        c = self.T_world_cam[:, :3, 3]
        return float(np.max(np.linalg.norm(c[:, None] - c[None], axis=-1)))


@dataclass(frozen=True, eq=False)
class Triangulation:
    """X (n, 3) world points, cov (n, 3, 3), σ̂ (normalized units, raised to its upper
    confidence limit), the raw residual σ̂ in px and the degrees of freedom."""

    X: np.ndarray
    cov: np.ndarray
    sigma: float
    sigma_px_raw: float
    dof: int


def _exploration(exp) -> Exploration:
    if not isinstance(exp, Exploration):
        raise InvalidInputError(f"an Exploration is needed, got {type(exp).__name__}")
    return exp


def _reproject(X: np.ndarray, T: np.ndarray):
    """(m (K, n, 2), P (K, n, 3)) of world points X (n, 3) in cameras T (K, 4, 4)."""
    R, c = T[:, :3, :3], T[:, :3, 3]
    P = np.einsum("kji,knj->kni", R, X[None] - c[:, None])
    return P[..., :2] / P[..., 2:], P


def triangulate(exp: Exploration, iterations: int = 8, alpha: float = ALPHA) -> Triangulation:
    """Each point from its K views and the known poses (module docstring, step 1). Views
    without the parallax to intersect the rays are a DegenerateLayoutError."""
    exp = _exploration(exp)
    iterations = as_integer(iterations, "iterations", 0)
    alpha = check_alpha(alpha)
    T, m = exp.T_world_cam, exp.m
    K, n = m.shape[:2]
    R, c = T[:, :3, :3], T[:, :3, 3]
    d = np.einsum("kij,knj->kni", R, np.concatenate([m, np.ones((K, n, 1))], axis=-1))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    proj = np.eye(3) - d[..., :, None] * d[..., None, :]  # (K, n, 3, 3)
    try:
        X = np.linalg.solve(proj.sum(0), np.einsum("knij,kj->ni", proj, c)[..., None])[..., 0]
        for _ in range(iterations):
            mh, P = _reproject(X, T)
            J = _projection_jacobian(P, R)  # (K, n, 2, 3)
            r = (m - mh).reshape(K, n, 2)
            H = np.einsum("knai,knaj->nij", J, J)
            g = np.einsum("knai,kna->ni", J, r)
            X = X + np.linalg.solve(H, g[..., None])[..., 0]
        mh, P = _reproject(X, T)
        J = _projection_jacobian(P, R)
        H_inv = np.linalg.inv(np.einsum("knai,knaj->nij", J, J))
    except np.linalg.LinAlgError:
        raise DegenerateLayoutError(
            f"the {K} views do not triangulate the points (no parallax: baseline "
            f"{exp.baseline_m:.3g} m)"
        ) from None
    dof = 2 * n * K - 3 * n
    rss = float(np.sum((m - mh) ** 2))
    sigma_raw = math.sqrt(rss / dof) if dof > 0 else math.inf
    sigma = sigma_raw * chi2_upper_factor(dof, alpha)
    cov = sigma**2 * H_inv
    return Triangulation(readonly(X), readonly(cov), sigma, sigma_raw * exp.focal_px, dof)


def _projection_jacobian(P: np.ndarray, R: np.ndarray) -> np.ndarray:
    """∂π(Rᵀ(X − c))/∂X (K, n, 2, 3) at camera-frame points P (K, n, 3)."""
    x, y, z = P[..., 0], P[..., 1], P[..., 2]
    Jp = np.zeros((*P.shape[:-1], 2, 3))
    Jp[..., 0, 0] = 1.0 / z
    Jp[..., 1, 1] = 1.0 / z
    Jp[..., 0, 2] = -x / z**2
    Jp[..., 1, 2] = -y / z**2
    return np.einsum("knab,kcb->knac", Jp, R)  # dP/dX = Rᵀ: (Jp Rᵀ)_ac = Σ_b Jp_ab R_cb


# --- ẑ* by PnP of s* ----------------------------------------------------------------------
def pnp(s_star, X_world, T_init, iterations: int = 30, tol: float = 1e-13) -> np.ndarray:
    """T_world_cam whose projection of X_world is s* (Gauss–Newton: ξ = −L⁺(s − s*), the
    interaction matrix at the true depths of the current guess as Jacobian; T ← T exp(ξ)),
    from a rigid ``T_init`` (4×4), at most ``iterations`` (≥ 0) steps, until ‖ξ‖ < ``tol``."""
    s_star = as_points(s_star, "s_star")
    if s_star.ndim != 2:
        raise ShapeMismatchError(f"s_star must be one layout (n, 2), got {s_star.shape}")
    X_world = as_real(X_world, "X_world")
    if X_world.shape != (s_star.shape[0], 3) or not np.all(np.isfinite(X_world)):
        raise ShapeMismatchError(
            f"X_world must be {s_star.shape[0]} finite points (n, 3), got {X_world.shape}"
        )
    T = as_transform(T_init, "T_init")
    iterations = as_integer(iterations, "iterations", 0)
    tol = as_real_number(tol, "tol")
    if not tol > 0:
        raise InvalidInputError(f"tol must be > 0, got {tol}")
    target = s_star.ravel()
    for _ in range(iterations):
        P = transform_points(invert(T), X_world)
        s = P[:, :2] / P[:, 2:]
        r = s.ravel() - target
        xi = -least_squares(interaction_matrix(s, P[:, 2]), r)
        T = T @ se3_exp(xi)
        if float(xi @ xi) < tol**2:
            break
    return T


def desired_depths(s_star, X_world, T_init) -> tuple[np.ndarray, np.ndarray]:
    """(ẑ* (n,), T_world_cam* estimate) by PnP of s* against X_world."""
    T = pnp(s_star, X_world, T_init)
    return transform_points(invert(T), X_world)[:, 2], T


@dataclass(frozen=True, eq=False)
class DepthEstimate:
    """The off-line estimate: ẑ* (n,), the per-point bounds on |ẑ*_i/z*_i − 1| (n,), the
    relative standard deviations (n,), the triangulated points X_world (n, 3) and their
    covariance, the estimated desired pose, the estimated pixel noise (px, from the residuals),
    the views and the baseline (m)."""

    z_hat: np.ndarray
    bounds: np.ndarray
    rel_sd: np.ndarray
    X_world: np.ndarray
    cov_X: np.ndarray
    T_world_cam_star: np.ndarray
    sigma_px: float
    views: int
    baseline_m: float


def estimate_desired_depths(exp: Exploration, alpha: float = ALPHA, h: float = 1e-6):
    """Triangulate, PnP s*, propagate the bounds (module docstring, steps 1–3); ``h`` (m) the
    step of the central differences."""
    h = as_real_number(h, "h")
    if not (math.isfinite(h) and h > 0):
        raise InvalidInputError(f"the difference step h must be finite and > 0 m, got {h}")
    tri = triangulate(exp, alpha=alpha)
    z_hat, T_star = desired_depths(exp.s_star, tri.X, exp.T_world_cam[0])
    n = len(z_hat)
    G = np.zeros((n, n, 3))  # ∂ẑ*/∂X_j (j, i, axis)
    for j in range(n):
        for a in range(3):
            dX = np.zeros_like(tri.X)
            dX[j, a] = h
            zp, _ = desired_depths(exp.s_star, tri.X + dX, T_star)
            zm, _ = desired_depths(exp.s_star, tri.X - dX, T_star)
            G[:, j, a] = (zp - zm) / (2 * h)
    cov = np.einsum("ija,jab,kjb->ik", G, tri.cov, G)
    rel_sd = np.sqrt(np.maximum(np.diag(cov), 0.0)) / z_hat
    return DepthEstimate(
        readonly(z_hat),
        readonly(ratio_bound(rel_sd, n, alpha)),
        readonly(rel_sd),
        tri.X,
        tri.cov,
        readonly(T_star),
        tri.sigma * exp.focal_px,
        exp.views,
        exp.baseline_m,
    )


# --- the certificate -------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Certificate:
    """bounds (n,) on |ẑ_i/z_i − 1| against the certified margin ρ_lo at the estimate (and the
    paper's box bound there): ``holds`` iff every bound < ρ_lo."""

    z_hat: np.ndarray
    bounds: np.ndarray
    margin: float
    paper_margin: float

    @property
    def holds(self) -> bool:
        return bool(np.all(np.isfinite(self.bounds)) and np.all(self.bounds < self.margin))

    @property
    def worst_bound(self) -> float:
        return float(np.max(self.bounds))

    def to_dict(self) -> dict:
        return {
            "z_hat": self.z_hat.tolist(),
            "bounds": self.bounds.tolist(),
            "margin": self.margin,
            "paper_margin": self.paper_margin,
            "holds": self.holds,
        }


def as_bounds(bounds, shape: tuple) -> np.ndarray:
    """Per-point bounds on |ẑ_i/z_i − 1| of ``shape``: real, ≥ 0 (inf: no bound), never NaN."""
    b = as_real(bounds, "bounds")
    if b.shape != shape:
        raise ShapeMismatchError(f"{b.shape} bounds for {shape} depths")
    if np.any(np.isnan(b)):
        raise NonFiniteError("bounds hold NaN: no certificate")
    if np.any(b < 0):
        raise InvalidInputError(f"bounds on |ẑ/z − 1| must be ≥ 0, got {b}")
    return b


def certify(s_star, z_hat, bounds) -> Certificate:
    """The certificate of ẑ with per-point bounds at s* (module docstring)."""
    s = as_points(s_star, "s_star")
    z_hat = as_depths(z_hat, s.shape[0], "z_hat")
    b = as_bounds(bounds, z_hat.shape)
    lower, paper = certified_margin(s, z_hat)
    return Certificate(readonly(z_hat), readonly(b), lower, paper)


# --- ẑ(t) for CURRENT / MEAN: the estimated points carried by the known motion ----------------
@dataclass(frozen=True)
class CarriedDepths:
    """A depth source: the estimated points X (desired frame, (n, 3)) carried along the twist
    the rig achieved, ẑ(t)_i = Z of T_cam(t)_star X_i; ẑ* at s* = the estimate's ẑ*. The memo
    is the pose T_star_cam(t) (4×4)."""

    points_star: tuple

    def __post_init__(self) -> None:
        X = as_real(self.points_star, "carried points_star")
        if X.ndim != 2 or X.shape[1] != 3 or not np.all(np.isfinite(X)):
            raise ShapeMismatchError(f"carried points must be finite (n, 3), got {X.shape}")
        object.__setattr__(self, "points_star", tuple(map(tuple, X.tolist())))

    @classmethod
    def from_estimate(cls, est: DepthEstimate) -> CarriedDepths:
        X = transform_points(invert(est.T_world_cam_star), est.X_world)
        return cls(tuple(map(tuple, X.tolist())))

    def initial(self, s_hat_star, z_star) -> DepthState:
        X = np.array(self.points_star)
        return DepthState(X[:, 2].copy(), np.eye(4))

    def update(self, state: DepthState, inp: DepthInput) -> DepthState:
        dt = as_real_number(inp.dt, "Δt")
        T = state.memo @ se3_exp(dt * as_real(inp.twist, "twist"))
        Z = transform_points(invert(T), np.array(self.points_star))[:, 2]
        return DepthState(np.maximum(Z, 1e-6), T)

    def describe(self) -> str:
        return "triangulated points carried by the known motion"


# --- on-line: recursive inverse-depth estimation ---------------------------------------------
@dataclass(frozen=True, eq=False)
class FilterMemo:
    """The on-line estimator's state: inverse depths ρ̂ (n,), their variances (n,) (1/m²), the
    previous ŝ (n, 2), the innovation statistics (sum of squares, count) and the certificate of
    this step (None before any motion)."""

    rho: np.ndarray
    var: np.ndarray
    s_prev: np.ndarray | None
    rss: float = 0.0
    count: int = 0
    bounds: np.ndarray | None = None
    certificate: Certificate | None = None


@dataclass(frozen=True)
class InverseDepthFilter:
    """Recursive inverse-depth estimation (module docstring), a DepthSource.

    prior_depth_m: the initial guess Ẑ (m); prior_rel_sd: its relative uncertainty;
    process: random-walk variance of ρ per step (relative); certify_every: evaluate the
    certificate every this many updates (1: every step). The noise σ is estimated from the
    innovations (their RMS), never assumed."""

    prior_depth_m: float
    prior_rel_sd: float = 0.5
    process: float = 1e-10
    certify_every: int = 1
    alpha: float = ALPHA

    def __post_init__(self) -> None:
        for key in ("prior_depth_m", "prior_rel_sd", "process"):
            v = as_real_number(getattr(self, key), f"filter {key}")
            if not math.isfinite(v) or v < 0 or (v == 0 and key != "process"):
                raise InvalidInputError(f"filter {key} must be finite and > 0, got {v}")
            object.__setattr__(self, key, v)
        check_scale(self.prior_depth_m, "filter prior_depth_m", " m")
        object.__setattr__(
            self, "certify_every", as_integer(self.certify_every, "filter certify_every", 1)
        )
        object.__setattr__(self, "alpha", check_alpha(self.alpha, "filter alpha"))

    def initial(self, s_hat_star, z_star) -> DepthState:
        n = as_points(s_hat_star, "s_hat_star").shape[0]
        rho = np.full(n, 1.0 / self.prior_depth_m)
        var = (self.prior_rel_sd * rho) ** 2
        return DepthState(1.0 / rho, FilterMemo(rho, var, None))

    def update(self, state: DepthState, inp: DepthInput) -> DepthState:
        mem: FilterMemo = state.memo
        s = as_points(inp.s_hat, "s_hat")
        v, dt = as_real(inp.twist, "twist"), as_real_number(inp.dt, "Δt")
        rho, var = mem.rho.copy(), mem.var.copy()
        rss, count = mem.rss, mem.count
        if mem.s_prev is not None and float(v[:3] @ v[:3]) > 0:
            sp = mem.s_prev
            nu, w = v[:3], v[3:]
            sm = 0.5 * (sp + s)  # midpoint rule over the period (second-order accurate)
            drho = dt * (rho**2 * nu[2] + rho * (sm[:, 1] * w[0] - sm[:, 0] * w[1]))
            var = var + self.process * rho**2
            C = C_matrix(sm).reshape(-1, 2, 3)
            B = B_matrix(sm).reshape(-1, 2, 3)
            rho_m = rho + 0.5 * drho  # ρ at the midpoint; Δs = ρ_m φ + dt B ω
            phi = dt * (C @ nu)
            y = (s - sp) - dt * (B @ w)
            innov = y - rho_m[:, None] * phi
            rho = rho + drho
            sig2 = rss / count if count > 0 else float(np.mean(innov**2))
            sig2 = max(sig2, 1e-30)
            pp = np.einsum("ia,ia->i", phi, phi)
            gain = var / (sig2 + var * pp)
            rho = rho + gain * np.einsum("ia,ia->i", phi, innov)
            var = var * sig2 / (sig2 + var * pp)
            rss, count = rss + float(np.sum(innov**2)), count + innov.size
        z_hat = 1.0 / np.maximum(rho, 1e-9)
        bounds, cert = mem.bounds, mem.certificate
        if count > 0 and (count // s.size) % self.certify_every == 0:
            rel_sd = np.sqrt(var) / np.maximum(rho, 1e-9)
            bounds = readonly(ratio_bound(rel_sd, len(rho), self.alpha))
            cert = certify(s, z_hat, bounds)
        memo = FilterMemo(rho, var, s.copy(), rss, count, bounds, cert)
        return DepthState(z_hat, memo)

    def describe(self) -> str:
        return f"on-line inverse-depth filter (prior {self.prior_depth_m:.3g} m)"
