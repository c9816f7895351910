"""The paper's unstable case (8 % uniform depth error, one positive eigenvalue) on the Panda: it
looks stable at first, then diverges.

Usage: uv run scenarios/paper_unstable.py [--out DIR] [--steps N] [--seed S]
       [--ideal-features] [--noise σ] [--no-record] [--image-every N] [--only NAME]
Writes out/<name>.rrd (open with: uv run rerun out/<name>.rrd) and out/<name>.json.
"""

from scenarios.cli import main
from scenarios.robot_cases import paper_unstable

if __name__ == "__main__":
    raise SystemExit(main(paper_unstable, __doc__.split("\n\n")[0]))
