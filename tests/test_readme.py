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
