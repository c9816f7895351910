"""A study's identity: the hash of everything its rows depend on.

The study hash (:func:`study_hash`) covers three parts, each a SHA-256 of a canonical JSON dump:

* ``spec``: the study's name, seed, replicates, chunk size, step budget and every factor's
  levels (defaults filled in) — not the study file's bytes, so a comment or the description
  may change, a value may not;
* ``base``: the *resolved* base scenario (:func:`canonical` of every field of the
  :class:`scenarios.core.scenario.Scenario`, arrays by their bytes): whether it comes from a
  file, a changed file, or a file that includes data (the paper layout), what is hashed is what
  the runs use;
* ``code``: :func:`code_version` — the package's version, the versions of the libraries that
  compute rows (NumPy, MuJoCo, Pinocchio, OpenCV) and the SHA-256 of the source that computes
  rows: every file of ``controllers/``, ``sim/``, ``scenarios/core/``, the assets, and the
  row-computing modules of ``scenarios/study/`` (spec, spec_file, probe, problem, chunk,
  dataset, identity) — not the report's.

``_study.json`` (the manifest) and every Parquet part carry the study hash; ``--resume`` and
the report refuse what carries another (:mod:`scenarios.study.dataset`). The code part is the
client's: the workers of a cluster must run the same commit (docs/studies.md).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import json
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

from controllers.errors import ConfigurationError

#: the distribution whose version is part of the code version (pyproject.toml)
PACKAGE = "ibvs-depth-robustness"
#: libraries whose version changes rows (random draws, linear algebra, physics, detection)
LIBRARIES = ("numpy", "mujoco", "pin", "opencv-python-headless")
#: the modules of scenarios/study that compute rows (the report's are left out)
ROW_MODULES = ("spec", "spec_file", "probe", "problem", "chunk", "dataset", "identity")
#: length (hex digits) of the study hash
HASH_DIGITS = 32


def canonical(obj):
    """``obj`` as plain JSON data that is equal for equal values: dataclasses field by field
    (with their type's name), enums by name, floats exactly, arrays by dtype, shape and bytes.
    ConfigurationError for what has no such form (a plain callable)."""
    if obj is None or isinstance(obj, bool | int | str):
        return obj
    if isinstance(obj, float):
        return repr(obj)  # exact, and inf / nan as text
    if isinstance(obj, np.generic):
        return canonical(obj.item())
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        return {"ndarray": [a.dtype.str, list(a.shape), hashlib.sha256(a.tobytes()).hexdigest()]}
    if isinstance(obj, enum.Enum):
        return {"enum": f"{type(obj).__qualname__}.{obj.name}"}
    if isinstance(obj, Path):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        fields = {f.name: canonical(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
        return {"type": _name(type(obj)), "fields": fields}
    if isinstance(obj, list | tuple):
        return [canonical(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): canonical(v) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    raise ConfigurationError(
        f"the study hash cannot cover a {_name(type(obj))} (only data: numbers, arrays, "
        "dataclasses); give the base scenario as a file"
    )


def _name(t: type) -> str:
    return f"{t.__module__}.{t.__qualname__}"


def digest(data) -> str:
    """SHA-256 (hex) of the canonical JSON of ``data``."""
    text = json.dumps(canonical(data), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def _roots() -> list[Path]:
    """The folders and files whose bytes are the source part of the code version."""
    import controllers
    import scenarios.core
    import sim
    from controllers.assets import assets_dir

    study = Path(__file__).resolve().parent
    roots = [Path(m.__file__).resolve().parent for m in (controllers, sim, scenarios.core)]
    roots += [study / f"{m}.py" for m in ROW_MODULES]
    try:
        roots.append(assets_dir())
    except ConfigurationError:  # no assets: the runs that need them fail on their own
        pass
    return roots


@functools.lru_cache(maxsize=1)
def _source_hash() -> str:
    h = hashlib.sha256()
    for root in _roots():
        files = [root] if root.is_file() else sorted(root.rglob("*"))
        for f in files:
            if f.is_file() and "__pycache__" not in f.parts and f.suffix not in (".pyc", ".pyo"):
                rel = f.relative_to(root.parent).as_posix()
                h.update(rel.encode() + b"\0" + hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "absent"


def versions() -> dict:
    """The versions of the package, Python and :data:`LIBRARIES`."""
    return {
        "package": _version(PACKAGE),
        "python": "{}.{}".format(*sys.version_info[:2]),
        **{lib: _version(lib) for lib in LIBRARIES},
    }


def code_version() -> dict:
    """The code that computes rows: :func:`versions` and the SHA-256 of its source (module
    docstring)."""
    return {**versions(), "source": _source_hash()}


def spec_data(spec) -> dict:
    """What of a :class:`scenarios.study.spec.StudySpec` (but its base) decides its rows and
    its parts."""
    factors = {
        name: {"grid": list(lv.grid)} if lv.grid is not None else {"uniform": list(lv.uniform)}
        for name, lv in spec.factors.items()
    }
    return {
        "name": spec.name,
        "seed": spec.seed,
        "replicates": spec.replicates,
        "chunk_size": spec.chunk_size,
        "steps": spec.steps,
        "factors": factors,
    }


def hash_parts(spec) -> dict[str, str]:
    """The three hashed parts of a study (module docstring)."""
    return {"spec": digest(spec_data(spec)), "base": digest(spec.base), "code": digest(
        code_version())}  # fmt: skip


def study_hash(parts: dict[str, str]) -> str:
    """The study hash of its :func:`hash_parts`."""
    return digest({k: parts[k] for k in ("spec", "base", "code")})[:HASH_DIGITS]
