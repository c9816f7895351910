"""From a row to its run: rebuild run N of a study and run it again through the one runner.

    uv run scenarios/run.py --from-study DIR --run N [--out OUTDIR] [--no-record] [--image-every K]

Run N is rebuilt from the data set's manifest (``DIR/_study.json``: the study file's path and
text, so its factors, seed and base) as the study built it: its seed is child N of the
study's ``SeedSequence``, its factors :meth:`scenarios.study.spec.StudySpec.runs`, its points,
γ = ẑ/Z and start pose :func:`scenarios.study.problem.problem` and its scenario
:func:`scenarios.study.chunk.panda_scenario` (the free camera's too). It runs through
:func:`scenarios.core.runner.execute` (the generic loop, also for a free-camera row that the
study ran through the batch) with its recording (``OUTDIR/<study>-run<N>.rrd``) and its JSON
summary, then the replay is compared with the row (:data:`COMPARED`): the outcome, its
iteration and the iterations exactly, the final errors within :data:`REL_TOL` relative or
:data:`ABS_TOL` absolute (px, mm, °: the batch does the same arithmetic in another order,
which shows in the last digits of an error near 0). A difference is one line naming each field
with both values, exit status 1.

Refused in one line, exit status 2, before any work: no such folder, not a study folder (or
one of the older format), N out of range, a run whose chunk the data set does not hold (or
holds unverified), a study file or base scenario that changed since the data set was written
(the rebuilt run would not be the row's: the spec and base parts of the study hash are
compared; a changed code version is only a warning: the comparison then says whether it
matters), options that would change the run (``--steps``, ``--seed``, the what-if overrides…).
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from controllers.errors import ConfigurationError
from scenarios.core.cli import options_from_args, run_scenarios
from scenarios.core.jsonio import strict
from scenarios.study.dataset import check_part, part_path, read_manifest

#: the row's fields the replay must reproduce
COMPARED = (
    "outcome",
    "outcome_iteration",
    "iterations",
    "final_feature_error_px",
    "final_translation_error_mm",
    "final_rotation_error_deg",
)
#: the final errors agree within this relative or absolute (:data:`ABS_TOL`, in px, mm, °)
#: tolerance
REL_TOL, ABS_TOL = 1e-6, 1e-6
#: the options of scenarios/run.py a replay refuses: they would change the run
CHANGES_THE_RUN = (
    "steps", "seed", "ideal_features", "noise", "constant_depth", "depth_scale", "depth_error",
    "gain", "interaction", "intrinsics", "only",
)  # fmt: skip


@dataclass(frozen=True, eq=False)
class StudyRun:
    """Run ``n`` of the study in ``folder``: its row (the data set's), its scenario, its seed,
    whether its features are ideal, and a warning (None: the code is the data set's)."""

    folder: Path
    n: int
    study: str
    row: dict
    scenario: object
    seed: int
    ideal_features: bool
    warning: str | None = None


def replay_command(folder, n: int) -> str:
    """The command that replays run ``n`` of the study in ``folder``."""
    return f"uv run scenarios/run.py --from-study {shlex.quote(str(folder))} --run {n}"


def load_run(folder: Path, n: int) -> StudyRun:
    """Rebuild run ``n`` of the study in ``folder`` (module docstring); ConfigurationError in
    one line if it cannot be."""
    from scenarios.study.chunk import panda_scenario
    from scenarios.study.problem import base_points, problem
    from scenarios.study.spec_file import study_from_dict

    folder = Path(folder)
    m = read_manifest(folder)
    total, size = m["total_runs"], m["chunk_size"]
    if not 0 <= n < total:
        raise ConfigurationError(
            f"--run {n}: the study {m['name']!r} in {folder} has runs 0–{total - 1}"
        )
    source = m.get("study_file")
    if source is None:
        raise ConfigurationError(
            f"{folder}: its manifest does not record a study file (the study was not read "
            "from one): its runs cannot be rebuilt"
        )
    try:
        data = tomllib.loads(source["text"])
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"{folder}: the recorded study file: {exc}") from None
    spec = study_from_dict(data, source["path"], Path(source["path"]).parent)
    changed = [what for key, what in (("spec", "its values"), ("base", "its base scenario"))
               if spec.hash_parts[key] != m["hash_parts"][key]]  # fmt: skip
    if changed:
        raise ConfigurationError(
            f"{folder}: the study {m['name']!r} ({source['path']}) has changed since the data "
            f"set was written ({' and '.join(changed)}): run {n} cannot be rebuilt as it ran"
        )
    warning = None
    if spec.hash_parts["code"] != m["hash_parts"]["code"]:
        warning = (f"warning: the code differs from the one that wrote {folder}; the replay "
                   "says whether its run differs")  # fmt: skip
    k = n // size
    path = part_path(folder, k)
    if not path.exists():
        raise ConfigurationError(
            f"{folder}: run {n} is in chunk {k}, which the data set does not hold ({path.name} "
            "is missing: a partial study; --resume finishes it)"
        )
    table, why = check_part(path, m["study_hash"], total, size)
    if table is None:
        raise ConfigurationError(f"{path}: {why}; run {n} is not verified")
    row = table.slice(n - k * size, 1).to_pylist()[0]
    cols = spec.runs(n, n + 1)
    factors = {key: cols[key][0] for key in cols}
    prob = problem(spec, factors, base_points(spec))
    if prob.invalid is not None:
        raise ConfigurationError(
            f"run {n} could not start ({prob.invalid}; its row says {row['outcome']}): "
            "nothing to replay"
        )
    scn = replace(panda_scenario(spec, factors, prob), name=f"{spec.name}-run{n}")
    world = str(factors["world"])
    return StudyRun(folder, n, spec.name, row, scn, int(factors["seed"]),
                    world == "panda_ideal", warning)  # fmt: skip


def replayed(res) -> dict:
    """The :data:`COMPARED` fields of a run (a :class:`scenarios.core.runner.RunResult`), as
    the study computes them."""
    tr = res.trace
    fe = tr.feature_error_px
    return {
        "outcome": res.outcome.value,
        "outcome_iteration": res.outcome_iteration,
        "iterations": res.iterations,
        "final_feature_error_px": strict(fe[-1]) if len(fe) else None,
        "final_translation_error_mm": strict(1e3 * np.linalg.norm(tr.translation_error[-1])),
        "final_rotation_error_deg": strict(math.degrees(np.linalg.norm(tr.rotation_error[-1]))),
    }


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=REL_TOL, abs_tol=ABS_TOL)
    return a == b


