"""The paper's unstable case (8 % uniform depth error, one positive eigenvalue) on the Panda: it
looks stable at first, then diverges.

The README's first command; the scenario is the file scenarios/cases/paper_unstable.toml, so
this is `uv run scenarios/run.py scenarios/cases/paper_unstable.toml`.

Usage: uv run scenarios/paper_unstable.py [--out DIR] [--steps N] [--seed S]
       [--ideal-features] [--noise σ] [--no-record] [--image-every N] [what-if overrides]
Writes out/paper_unstable.rrd (open with: uv run rerun out/paper_unstable.rrd) and
out/paper_unstable.json.
"""

from scenarios.run import main
from scenarios.scenario_file import case_path

if __name__ == "__main__":
    raise SystemExit(
        main(files=[case_path("paper_unstable")], description=__doc__.split("\n\n")[0])
    )
