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

* ``world``: ``"free_camera"`` (batched, :func:`controllers.batch.servo_batch`),
  ``"panda_ideal"``, ``"panda_rendered"`` (one :func:`scenarios.core.runner.run` each); the base's;
* ``depth_model``: how ẑ = γ ⊙ Z is wrong, with γ drawn per run (see
  :mod:`scenarios.study.execute`): ``"uniform"`` γ_i = 1 + ε_i, ε_i ~ U(−ρ, ρ), ρ =
  ``depth_error``; ``"planar"`` the depths of the points' best-fit plane with its normal tilted
  by ``depth_error`` degrees about a random in-plane axis; ``"scale"`` γ = 1 + ``depth_error``
  (a constant factor: never changes stability, §III-A.2); ``"base"`` the base scenario's own ẑ*
  (``depth_error`` unused); default ``"uniform"``;
* ``depth_error``: the magnitude above (ρ, degrees, c − 1); default 0;
* ``interaction``: ``"desired"`` | ``"current"`` | ``"mean"`` L̂; ``gain``: λ (1/s);
* ``roll_deg``: start rotation about the optical axis (°); ``rotation_deg``: a general start
  rotation (°) about a random axis; ``translation_mm``: a start translation (mm) in a random
  direction; ``distance_ratio``: the start camera at this × the desired distance to the
  target's centroid (moved along the optical axis); all composed with the base's start;
* ``layout_points``: 0 = the base target; n ≥ 4 = a seeded random layout of n points;
* ``noise_px``: Gaussian pixel noise σ (px); ``intrinsics_error``: K̂ = K with fx, fy × (1 + e).

Every key is validated before anything runs: :func:`load_study` raises
:class:`controllers.errors.ConfigurationError` with one line naming the file and the key.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from controllers.errors import ConfigurationError, IBVSError
from controllers.ibvs import ConstantGain, InteractionChoice
from scenarios.core.scenario import Scenario
from scenarios.core.scenario_file import load_scenario, scenario_from_dict

WORLDS = ("free_camera", "panda_ideal", "panda_rendered")
DEPTH_MODELS = ("uniform", "planar", "scale", "base")
CHOICES = tuple(c.value for c in InteractionChoice)
_TOP_KEYS = ("name", "description", "seed", "replicates", "chunk_size", "steps", "base", "factors")
MAX_RUNS = 10_000_000


@dataclass(frozen=True)
class Factor:
    """One factor: its kind (``"category"``, ``"number"``, ``"integer"``), unit, the check of a
    value (returns the reason it is wrong, or None) and its default."""

    name: str
    kind: str
    unit: str
    default: object
    check: object  # value -> str | None


def _in(choices):
    return lambda v: None if v in choices else "one of " + ", ".join(f'"{c}"' for c in choices)


def _num(ok, what):
    return lambda v: None if math.isfinite(v) and ok(v) else what


FACTORS = {
    f.name: f
    for f in (
        Factor("world", "category", "", None, _in(WORLDS)),
        Factor("depth_model", "category", "", "uniform", _in(DEPTH_MODELS)),
        Factor("depth_error", "number", "", 0.0, _num(lambda v: v >= 0, "a number ≥ 0")),
        Factor("interaction", "category", "", None, _in(CHOICES)),
        Factor("gain", "number", "1/s", None, _num(lambda v: v > 0, "a number > 0 (1/s)")),
        Factor("roll_deg", "number", "deg", 0.0, _num(lambda v: True, "a finite number (°)")),
        Factor("rotation_deg", "number", "deg", 0.0, _num(lambda v: v >= 0, "a number ≥ 0 (°)")),
        Factor("translation_mm", "number", "mm", 0.0, _num(lambda v: v >= 0, "a number ≥ 0")),
        Factor("distance_ratio", "number", "", 1.0, _num(lambda v: v > 0, "a number > 0")),
        Factor(
            "layout_points",
            "integer",
            "",
            0,
            lambda v: (
                None if v == 0 or 4 <= v <= 64 else "0 (the base target) or an integer in [4, 64]"
            ),
        ),
        Factor("noise_px", "number", "px", 0.0, _num(lambda v: v >= 0, "a number ≥ 0 (px)")),
        Factor("intrinsics_error", "number", "", 0.0, _num(lambda v: v > -1, "a number > −1")),
    )
}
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
    text_hash: str
    seed: int
    replicates: int
    chunk_size: int
    steps: int
    base: Scenario
    factors: dict  # name -> Levels (every factor, defaults filled in)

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


# --- reading ---------------------------------------------------------------------------------
def _fail(source: str, key: str, value, expected: str) -> ConfigurationError:
    from scenarios.core.scenario_file import _show

    shown = "" if value is _MISSING else f" = {_show(value)}"
    what = "missing; expected" if value is _MISSING else "expected"
    return ConfigurationError(f"{source}: {key}{shown}: {what} {expected}")