def differences(row: dict, got: dict) -> list[tuple[str, object, object]]:
    """(field, the row's value, the replay's) of every :data:`COMPARED` field that differs."""
    return [(k, row.get(k), got[k]) for k in COMPARED if not _same(row.get(k), got[k])]


def _show(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def verdict(sr: StudyRun, got: dict) -> tuple[str, int]:
    """The line that compares the replay with its row, and the exit status (0 agree, 1 not)."""
    what = f"run {sr.n} of {sr.study} ({sr.folder})"
    diff = differences(sr.row, got)
    if diff:
        shown = "; ".join(f"{k}: row {_show(a)}, replay {_show(b)}" for k, a, b in diff)
        return f"{what}: the replay differs from its row: {shown}", 1
    return (f"{what}: the replay agrees with its row ({got['outcome']} at iteration "
            f"{got['outcome_iteration']}, {got['iterations']} iterations, final errors "
            f"{_show(got['final_feature_error_px'])} px, {_show(got['final_translation_error_mm'])}"
            f" mm, {_show(got['final_rotation_error_deg'])}°)", 0)  # fmt: skip


def check_args(p: argparse.ArgumentParser, args) -> None:
    """--from-study and --run go together, without scenario files or options that change the
    run (ConfigurationError, one line)."""
    if args.from_study is None or args.run is None:
        raise ConfigurationError("--from-study DIR and --run N go together")
    if args.files:
        raise ConfigurationError("--from-study replays a study's run: give no scenario file")
    for dest in CHANGES_THE_RUN:
        if getattr(args, dest, None) != p.get_default(dest):
            raise ConfigurationError(
                f"--{dest.replace('_', '-')}: --from-study replays run {args.run} as it ran "
                "(its options come from the study)"
            )


def replay(p: argparse.ArgumentParser, args) -> int:
    """``scenarios/run.py --from-study DIR --run N``: the exit status (module docstring)."""
    try:
        check_args(p, args)
        sr = load_run(args.from_study, args.run)
        opts = replace(options_from_args(args), seed=sr.seed, ideal_features=sr.ideal_features)
    except ConfigurationError as exc:
        p.error(str(exc))
    if sr.warning is not None:
        print(f"{p.prog}: {sr.warning}", file=sys.stderr)
    results = []
    code = run_scenarios(p, [sr.scenario], args, options=opts, done=results.append)
    if code != 0 or not results:
        return code
    line, code = verdict(sr, replayed(results[0]))
    print(line, file=sys.stderr if code else sys.stdout)
    return code
