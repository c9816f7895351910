"""A study's data set on disk: the rows' schema, one Parquet part per chunk, the manifest.

A chunk's rows are one Arrow table of :data:`SCHEMA`, written by the client as
``part-<chunk>.parquet`` through a temporary name and a rename (a part is whole or absent),
with CRC page checksums, and in its schema metadata the study hash, its chunk index and its
run range. ``study.json`` (the manifest) records the study hash, its parts and the run count.

Nothing is counted unless it is verified (:func:`check_part`): a part is read whole, its pages
checked against their checksums, its hash, chunk and run range against the manifest's, its run
column against its range. ``--resume`` (:func:`prepare_out`) recomputes a part that fails (a
foreign, duplicated, out-of-range or corrupt one is moved to ``rejected/`` first) and refuses a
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
#: One row per run: its index, chunk and seed, every factor, the local prediction at s*
#: (max Re eig Q, Routh–Hurwitz on Q11, Σμ|δ|: null when K̂ ≠ K), the outcome and its
#: iteration, the final / extreme errors and the run time (s; a batch's time shared evenly).
SCHEMA = pa.schema(
    [("run", pa.int64()), ("chunk", pa.int64()), ("seed", pa.int64())]
    + [(n, _ARROW[FACTORS[n].kind]) for n in FACTOR_NAMES]
    + [
        ("n_points", pa.int64()),
        ("pred_max_real", pa.float64()),
        ("pred_stable", pa.bool_()),
        ("pred_routh_hurwitz", pa.bool_()),
        ("pred_margin", pa.float64()),
        ("outcome", pa.string()),
        ("outcome_iteration", pa.int64()),
        ("iterations", pa.int64()),
        ("final_feature_error_px", pa.float64()),
        ("final_translation_error_mm", pa.float64()),
        ("final_rotation_error_deg", pa.float64()),
        ("min_feature_error_px", pa.float64()),
        ("max_retreat_mm", pa.float64()),
        ("run_time_s", pa.float64()),
    ]
)
#: the columns that depend on the machine, not on the study (left out of comparisons)
TIMING_COLUMNS = ("run_time_s",)


#: the schema metadata of a part: the study hash, its chunk index, its runs "start:stop"
META_HASH, META_CHUNK, META_RUNS = b"ibvs_study.hash", b"ibvs_study.chunk", b"ibvs_study.runs"
#: the manifest's format (study.json "format")
MANIFEST_FORMAT = 2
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
    }


def read_manifest(out: Path) -> dict:
    """The verified ``study.json`` of a study folder (ConfigurationError, one line: absent,
    unreadable, not JSON, or not a manifest of scenarios/study.py)."""
    mpath = Path(out) / "study.json"
    if not mpath.is_file():
        raise ConfigurationError(f"{out}: not a study folder (no study.json)")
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
    mpath = out / "study.json"
    if mpath.exists():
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
            rejected = out / "rejected"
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
        raise ConfigurationError(f"--out {out}: holds Parquet parts but no study.json")
    out.mkdir(parents=True, exist_ok=True)
    tmp = mpath.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(manifest(spec), indent=1, allow_nan=False))
    os.replace(tmp, mpath)
    return set()


def read_dataset(out: Path, manifest: dict | None = None) -> pa.Table:
    """Every part of a study folder as one table, sorted by run; each part verified against
    the manifest (``study.json``, read if not given): ConfigurationError in one line for the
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
