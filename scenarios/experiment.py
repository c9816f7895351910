"""Experiments on the robot and the docs' tables they generate, by name.

uv run scenarios/experiment.py NAME [options]     (NAME --help: its options)
"""

from scenarios.core.commands import dispatch

COMMANDS = {
    "gain": "scenarios.experiments.gain_study",
    "fault_sweep": "scenarios.experiments.fault_sweep",
    "estimation": "scenarios.experiments.estimation_tables",
    "example": "scenarios.experiments.readme_example",
}

if __name__ == "__main__":
    raise SystemExit(dispatch(COMMANDS, __doc__))
