"""The README's example runs and shows what it prints; the README shows the two commands."""

from scenarios.readme_blocks import README, read_block
from scenarios.readme_example import run_example


def test_readme_example_output_is_current():
    block = read_block("example-output")
    assert block is not None
    assert block.strip() == f"```text\n{run_example()}```".strip()


def test_readme_shows_setup_and_run_commands():
    text = README.read_text()
    assert "uv run pytest" in text
    assert "uv run scenarios/paper_unstable.py" in text
    assert "pip install uv" in text


def test_readme_robot_table_matches_ideal_runs(tmp_path):
    """The ideal-feature cells of the README's robot table are what the runs give now."""
    from scenarios.run_all import format_cells
    from scenarios.runner import RunOptions, run
    from scenarios.scenario_file import load_case

    block = read_block("robot")
    assert block is not None
    for name in ("paper_unstable", "paper_stable"):
        scn = load_case(name)
        s = run(scn, RunOptions(out=tmp_path, ideal_features=True, record=False, quiet=True))
        row = next(line for line in block.splitlines() if line.startswith(f"| `{scn.name}` "))
        assert " | ".join(format_cells(s.summary)) in row, (row, format_cells(s.summary))
