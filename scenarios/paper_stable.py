"""The paper's stable case (6 % uniform depth error, sufficient condition satisfied) on the Panda:
it converges.

Usage: uv run scenarios/paper_stable.py [--out DIR] [--steps N] [--seed S]
       [--ideal-features] [--noise σ] [--no-record] [--image-every N] [--only NAME]
Writes out/<name>.rrd (open with: uv run rerun out/<name>.rrd) and out/<name>.json.
"""

from scenarios.cli import main
from scenarios.robot_cases import paper_stable

if __name__ == "__main__":
    raise SystemExit(main(paper_stable, __doc__.split("\n\n")[0]))
