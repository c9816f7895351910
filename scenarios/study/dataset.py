"""A study's data set on disk: the rows' schema, one Parquet part per chunk, the manifest.

A chunk's rows are one Arrow table of :data:`SCHEMA`, written by the client as
``part-<chunk>.parquet`` through a temporary name and a rename (a part is whole or absent),
with CRC page checksums, and in its schema metadata the study hash, its chunk index and its
run range. ``_study.json`` (the manifest, :data:`MANIFEST`) records the study hash, its parts,
the run count and the study file (its path and text, so that a run can be replayed:
:mod:`scenarios.study.replay`). Everything that is not a part starts with ``_`` (the
manifest, ``_rejected/``, the report's ``_report/``) or ``.`` (a part being written), so that
Parquet readers skip it: ``pyarrow.parquet.read_table(DIR)`` reads the folder as one table
(docs/studies.md). A folder with the ``study.json`` of format 2 is refused as an older format.

Nothing is counted unless it is verified (:func:`check_part`): a part is read whole, its pages
checked against their checksums, its hash, chunk and run range against the manifest's, its run
column against its range. ``--resume`` (:func:`prepare_out`) recomputes a part that fails (a
foreign, duplicated, out-of-range or corrupt one is moved to ``_rejected/`` first) and refuses a
folder whose manifest is of another study (naming what changed: the study's values, the
resolved base scenario, or the code) or unreadable; :func:`read_dataset` (the report) refuses
any such part or manifest in one line.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from controllers.errors import ConfigurationError
from scenarios.study.spec import FACTOR_NAMES, FACTORS, StudySpec

_ARROW = {"number": pa.float64(), "integer": pa.int64(), "category": pa.string()}
#: The columns after the factors: (name, Arrow type, meaning). Documented in docs/studies.md
#: (tested); null where the value does not exist (a run that could not start, a rate that
#: could not be measured).
COLUMNS = (
    ("n_points", pa.int64(), "points of the layout"),
    ("pred_max_real", pa.float64(), "max Re eig Q at s* (the local prediction)"),
    ("pred_stable", pa.bool_(), "pred_max_real < 0"),
    ("pred_routh_hurwitz", pa.bool_(), "Routh–Hurwitz on Q11"),
    ("pred_margin", pa.float64(), "Σμ|δ| (null when K̂ ≠ K)"),
    ("pred_rate", pa.float64(), "r_c = λ max Re μ (1/s)"),
    ("pred_rate_sampled", pa.float64(), "r_s = max ln|1 + λΔt μ| / Δt (1/s)"),
    ("outcome", pa.string(), "controllers.outcome.Outcome's value"),
    ("outcome_iteration", pa.int64(), "the iteration of the decision"),
    ("iterations", pa.int64(), "iterations run"),
    ("reached_iteration", pa.int64(), "first iteration within tolerance (−1: never)"),
    ("horizon", pa.int64(), "where the run is judged (exclusive; beyond cap: undecidable in it)"),
    ("decide_steps", pa.int64(), "N = ceil(ln F / (|r_s| Δt)) (−1: none)"),
    ("cap", pa.int64(), "the study's step budget"),
    ("obs_rate", pa.float64(), "observed rate of ‖p − p*‖ (1/s; null: not measurable)"),
    ("rate_window_start", pa.int64(), "first iteration of its window (−1: none)"),
    ("rate_window_end", pa.int64(), "last iteration of its window (−1: none)"),
    ("dominant_share", pa.float64(), "dominant mode's share of ‖p − p*‖ (window start)"),
    ("final_feature_error_px", pa.float64(), "‖p − p*‖ at the end (px)"),
    ("final_translation_error_mm", pa.float64(), "‖t‖ at the end (mm)"),
    ("final_rotation_error_deg", pa.float64(), "‖θu‖ at the end (°)"),
    ("min_feature_error_px", pa.float64(), "closest approach ‖p − p*‖ (px)"),
    ("max_retreat_mm", pa.float64(), "largest −t_z in the desired frame, start included (mm)"),
    ("run_time_s", pa.float64(), "wall time (s; a batch's shared evenly)"),
)
#: One row per run: its index, chunk and seed, every factor, then :data:`COLUMNS`. Every
#: column is typed here (the parts carry this schema, whatever their values: a column of nulls
#: keeps its type).
SCHEMA = pa.schema(
    [("run", pa.int64()), ("chunk", pa.int64()), ("seed", pa.int64())]
    + [(n, _ARROW[FACTORS[n].kind]) for n in FACTOR_NAMES]
    + [(n, t) for n, t, _ in COLUMNS]
)
#: the columns that depend on the machine, not on the study (left out of comparisons)
TIMING_COLUMNS = ("run_time_s",)


#: the schema metadata of a part: the study hash, its chunk index, its runs "start:stop"
META_HASH, META_CHUNK, META_RUNS = b"ibvs_study.hash", b"ibvs_study.chunk", b"ibvs_study.runs"
#: the manifest's name, its format ("format"), and the name of the older format's manifest
MANIFEST, MANIFEST_FORMAT, OLD_MANIFEST = "_study.json", 3, "study.json"
#: where --resume moves the parts it refuses (a folder Parquet readers skip)
REJECTED = "_rejected"
_PART_NAME = re.compile(r"part-(\d{6})\.parquet")


def part_path(out: Path, k: int) -> Path:
    return Path(out) / f"part-{k:06d}.parquet"


def chunk_range(k: int, total_runs: int, chunk_size: int) -> tuple[int, int]:
    """Runs [start, stop) of chunk k."""
    return k * chunk_size, min((k + 1) * chunk_size, total_runs)


def write_part(out: Path, k: int, table: pa.Table, study_hash: str, start: int, stop: int) -> Path:
    """Write chunk k's table (its runs [start, stop) of the study ``study_hash``) to a temporary
    name, then rename it (a part is whole or absent), with page checksums and its metadata.
    ConfigurationError if the table is not those runs (a task's result is checked too)."""
    why = _check_rows(table, k, start, stop)
    if why is not None:
        raise ConfigurationError(
            f"chunk {k}: the computed rows are not runs {start}–{stop - 1}: {why}"
        )
    meta = {META_HASH: study_hash.encode(), META_CHUNK: str(k).encode(),
            META_RUNS: f"{start}:{stop}".encode()}  # fmt: skip
    path = part_path(out, k)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table.replace_schema_metadata(meta), tmp, write_page_checksum=True)
    os.replace(tmp, path)
    return path


