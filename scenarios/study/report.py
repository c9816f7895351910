"""The report of a study's data set: figures (PNG) and a Markdown summary, from the Parquet parts.

Usage: uv run scenarios/study_report.py DIR [DIR ...] [--out REPORT_DIR] [--readme]

For each data set DIR (written by scenarios/study.py) it writes into DIR/_report/ (with
``--out REPORT_DIR``: into REPORT_DIR, or REPORT_DIR/<study name>/ with several DIRs; a data
set in a read-only folder needs it):

* ``convergence.png``: P(converged) with Wilson 95 % intervals against the depth-error
  magnitude, one curve per L̂ (when the depth error varies);
* ``basins.png``: maps of the majority outcome over the start rotation about the optical axis
  × the other varying start / depth factor, one panel per L̂ (when roll_deg varies);
* ``retreat.png``: the largest camera retreat along the optical axis (mm, median and 90 %
  range) against the rotation about the optical axis, at the desired distance;
* ``rates.png``: the observed against the predicted (sampled) rate of the near-goal runs,
  with y = x and the ±5 % band (a data set without rates: skipped, with a line saying why);
* ``summary.md``: the outcome counts, P(converged) per cell with its interval, and for the
  near-goal runs (the base's start) the confusion table of the local prediction at s*
  (max Re eig Q < 0) against the outcome (``not_left_yet`` among the outcomes), in both
  directions; the share of the runs whose observed rate is within 5 % of the predicted one
  and those outside; the most surprising runs (the outcome contradicts the prediction, the
  largest retreats). Each run listed comes with the command that replays it
  (``uv run scenarios/run.py --from-study DIR --run N``).

The folder's name starts with ``_`` so that Parquet readers of DIR skip it.

With several DIRs, ``--out`` (default out/studies/report) gets ``compare.png``: the
convergence curves of every data set on one figure. ``--readme`` writes the headline findings
into README.md (block "studies") and the long tables into docs/studies.md.

Every part and the manifest are verified first (:func:`scenarios.study.dataset.read_dataset`):
a foreign, duplicated, out-of-range or corrupt part, a corrupt manifest or a folder that cannot
be written is refused in one line (exit status 2) before any file is written.
"""

from __future__ import annotations

import sys
from pathlib import Path

from controllers.errors import ConfigurationError
from scenarios.core import palette
from scenarios.core.cli import OneLineParser, check_out_dir, out_dir
from scenarios.core.readme_blocks import README, write_block
from scenarios.study.figures import (
    figure_basins,
    figure_compare,
    figure_convergence,
    figure_rates,
    figure_retreat,
)
from scenarios.study.stats import Data, load, near_goal, rate_skip
from scenarios.study.tables import (
    headline,
    headline_basins,
    md_confusion,
    md_convergence,
    md_counts,
    rate_line,
    summary_md,
)

DOCS = README.parent / "docs" / "studies.md"
SCRIPT = "scenarios/study_report.py"
#: the report's folder in a data set (skipped by Parquet readers: its name starts with _)
REPORT = "_report"


def report(folder: Path, out: Path | None = None, d: Data | None = None) -> tuple[Data, list[Path]]:
    """Write the report of one data set into ``out`` (default DIR/_report/; the module
    docstring); (its data, the PNGs)."""
    d = load(folder) if d is None else d
    out = Path(folder) / REPORT if out is None else Path(out)
    out.mkdir(parents=True, exist_ok=True)
    palette.style()
    pngs = [p for p in (
        figure_convergence(d, out / "convergence.png") if d.varies("depth_error") else None,
        figure_basins(d, out / "basins.png"),
        figure_retreat(d, out / "retreat.png"),
        figure_rates(d, out / "rates.png"),
    ) if p is not None]  # fmt: skip
    (out / "summary.md").write_text(summary_md(d, pngs))
    return d, pngs


#: where the comparison of several data sets goes without --out
COMPARE_DIR = Path("out/studies/report")


def destinations(dirs: list[Path], datas: list[Data], out: Path | None) -> list[Path]:
    """The report folder of each data set (the module docstring), each checked writable
    (ConfigurationError, one line, before anything is written)."""
    if out is not None:
        if len(dirs) == 1:
            return [out]
        names = [d.name for d in datas]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ConfigurationError(
                f"--out {out}: the data sets share the name {twice[0]!r}: report them apart"
            )
        return [check_out_dir(out / n) for n in names]
    dests = []
    for folder in dirs:
        dest = Path(folder) / REPORT
        try:
            dests.append(check_out_dir(dest))
        except ConfigurationError as exc:
            raise ConfigurationError(
                f"{folder}: its report cannot be written into {dest} ({exc}); give --out "
                "REPORT_DIR (a writable folder)"
            ) from None
    return dests


def main(argv=None) -> int:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dirs", nargs="+", type=Path, metavar="DIR", help="study data sets")
    p.add_argument(
        "--out",
        type=out_dir,
        default=None,
        help="the report's folder (default: DIR/report; several DIRs: out/studies/report for "
        "compare.png)",
    )
    p.add_argument("--readme", action="store_true", help="write README and docs/studies.md")
    args = p.parse_args(argv)
    try:
        datas = [load(f) for f in args.dirs]
        dests = destinations(args.dirs, datas, args.out)
        compare = None
        if len(datas) > 1:
            compare = check_out_dir(COMPARE_DIR if args.out is None else args.out)
    except ConfigurationError as exc:
        p.error(str(exc))
    try:
        for folder, d, dest in zip(args.dirs, datas, dests):
            _, pngs = report(folder, dest, d)
            print(f"{d.name}: {d.n} runs → " + ", ".join(str(x) for x in pngs)
                  + f", {dest / 'summary.md'}")  # fmt: skip
            if rate_skip(d) is not None:
                print(f"{d.name}: rates.png not drawn: {rate_skip(d)}")
        if compare is not None:
            print(f"comparison → {figure_compare(datas, compare / 'compare.png')}")
        if args.readme:
            write_readme(datas)
    except OSError as exc:
        print(f"{p.prog}: error: cannot write the report: {type(exc).__name__}: "
              f"{' '.join(str(exc).split())}", file=sys.stderr)  # fmt: skip
        return 1
    return 0


def write_readme(datas: list[Data]) -> None:
    text = (
        "Near-goal starts (the base's start, moved by at most 1 mm / 1°: the paper's own start "
        "for (a) and (c)), P(converged) with Wilson 95 % intervals. Every run ends when it is "
        "decided (controllers/outcome.py: within tolerance at the horizon of its predicted "
        "dominant mode, with no growing mode; `not_left_yet` when one grows), capped by the "
        "study's steps. The next two columns count the paper's local test (max Re eig Q at s*) "
        "against the outcome, both ways; the last compares the observed rate of each run with "
        "its predicted dominant rate:\n\n" + headline(datas)
    )
    basins = headline_basins(datas)
    if basins:
        text += "\n\nBasins: the whole start grid (roll about the optical axis × start distance):"
        text += "\n\n" + basins
    text += "\n\nDetails, caveats and the full tables: docs/studies.md."
    write_block("studies", SCRIPT, text)
    for d in datas:
        body = [f"### {d.label}: {d.description} ({d.n} runs)", "", md_counts(d)]
        if d.varies("depth_error"):
            body += ["", md_convergence(d)]
        if near_goal(d).any():
            body += ["", md_confusion(d), "", rate_line(d)]
        write_block(f"studies-{d.name}", SCRIPT, "\n".join(body), readme=DOCS)
    print(f"README.md (block studies) and {DOCS.name} written", file=sys.stderr)
