"""A normal IBVS demo from a large displacement: exact and constant depths with the DESIRED,
CURRENT and MEAN interaction matrices.

Usage: uv run scenarios/ibvs_demo.py [--out DIR] [--steps N] [--seed S]
       [--ideal-features] [--noise σ] [--no-record] [--image-every N] [--only NAME]
Writes out/<name>.rrd (open with: uv run rerun out/<name>.rrd) and out/<name>.json.
"""

from scenarios.cli import main
from scenarios.robot_cases import ibvs_demo

if __name__ == "__main__":
    raise SystemExit(main(ibvs_demo, __doc__.split("\n\n")[0]))
