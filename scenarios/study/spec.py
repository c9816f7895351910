"""Study files: a robustness study (many servo runs) written as a TOML file.

A study is a base scenario (a scenario file, or one inline) and the factors to vary. Each
factor is a fixed value, grid levels, or a seeded random draw per run::

    name = "a_depth_error"          # the data set's name (letters, digits, _ - .)
    description = "..."
    seed = 2003                     # root of numpy.random.SeedSequence (one child per run)
    replicates = 1000               # runs per grid cell (random draws differ between them)
    chunk_size = 2000               # runs per task (one Parquet part per chunk)
    steps = 600                     # optional: the iteration budget (default: the base's)

    [base]
    file = "../cases/free_paper_stable.toml"   # relative to this file; or [base.scenario]

    [factors]
    world = "free_camera"                       # a value: fixed
    interaction = ["desired", "current", "mean"]  # a list: grid levels
    depth_error = { linspace = [0.0, 0.9, 19] }   # grid levels lo, hi, count
    roll_deg = { uniform = [0.0, 180.0] }         # a seeded draw per run

Factors (name: meaning, unit; default):

* ``world``: ``"free_camera"`` (batched, :func:`controllers.kernels.servo_batch_kernel`),
  ``"panda_ideal"``, ``"panda_rendered"`` (one :func:`scenarios.core.runner.run` each); the base's;
* ``depth_model``: how ẑ = γ ⊙ Z is wrong, with γ drawn per run (see
  :mod:`scenarios.study.execute`): ``"uniform"`` γ_i = 1 + ε_i, ε_i ~ U(−ρ, ρ), ρ =
  ``depth_error``; ``"planar"`` the depths of the points' best-fit plane with its normal tilted
  by ``depth_error`` degrees about a random in-plane axis; ``"scale"`` γ = 1 + ``depth_error``
  (a constant factor: never changes stability, §III-A.2); ``"base"`` the base scenario's own ẑ*
  (``depth_error`` unused); default ``"uniform"``;
* ``depth_error``: the magnitude above (ρ, degrees, c − 1); default 0;
* ``interaction``: ``"desired"`` | ``"current"`` | ``"mean"`` L̂; ``gain``: λ (1/s);
* ``roll_deg``: start rotation about the optical axis (°, in [−360, 360]); ``rotation_deg``: a
  general start rotation (°, in [0, 180]) about a random axis; ``translation_mm``: a start
  translation (mm) in a random direction; ``distance_ratio``: the start camera at this × the
  desired distance to the target's centroid (moved along the optical axis); all composed with
  the base's start;
* ``layout_points``: 0 = the base target; n in [4, 64] = a seeded random layout of n points (as
  many as fit the base's camera: checked at load);
* ``noise_px``: Gaussian pixel noise σ (px, at most MAX_PIXEL_LENGTH = 10⁴, as in a scenario
  file); ``intrinsics_error``: K̂ = K with fx, fy × (1 + e).

Every key is validated before anything runs: :func:`scenarios.study.spec_file.load_study`
raises :class:`controllers.errors.ConfigurationError` with one line naming the file and the key.
So are the study's size (at most MAX_RUNS runs and MAX_CHUNKS chunks) and its extreme levels,
built as runs at load (:mod:`scenarios.study.probe`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from controllers.ibvs import InteractionChoice
from controllers.sensors import MAX_PIXEL_LENGTH
from scenarios.core.scenario import Scenario

WORLDS = ("free_camera", "panda_ideal", "panda_rendered")
DEPTH_MODELS = ("uniform", "planar", "scale", "base")
CHOICES = tuple(c.value for c in InteractionChoice)


@dataclass(frozen=True)
class Factor:
    """One factor: its kind (``"category"``, ``"number"``, ``"integer"``), unit, the check of a
    value (returns the reason it is wrong, or None) and its default."""

    name: str
    kind: str
    unit: str
    default: object
    check: object  # value -> str | None


def _one_of(choices):
    """The check of a category factor: the value is one of ``choices``."""
    return lambda v: None if v in choices else "one of " + ", ".join(f'"{c}"' for c in choices)


def _finite_and(ok, what: str):
    """The check of a number factor: the value is finite and ``ok(v)``, else ``what``."""
    return lambda v: None if math.isfinite(v) and ok(v) else what


def _layout_size(v) -> str | None:
    """The check of ``layout_points``: 0 (the base target) or a random layout of 4 to 64 (how
    many fit the base's camera is checked at load: :mod:`scenarios.study.probe`)."""
    return None if v == 0 or 4 <= v <= 64 else "0 (the base target) or an integer in [4, 64]"


def _in(lo: float, hi: float, what: str):
    """The check of a number factor in [lo, hi]."""
    return _finite_and(lambda v: lo <= v <= hi, what)


#: what noise_px expects: as a scenario file's (controllers.sensors.check_noise)
_NOISE = f"a number in [0, {MAX_PIXEL_LENGTH:g}] (px; not beyond any image)"
_FACTOR_LIST = (
    Factor("world", "category", "", None, _one_of(WORLDS)),
    Factor("depth_model", "category", "", "uniform", _one_of(DEPTH_MODELS)),
    Factor("depth_error", "number", "", 0.0, _finite_and(lambda v: v >= 0, "a number ≥ 0")),
    Factor("interaction", "category", "", None, _one_of(CHOICES)),
    Factor("gain", "number", "1/s", None, _finite_and(lambda v: v > 0, "a number > 0 (1/s)")),
    Factor("roll_deg", "number", "deg", 0.0, _in(-360, 360, "a number in [−360, 360] (°)")),
    Factor("rotation_deg", "number", "deg", 0.0, _in(0, 180, "an angle in [0, 180] (°)")),
    Factor("translation_mm", "number", "mm", 0.0, _finite_and(lambda v: v >= 0, "a number ≥ 0")),
    Factor("distance_ratio", "number", "", 1.0, _finite_and(lambda v: v > 0, "a number > 0")),
    Factor("layout_points", "integer", "", 0, _layout_size),
    Factor("noise_px", "number", "px", 0.0, _in(0, MAX_PIXEL_LENGTH, _NOISE)),
    Factor("intrinsics_error", "number", "", 0.0, _finite_and(lambda v: v > -1, "a number > −1")),
)
FACTORS = {f.name: f for f in _FACTOR_LIST}
#: the order of a row's factor columns
FACTOR_NAMES = tuple(FACTORS)


@dataclass(frozen=True)
class Levels:
    """A factor's values: ``grid`` levels (a fixed value is one level) or a ``uniform`` draw
    in [low, high] per run (numbers only)."""

    grid: tuple | None = None
    uniform: tuple[float, float] | None = None

    @property
    def size(self) -> int:
        return 1 if self.grid is None else len(self.grid)


@dataclass(frozen=True, eq=False)
class StudySpec:
    """A validated study: the base scenario, the factors' levels, the run count and seeds.

    Runs are numbered 0 … N−1: run i is grid cell ``i // replicates`` (grid factors in file
    order, the last varying fastest) and its seed is the SeedSequence child i of ``seed``.
    """

    name: str
    description: str
    source: str
    #: the hash of everything the rows depend on (:mod:`scenarios.study.identity`)
    study_hash: str
    seed: int
    replicates: int
    chunk_size: int
    steps: int
    base: Scenario
    factors: dict  # name -> Levels (every factor, defaults filled in)
    #: the hashed parts ("spec", "base", "code") and the code version (identity module)
    hash_parts: dict = field(default_factory=dict)
    code_version: dict = field(default_factory=dict)

    @property
    def grid_names(self) -> tuple[str, ...]:
        return tuple(k for k, v in self.factors.items() if v.grid is not None and v.size > 1)

    @property
    def cells(self) -> int:
        return math.prod(self.factors[k].size for k in self.grid_names)

    @property
    def total_runs(self) -> int:
        return self.cells * self.replicates

    def chunks(self) -> list[tuple[int, int, int]]:
        """(chunk index, first run, end run) of every chunk."""
        n, c = self.total_runs, self.chunk_size
        return [(k, a, min(a + c, n)) for k, a in enumerate(range(0, n, c))]

    def seeds(self, start: int, stop: int) -> np.ndarray:
        """The runs' seeds (int64 ≥ 0): child i of SeedSequence(seed), i.e. SeedSequence(seed,
        spawn_key=(i,)) — the same as SeedSequence(seed).spawn(N)[i], computed per chunk."""
        out = np.empty(stop - start, np.int64)
        for j, i in enumerate(range(start, stop)):
            state = np.random.SeedSequence(self.seed, spawn_key=(i,)).generate_state(1, np.uint64)
            out[j] = int(state[0] >> np.uint64(1))
        return out

    def runs(self, start: int, stop: int) -> dict:
        """The factor columns (arrays, one value per run) and ``run`` / ``seed`` of runs
        [start, stop). Random factors are drawn from default_rng([seed, 1]) of each run, in the
        order of FACTOR_NAMES."""
        idx = np.arange(start, stop)
        seeds = self.seeds(start, stop)
        cols: dict = {"run": idx.astype(np.int64), "seed": seeds}
        cell = idx // self.replicates
        sizes = [self.factors[k].size for k in self.grid_names]
        coords = np.unravel_index(cell, sizes) if sizes else ()
        where = dict(zip(self.grid_names, coords))
        draws = [np.random.default_rng([int(s), 1]) for s in seeds]
        for name in FACTOR_NAMES:
            lv = self.factors[name]
            if lv.uniform is not None:
                lo, hi = lv.uniform
                cols[name] = np.array([r.uniform(lo, hi) for r in draws])
            elif name in where:
                cols[name] = np.asarray(lv.grid, dtype=object)[where[name]]
            else:
                cols[name] = np.full(len(idx), lv.grid[0], dtype=object)
            dtype = {"number": float, "integer": np.int64, "category": str}[FACTORS[name].kind]
            cols[name] = np.asarray(cols[name]).astype(dtype)
        return cols

    def scenario_for(self, world: str) -> Scenario:
        """The base scenario in ``world`` (features and budget set)."""
        scn = self.base
        if world == "free_camera":
            return replace(scn, world="free_camera", features="ideal", steps=self.steps)
        features = "ideal" if world == "panda_ideal" else "rendered"
        return replace(scn, world="panda", features=features, steps=self.steps)