_MISSING = object()


def load_study(path: str | Path) -> StudySpec:
    """Read and validate a study file (ConfigurationError: one line naming the key)."""
    source = str(path)
    try:
        raw = Path(path).read_bytes()
        data = tomllib.loads(raw.decode("utf-8"))
    except OSError as exc:
        raise ConfigurationError(f"{source}: cannot read the file: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigurationError(f"{source}: not UTF-8 text: {exc.reason}") from None
    except tomllib.TOMLDecodeError as exc:
        msg = " ".join(str(exc).split())
        raise ConfigurationError(f"{source}: TOML syntax error: {msg}") from None
    return study_from_dict(data, source, Path(path).resolve().parent, hashlib.sha256(raw))


def study_from_dict(data: dict, source: str, folder: Path, digest=None) -> StudySpec:
    """Validate the parsed study ``data``; ``folder`` resolves ``base.file``."""
    for key in data:
        if key not in _TOP_KEYS:
            raise ConfigurationError(
                f"{source}: {key}: unknown key; expected one of: {', '.join(_TOP_KEYS)}"
            )
    name = _top(
        data,
        source,
        "name",
        _MISSING,
        lambda v: isinstance(v, str) and v != "" and all(c.isalnum() or c in "_-." for c in v),
        "a non-empty name (letters, digits, _ - .)",
    )
    desc = _top(data, source, "description", "", lambda v: isinstance(v, str), "a string")
    seed = _top(data, source, "seed", 0, lambda v: _int(v) and v >= 0, "an integer ≥ 0")
    reps = _top(data, source, "replicates", 1, lambda v: _int(v) and v >= 1, "an integer ≥ 1")
    chunk = _top(
        data,
        source,
        "chunk_size",
        1000,
        lambda v: _int(v) and 1 <= v <= 10**6,
        "an integer in [1, 1000000]",
    )
    base = _base(data, source, folder)
    steps = _top(data, source, "steps", base.steps, lambda v: _int(v) and v >= 1, "an integer ≥ 1")
    factors = _factors(data, source, base)
    digest = digest or hashlib.sha256(repr(sorted(data.items())).encode())
    spec = StudySpec(
        name, desc, source, digest.hexdigest()[:16], seed, reps, chunk, steps, base, factors
    )
    if spec.total_runs > MAX_RUNS:
        raise ConfigurationError(
            f"{source}: replicates = {reps}: the study would have {spec.total_runs} runs "
            f"(> {MAX_RUNS}); fewer levels or replicates"
        )
    _check_worlds(spec, source)
    return spec


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _top(data, source, key, default, ok, expected):
    if key not in data:
        if default is _MISSING:
            raise _fail(source, key, _MISSING, expected)
        return default
    v = data[key]
    if not ok(v):
        raise _fail(source, key, v, expected)
    return v


def _base(data: dict, source: str, folder: Path) -> Scenario:
    b = data.get("base", _MISSING)
    if b is _MISSING or not isinstance(b, dict):
        raise _fail(source, "base", b, 'a table with file = "scenario.toml" or [base.scenario]')
    for key in b:
        if key not in ("file", "scenario"):
            raise ConfigurationError(
                f"{source}: base.{key}: unknown key; expected file or scenario"
            )
    if ("file" in b) == ("scenario" in b):
        raise _fail(source, "base", b, 'exactly one of file = "..." or [base.scenario]')
    try:
        if "file" in b:
            if not isinstance(b["file"], str):
                raise _fail(source, "base.file", b["file"], "a path (string)")
            path = Path(b["file"])
            return load_scenario(path if path.is_absolute() else folder / path)
        if not isinstance(b["scenario"], dict):
            raise _fail(source, "base.scenario", b["scenario"], "a table (a scenario file's keys)")
        return scenario_from_dict(b["scenario"], f"{source}: base.scenario")
    except ConfigurationError as exc:
        if str(exc).startswith(source):
            raise
        raise ConfigurationError(f"{source}: base: {exc}") from None


def _factors(data: dict, source: str, base: Scenario) -> dict:
    t = data.get("factors", {})
    if not isinstance(t, dict):
        raise _fail(source, "factors", t, "a table [factors]")
    for key in t:
        if key not in FACTORS:
            raise ConfigurationError(
                f"{source}: factors.{key}: unknown factor; expected one of: "
                + ", ".join(FACTOR_NAMES)
            )
    defaults = {
        "world": "free_camera"
        if base.world == "free_camera"
        else ("panda_ideal" if base.features == "ideal" else "panda_rendered"),
        "interaction": base.choice.value,
        "gain": _base_gain(base),
    }
    out = {}
    for name, f in FACTORS.items():
        default = defaults.get(name, f.default)
        out[name] = (
            _levels(f, t[name], f"{source}: factors.{name}")
            if name in t
            else Levels(grid=(default,))
        )
        if out[name].grid is not None and None in out[name].grid:
            raise ConfigurationError(
                f"{source}: factors.{name}: the base's law has no constant gain; give a gain"
            )
    err = out["depth_error"]
    if "uniform" in _values(out["depth_model"]) and _upper(err) >= 1:
        raise _fail(
            source,
            "factors.depth_error",
            t.get("depth_error"),
            'values < 1 with depth_model = "uniform" (ε ∈ (−ρ, ρ), ẑ > 0)',
        )
    if "planar" in _values(out["depth_model"]) and _upper(err) >= 60:
        raise _fail(
            source,
            "factors.depth_error",
            t.get("depth_error"),
            'a tilt < 60 (degrees) with depth_model = "planar"',
        )
    return out


def _base_gain(base: Scenario):
    return float(base.gain.lam) if isinstance(base.gain, ConstantGain) else None


def _values(lv: Levels) -> tuple:
    return lv.grid if lv.grid is not None else ()


def _upper(lv: Levels) -> float:
    return lv.uniform[1] if lv.uniform is not None else max(float(v) for v in lv.grid)


def _levels(f: Factor, v, where: str) -> Levels:
    """The levels of factor ``f`` read from ``v`` (``where``: "file: factors.name")."""
    kind = {"category": "a string", "number": "a number", "integer": "an integer"}[f.kind]
    expected = f"{kind} ({f.check(_probe(f))}) or a list of them"
    if f.kind == "number":
        expected += ", { uniform = [low, high] } or { linspace = [low, high, count] }"
    if isinstance(v, dict):
        if f.kind != "number" or len(v) != 1 or next(iter(v)) not in ("uniform", "linspace"):
            raise ConfigurationError(f"{where} = {_shown(v)}: expected {expected}")
        ((how, arg),) = v.items()
        if how == "uniform":
            ok = isinstance(arg, list) and len(arg) == 2 and all(_is_num(a) for a in arg)
            if not (ok and arg[0] <= arg[1] and all(f.check(float(a)) is None for a in arg)):
                raise ConfigurationError(
                    f"{where}.uniform = {_shown(arg)}: expected [low, high], low ≤ high, each "
                    f"{f.check(_probe(f))}"
                )
            return Levels(uniform=(float(arg[0]), float(arg[1])))
        ok = isinstance(arg, list) and len(arg) == 3 and all(_is_num(a) for a in arg[:2])
        if not (ok and _int(arg[2]) and 1 <= arg[2] <= 10_000):
            raise ConfigurationError(
                f"{where}.linspace = {_shown(arg)}: expected [low, high, count in [1, 10000]]"
            )
        v = [float(x) for x in np.linspace(arg[0], arg[1], arg[2])]
    values = v if isinstance(v, list) else [v]
    typed = {"category": lambda x: isinstance(x, str), "number": _is_num, "integer": _int}
    out = []
    for x in values:
        if not typed[f.kind](x) or f.check(float(x) if f.kind == "number" else x) is not None:
            raise ConfigurationError(f"{where} = {_shown(v)}: expected {expected}")
        out.append(float(x) if f.kind == "number" else x)
    if not out or len(set(out)) != len(out):
        raise ConfigurationError(f"{where} = {_shown(v)}: expected distinct levels (at least one)")
    return Levels(grid=tuple(out))


def _shown(v) -> str:
    from scenarios.core.scenario_file import _show

    return _show(v)


def _probe(f: Factor):
    return {"category": "?", "number": math.nan, "integer": -1}[f.kind]


def _is_num(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _check_worlds(spec: StudySpec, source: str) -> None:
    """What the batched free camera cannot do is said now, not after hours of runs."""
    base = spec.base
    if "free_camera" in _values(spec.factors["world"]):
        problems = []
        if math.isfinite(base.limit.max_linear) or math.isfinite(base.limit.max_angular):
            problems.append("law.max_linear_m_s / max_angular_rad_s = inf (no twist saturation)")
        if base.hold_convergence:
            problems.append("criteria.hold_to_end = false")
        if base.integrator != "exp":
            problems.append('integrator = "exp"')
        if problems:
            raise ConfigurationError(
                f'{source}: factors.world = "free_camera": the batched free camera needs a '
                f"base with " + ", ".join(problems)
            )
    try:
        for world in _values(spec.factors["world"]):
            spec.scenario_for(world)
    except IBVSError as exc:
        raise ConfigurationError(f"{source}: factors.world: {exc}") from None
