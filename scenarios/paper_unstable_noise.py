"""The paper's unstable case with σ = 1 px image noise (Fig. 4): divergence comes sooner.

Usage: uv run scenarios/paper_unstable_noise.py [--out DIR] [--steps N] [--seed S]
       [--ideal-features] [--noise σ] [--no-record] [--image-every N] [--only NAME]
Writes out/<name>.rrd (open with: uv run rerun out/<name>.rrd) and out/<name>.json.
"""

from scenarios.cli import main
from scenarios.robot_cases import paper_unstable_noise

if __name__ == "__main__":
    raise SystemExit(main(paper_unstable_noise, __doc__.split("\n\n")[0]))
