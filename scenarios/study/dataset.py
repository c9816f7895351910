"""A study's data set on disk: the rows' schema, one Parquet part per chunk, the manifest.

A chunk's rows are one Arrow table of :data:`SCHEMA`, written by the client as
``part-<chunk>.parquet`` through a temporary name and a rename (a part is whole or absent);
``study.json`` records the study's hash, so ``--resume`` computes only the chunks whose part
is missing and refuses a folder of another study.
"""

from __future__ import annotations

import json
import os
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


def part_path(out: Path, k: int) -> Path:
    return Path(out) / f"part-{k:06d}.parquet"


def write_part(out: Path, k: int, table: pa.Table) -> Path:
    """Write chunk k's table to a temporary name, then rename it (a part is whole or absent)."""
    path = part_path(out, k)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def done_chunks(out: Path) -> set[int]:
    """The chunks whose part exists (readable footer)."""
    done = set()
    for p in Path(out).glob("part-*.parquet"):
        try:
            pq.read_metadata(p)
            done.add(int(p.stem.split("-")[1]))
        except Exception:  # a torn file cannot exist (rename), but a foreign one may
            continue
    return done


def manifest(spec: StudySpec) -> dict:
    return {
        "name": spec.name,
        "description": spec.description,
        "study_hash": spec.text_hash,
        "total_runs": spec.total_runs,
        "chunk_size": spec.chunk_size,
        "chunks": len(spec.chunks()),
        "steps": spec.steps,
        "grid": list(spec.grid_names),
        "replicates": spec.replicates,
    }


def prepare_out(spec: StudySpec, out: Path, resume: bool) -> set[int]:
    """Check / create the output folder; the chunks already done (ConfigurationError if the
    folder holds another study, or a study without --resume)."""
    out = Path(out)
    mpath = out / "study.json"
    if mpath.exists():
        old = json.loads(mpath.read_text())
        if old.get("study_hash") != spec.text_hash:
            raise ConfigurationError(
                f"--out {out}: holds the study {old.get('name')!r} of another file (hash "
                f"{old.get('study_hash')} ≠ {spec.text_hash}); choose another --out"
            )
        if not resume:
            raise ConfigurationError(
                f"--out {out}: holds this study already; add --resume to finish it"
            )
        return done_chunks(out)
    if any(out.glob("part-*.parquet")):
        raise ConfigurationError(f"--out {out}: holds Parquet parts but no study.json")
    out.mkdir(parents=True, exist_ok=True)
    tmp = mpath.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(manifest(spec), indent=1, allow_nan=False))
    os.replace(tmp, mpath)
    return set()


def read_dataset(out: Path) -> pa.Table:
    """Every part of a study folder as one table, sorted by run."""
    parts = sorted(Path(out).glob("part-*.parquet"))
    if not parts:
        raise ConfigurationError(f"{out}: no Parquet parts (part-*.parquet)")
    table = pa.concat_tables([pq.read_table(p, schema=SCHEMA) for p in parts])
    return table.sort_by("run")
