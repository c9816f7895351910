"""The paper's stable case with a 10 % error on the focal lengths of K̂ (the paper's claim: no
longer stable).

Usage: uv run scenarios/paper_stable_intrinsics.py [--out DIR] [--steps N] [--seed S]
       [--ideal-features] [--noise σ] [--no-record] [--image-every N] [--only NAME]
Writes out/<name>.rrd (open with: uv run rerun out/<name>.rrd) and out/<name>.json.
"""

from scenarios.cli import main
from scenarios.robot_cases import paper_stable_intrinsics

if __name__ == "__main__":
    raise SystemExit(main(paper_stable_intrinsics, __doc__.split("\n\n")[0]))
