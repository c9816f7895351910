"""Reading a study file (the format: :mod:`scenarios.study.spec`): every key validated before
anything runs, a bad one a :class:`controllers.errors.ConfigurationError` of one line naming the
file and the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np

from controllers.errors import ConfigurationError, IBVSError
from controllers.ibvs import ConstantGain
from scenarios.core.scenario import Scenario
from scenarios.core.scenario_file import load_scenario, scenario_from_dict, show_toml_value
from scenarios.study import identity
from scenarios.study.spec import FACTOR_NAMES, FACTORS, Factor, Levels, StudySpec

_TOP_KEYS = ("name", "description", "seed", "replicates", "chunk_size", "steps", "base", "factors")
#: the most runs a study may have
MAX_RUNS = 10_000_000
#: the most chunks (Parquet parts, Dask tasks) a study may have: each is a file and a task
#: whose bookkeeping costs the client memory and time
MAX_CHUNKS = 100_000


def _fail(source: str, key: str, value, expected: str) -> ConfigurationError:
    shown = "" if value is _MISSING else f" = {show_toml_value(value)}"
    what = "missing; expected" if value is _MISSING else "expected"
    return ConfigurationError(f"{source}: {key}{shown}: {what} {expected}")


_MISSING = object()


def load_study(path: str | Path) -> StudySpec:
    """Read and validate a study file (ConfigurationError: one line naming the key)."""
    source = str(path)
    try:
        data = tomllib.loads(Path(path).read_bytes().decode("utf-8"))
    except OSError as exc:
        raise ConfigurationError(f"{source}: cannot read the file: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigurationError(f"{source}: not UTF-8 text: {exc.reason}") from None
    except tomllib.TOMLDecodeError as exc:
        msg = " ".join(str(exc).split())
        raise ConfigurationError(f"{source}: TOML syntax error: {msg}") from None
    return study_from_dict(data, source, Path(path).resolve().parent)


def study_from_dict(data: dict, source: str, folder: Path) -> StudySpec:
    """Validate the parsed study ``data``; ``folder`` resolves ``base.file``. Then its size
    (:data:`MAX_RUNS`, :data:`MAX_CHUNKS`), what the free camera can batch and whether the
    extreme levels can run (:mod:`scenarios.study.probe`), and its hash
    (:mod:`scenarios.study.identity`)."""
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
    factors, defaults = _factors(data, source, base)
    spec = StudySpec(name, desc, source, "", seed, reps, chunk, steps, base, factors)
    if spec.total_runs > MAX_RUNS:
        raise ConfigurationError(
            f"{source}: replicates = {reps}: the study would have {spec.total_runs} runs "
            f"(> {MAX_RUNS}); fewer levels or replicates"
        )
    n_chunks = -(-spec.total_runs // chunk)
    if n_chunks > MAX_CHUNKS:
        raise ConfigurationError(
            f"{source}: chunk_size = {chunk}: the study's {spec.total_runs} runs would make "
            f"{n_chunks} chunks (> {MAX_CHUNKS}, one Parquet part and one task each); a "
            f"chunk_size ≥ {-(-spec.total_runs // MAX_CHUNKS)}"
        )
    _check_worlds(spec, source)
    from scenarios.study.probe import check_levels

    check_levels(spec, source, defaults)
    try:
        parts = identity.hash_parts(spec)
    except ConfigurationError as exc:
        raise ConfigurationError(f"{source}: base: {exc}") from None
    return replace(spec, study_hash=identity.study_hash(parts), hash_parts=parts,
                   code_version=identity.code_version())  # fmt: skip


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


def _factors(data: dict, source: str, base: Scenario) -> tuple[dict, dict]:
    """The factors' levels (defaults filled in) and every factor's default value."""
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
    for model, limit, expected in _DEPTH_ERROR_LIMITS:
        if model in _values(out["depth_model"]) and _upper(out["depth_error"]) >= limit:
            raise _fail(source, "factors.depth_error", t.get("depth_error"), expected)
    return out, {name: defaults.get(name, f.default) for name, f in FACTORS.items()}


#: (depth model, the bound of depth_error it needs, what the message expects)
_DEPTH_ERROR_LIMITS = (
    ("uniform", 1.0, 'values < 1 with depth_model = "uniform" (ε ∈ (−ρ, ρ), ẑ > 0)'),
    ("planar", 60.0, 'a tilt < 60 (degrees) with depth_model = "planar"'),
)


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
            raise ConfigurationError(f"{where} = {show_toml_value(v)}: expected {expected}")
        ((how, arg),) = v.items()
        if how == "uniform":
            ok = isinstance(arg, list) and len(arg) == 2 and all(_is_num(a) for a in arg)
            if not (ok and arg[0] <= arg[1] and all(f.check(float(a)) is None for a in arg)):
                raise ConfigurationError(
                    f"{where}.uniform = {show_toml_value(arg)}: expected [low, high], low ≤ "
                    f"high, each {f.check(_probe(f))}"
                )
            return Levels(uniform=(float(arg[0]), float(arg[1])))
        ok = isinstance(arg, list) and len(arg) == 3 and all(_is_num(a) for a in arg[:2])
        if not (ok and _int(arg[2]) and 1 <= arg[2] <= 10_000):
            raise ConfigurationError(
                f"{where}.linspace = {show_toml_value(arg)}: expected [low, high, count in "
                "[1, 10000]]"
            )
        v = [float(x) for x in np.linspace(arg[0], arg[1], arg[2])]
    values = v if isinstance(v, list) else [v]
    typed = {"category": lambda x: isinstance(x, str), "number": _is_num, "integer": _int}
    out = []
    for x in values:
        if not typed[f.kind](x) or f.check(float(x) if f.kind == "number" else x) is not None:
            raise ConfigurationError(f"{where} = {show_toml_value(v)}: expected {expected}")
        out.append(float(x) if f.kind == "number" else x)
    if not out or len(set(out)) != len(out):
        raise ConfigurationError(
            f"{where} = {show_toml_value(v)}: expected distinct levels (at least one)"
        )
    return Levels(grid=tuple(out))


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