def _check_rows(table: pa.Table, k: int, start: int, stop: int) -> str | None:
    """Why ``table`` is not the rows of chunk k, runs [start, stop) (None: it is)."""
    if not table.schema.remove_metadata().equals(SCHEMA):
        return "not the study schema"
    if table.num_rows != stop - start:
        return f"{table.num_rows} rows, not {stop - start}"
    if table.column("run").to_pylist() != list(range(start, stop)):
        return f"its run column is not {start}–{stop - 1} (duplicated or missing runs)"
    if set(table.column("chunk").to_pylist()) - {k}:
        return f"its chunk column is not {k}"
    return None


def check_part(path: Path, study_hash: str, total_runs: int, chunk_size: int):
    """``(table, None)`` if the part at ``path`` is verified (module docstring), else
    ``(None, why)``."""
    m = _PART_NAME.fullmatch(Path(path).name)
    if m is None:
        return None, "not a part's name (part-NNNNNN.parquet): a copy?"
    k = int(m.group(1))
    start, stop = chunk_range(k, total_runs, chunk_size)
    if start >= total_runs:
        return None, f"chunk {k} is out of range (the study has {-(-total_runs // chunk_size)})"
    try:
        meta = pq.read_schema(path).metadata or {}
        if meta.get(META_HASH) != study_hash.encode():
            h = meta.get(META_HASH, b"none").decode(errors="replace")
            return None, f"a part of another study (hash {h} ≠ {study_hash})"
        if (
            meta.get(META_CHUNK) != str(k).encode()
            or meta.get(META_RUNS) != f"{start}:{stop}".encode()
        ):
            return None, f"holds another chunk than {k} (a copy?)"
        table = pq.read_table(path, page_checksum_verification=True)
    except (OSError, pa.ArrowException) as exc:
        return None, f"unreadable ({' '.join(str(exc).split())})"
    why = _check_rows(table, k, start, stop)
    return (None, why) if why else (table.replace_schema_metadata(None), None)


