"""Every robot case, ideal and rendered features: the robot table of docs/robot.md.

uv run scenarios/run_all.py [--no-record] [--readme] [options]
"""

from scenarios.experiments.robot_table import main

if __name__ == "__main__":
    raise SystemExit(main())
