"""Run scenario files (TOML, see scenarios/core/scenario_file.py and docs/scenario-files.md),
every section of them: a file with an ``[estimation]`` section is certify-then-servo.

Usage: uv run scenarios/run.py FILE.toml [FILE.toml ...] [--out DIR] [--only NAME]
       [--steps N] [--seed S] [--ideal-features] [--noise σ] [--no-record] [--image-every N]
       [what-if overrides: --constant-depth Z | --depth-scale C | --depth-error D, --gain λ,
       --interaction desired|current|mean, --intrinsics FX FY CX CY]
       uv run scenarios/run.py --from-study DIR --run N [--out DIR]   (a study's run N again:
       scenarios/study/replay.py)

Every file is read and validated before anything runs: a bad file ends with exit status 2 and
one line on stderr naming the file, the key, the value and what was expected. Each run writes
<out>/<name>.json and <out>/<name>.rrd (open with: uv run rerun <out>/<name>.rrd).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from controllers.errors import ConfigurationError
from scenarios.core.cli import argument_parser, nonnegative_int, run_scenarios
from scenarios.core.scenario import Scenario
from scenarios.core.scenario_file import load_scenario


def parser(description: str, with_files: bool = True) -> argparse.ArgumentParser:
    """The options of every scenario script, the scenario files and ``--only NAME``."""
    p = argument_parser(description)
    if with_files:
        p.add_argument("files", nargs="*", type=Path, metavar="FILE.toml", help="scenario files")
        p.add_argument("--from-study", type=Path, metavar="DIR", default=None,
                       help="replay run N (--run N) of the study data set DIR and compare it "
                       "with its row")  # fmt: skip
        p.add_argument("--run", type=nonnegative_int, metavar="N", default=None,
                       help="the run of --from-study")  # fmt: skip
    p.add_argument("--only", metavar="NAME", default=None, help="run only the scenario NAME")
    return p


def load_all(files: Sequence[Path], only: str | None = None) -> list[Scenario]:
    """Read and validate every file (ConfigurationError on the first bad one), then select."""
    scenarios = [load_scenario(f) for f in files]
    names = [s.name for s in scenarios]
    for name in names:
        if names.count(name) > 1:
            raise ConfigurationError(
                f"two files name the scenario {name!r} (their outputs would collide)"
            )
    if only is not None and only not in names:
        raise ConfigurationError(f"--only {only}: no such scenario; the files name {names}")
    return [s for s in scenarios if only in (None, s.name)]


def main(
    argv: Sequence[str] | None = None,
    files: Sequence[Path] | None = None,
    description: str | None = None,
) -> int:
    """Parse the command line, load every file (or ``files``), run them; the exit status."""
    p = parser(description or __doc__.split("\n\n")[0], with_files=files is None)
    args = p.parse_intermixed_args(argv)
    if files is None and (args.from_study is not None or args.run is not None):
        from scenarios.study.replay import replay

        return replay(p, args)
    if files is None and not args.files:
        p.error("give scenario files (FILE.toml ...) or --from-study DIR --run N")
    try:
        scenarios = load_all(args.files if files is None else files, args.only)
    except ConfigurationError as exc:
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        return 2
    return run_scenarios(p, scenarios, args)