def scan_parts(out: Path, manifest: dict):
    """(verified parts {chunk: table}, rejected [(path, why)]) of a study folder."""
    good, bad = {}, []
    for p in sorted(Path(out).glob("part-*.parquet")):
        table, why = check_part(p, manifest["study_hash"], manifest["total_runs"],
                                manifest["chunk_size"])  # fmt: skip
        if why is None:
            good[int(p.name[5:11])] = table
        else:
            bad.append((p, why))
    return good, bad


def manifest(spec: StudySpec) -> dict:
    return {
        "format": MANIFEST_FORMAT,
        "name": spec.name,
        "description": spec.description,
        "study_hash": spec.study_hash,
        "hash_parts": spec.hash_parts,
        "code_version": spec.code_version,
        "total_runs": spec.total_runs,
        "chunk_size": spec.chunk_size,
        "chunks": len(spec.chunks()),
        "steps": spec.steps,
        "grid": list(spec.grid_names),
        "replicates": spec.replicates,
        "study_file": study_file(spec),
    }


def study_file(spec: StudySpec) -> dict | None:
    """The study file of ``spec`` (its absolute path and its text), None when it was not read
    from a file: what :mod:`scenarios.study.replay` rebuilds a run from."""
    path = Path(spec.source)
    try:
        return {"path": str(path.resolve()), "text": path.read_bytes().decode("utf-8")}
    except (OSError, UnicodeDecodeError, ValueError):
        return None


