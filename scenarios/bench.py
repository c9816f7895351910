"""Benchmarks (docs/speed.md): each prints ratios against a baseline or a peer measured in the
same run; ``--readme`` rewrites its table.

    uv run scenarios/bench.py NAME [options]     (NAME --help: its options)
"""

from scenarios.core.commands import dispatch

COMMANDS = {
    "sim": "scenarios.bench.sim",
    "loop": "scenarios.bench.loop",
    "peer": "scenarios.bench.peer",
    "batch": "scenarios.bench.batch",
    "study": "scenarios.bench.study",
    "analysis": "scenarios.bench.analysis",
    "kinematics": "scenarios.bench.kinematics",
}

if __name__ == "__main__":
    raise SystemExit(dispatch(COMMANDS, __doc__))
