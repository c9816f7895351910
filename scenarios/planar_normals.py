"""Planar target with depths from an assumed plane normal n̂: one n̂ in the green region of the
layout's stability map (converges), one in the red region (diverges).

Usage: uv run scenarios/planar_normals.py [--out DIR] [--steps N] [--seed S]
       [--ideal-features] [--noise σ] [--no-record] [--image-every N] [--only NAME]
Writes out/<name>.rrd (open with: uv run rerun out/<name>.rrd) and out/<name>.json.
"""

from scenarios.cli import main
from scenarios.robot_cases import planar_normals

if __name__ == "__main__":
    raise SystemExit(main(planar_normals, __doc__.split("\n\n")[0]))