def read_manifest(out: Path) -> dict:
    """The verified manifest (:data:`MANIFEST`) of a study folder (ConfigurationError, one
    line: no such folder, absent, of the older format, unreadable, not JSON, or not a manifest
    of scenarios/study.py)."""
    mpath = Path(out) / MANIFEST
    if not Path(out).is_dir():
        raise ConfigurationError(f"{out}: no such folder")
    if not mpath.is_file():
        if (Path(out) / OLD_MANIFEST).exists():
            raise ConfigurationError(
                f"{out}: a data set of an older format ({OLD_MANIFEST}; this version reads "
                f"{MANIFEST}, format {MANIFEST_FORMAT}): run the study into a new --out"
            )
        raise ConfigurationError(f"{out}: not a study folder (no {MANIFEST})")
    try:
        m = json.loads(mpath.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise ConfigurationError(f"{mpath}: cannot read it: {exc.strerror}") from None
    except (UnicodeDecodeError, ValueError) as exc:
        msg = " ".join(str(exc).split())
        raise ConfigurationError(f"{mpath}: not a study manifest (not JSON: {msg})") from None
    why = _manifest_problem(m)
    if why is not None:
        raise ConfigurationError(
            f"{mpath}: not a manifest of scenarios/study.py ({why}); a folder of another tool or "
            "of an older version: run the study into a new --out"
        )
    return m


def _manifest_problem(m) -> str | None:
    from scenarios.study.spec_file import MAX_CHUNKS, MAX_RUNS

    def nat(v, lo=0):
        return isinstance(v, int) and not isinstance(v, bool) and v >= lo

    if not isinstance(m, dict):
        return "not a JSON object"
    if m.get("format") != MANIFEST_FORMAT:
        return f"format {m.get('format')!r}, not {MANIFEST_FORMAT}"
    for key, ok in (
        ("name", lambda v: isinstance(v, str) and v != ""),
        ("description", lambda v: isinstance(v, str)),
        ("study_hash", lambda v: isinstance(v, str) and re.fullmatch(r"[0-9a-f]{32}", v)),
        ("hash_parts", lambda v: isinstance(v, dict) and all(isinstance(v.get(k), str)
                                                             for k in ("spec", "base", "code"))),
        ("total_runs", lambda v: nat(v) and v <= MAX_RUNS),
        ("chunk_size", lambda v: nat(v, 1)),
        ("chunks", lambda v: nat(v) and v <= MAX_CHUNKS),
    ):  # fmt: skip
        if key not in m or not ok(m[key]):
            return f"{key}: missing or wrong"
    if m["chunks"] != -(-m["total_runs"] // m["chunk_size"]):
        return "chunks ≠ total_runs / chunk_size"
    f = m.get("study_file")
    if f is not None and not (
        isinstance(f, dict) and all(isinstance(f.get(k), str) for k in ("path", "text"))
    ):
        return "study_file: wrong"
    return None


def _what_changed(old: dict, spec: StudySpec) -> str:
    parts = old.get("hash_parts", {})
    names = {"spec": "the study's values (seed, levels, replicates, chunk size, steps)",
             "base": "the resolved base scenario", "code": "the code version"}  # fmt: skip
    changed = [names[k] for k in names if parts.get(k) != spec.hash_parts.get(k)]
    return " and ".join(changed) or "the hash's recipe"


def prepare_out(spec: StudySpec, out: Path, resume: bool, say=print) -> set[int]:
    """Check / create the output folder; the chunks already done and verified (ConfigurationError
    if the folder holds another study, or a study without --resume). With ``resume``, parts
    that fail :func:`check_part` are moved to ``rejected/`` (and are then recomputed)."""
    out = Path(out)
    mpath = out / MANIFEST
    if mpath.exists() or (out / OLD_MANIFEST).exists():
        old = read_manifest(out)
        if old["study_hash"] != spec.study_hash:
            raise ConfigurationError(
                f"--out {out}: holds the study {old['name']!r} of another hash "
                f"({old['study_hash']} ≠ {spec.study_hash}: {_what_changed(old, spec)} changed); "
                "its rows would mix with these: choose another --out"
            )
        if not resume:
            raise ConfigurationError(
                f"--out {out}: holds this study already; add --resume to finish it"
            )
        good, bad = scan_parts(out, old)
        for path, why in bad:
            rejected = out / REJECTED
            rejected.mkdir(exist_ok=True)
            dest = rejected / path.name
            n = 1
            while dest.exists():
                dest, n = rejected / f"{path.stem}.{n}{path.suffix}", n + 1
            os.replace(path, dest)
            m = _PART_NAME.fullmatch(path.name)
            again = ", recomputed" if m and int(m.group(1)) < old["chunks"] else ""
            say(f"--resume: {path.name}: {why}; moved to {dest.relative_to(out)}{again}")
        return set(good)
    if any(out.glob("part-*.parquet")):
        raise ConfigurationError(f"--out {out}: holds Parquet parts but no {MANIFEST}")
    out.mkdir(parents=True, exist_ok=True)
    tmp = mpath.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(manifest(spec), indent=1, allow_nan=False))
    os.replace(tmp, mpath)
    return set()


def read_dataset(out: Path, manifest: dict | None = None) -> pa.Table:
    """Every part of a study folder as one table, sorted by run; each part verified against
    the manifest (:data:`MANIFEST`, read if not given): ConfigurationError in one line for the
    first that fails."""
    m = read_manifest(out) if manifest is None else manifest
    good, bad = scan_parts(out, m)
    if bad:
        path, why = bad[0]
        others = ", ".join(p.name for p, _ in bad[1:4]) + (", …" if len(bad) > 4 else "")
        more = f" (also refused: {others})" if others else ""
        raise ConfigurationError(
            f"{path}: {why}{more}; not counted: `scenarios/study.py SPEC --out {out} --resume` "
            "recomputes it"
        )
    if not good:
        raise ConfigurationError(f"{out}: no Parquet parts (part-*.parquet)")
    return pa.concat_tables([good[k] for k in sorted(good)]).sort_by("run")
