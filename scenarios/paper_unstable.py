"""The paper's unstable case (8 % uniform depth error, one positive eigenvalue) on the Panda: it
looks stable at first, then diverges.

The README's first command: ``scenarios/run.py scenarios/cases/paper_unstable.toml``.

    uv run scenarios/paper_unstable.py [--out DIR] [--steps N] [--seed S] [--ideal-features]
        [--noise σ] [--no-record] [--image-every N] [what-if overrides]

Writes out/paper_unstable.rrd (open with: uv run rerun out/paper_unstable.rrd) and
out/paper_unstable.json.
"""

from scenarios.core.run_files import main
from scenarios.core.scenario_file import case_path

if __name__ == "__main__":
    raise SystemExit(
        main(files=[case_path("paper_unstable")], description=__doc__.split("\n\n")[0])
    )
