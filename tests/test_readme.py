"""The README's example runs and shows what it prints; the README shows the two commands."""

from scenarios.core.readme_blocks import README, read_block
from scenarios.experiments.readme_example import run_example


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
    from scenarios.core.runner import RunOptions, run
    from scenarios.core.scenario_file import load_case
    from scenarios.experiments.robot_table import format_cells

    block = read_block("robot")
    assert block is not None
    for name in ("paper_unstable", "paper_stable"):
        scn = load_case(name)
        s = run(scn, RunOptions(out=tmp_path, ideal_features=True, record=False, quiet=True))
        row = next(line for line in block.splitlines() if line.startswith(f"| `{scn.name}` "))
        assert " | ".join(format_cells(s.summary)) in row, (row, format_cells(s.summary))


def test_readme_python_snippet_runs_and_says_what_the_text_says(capsys):
    """The README's Python block runs as printed; its claims (predicted unstable, a local
    minimum; a scale-only error converges) hold."""
    import re

    text = README.read_text()
    m = re.search(r"<!-- snippet: python-api -->\n```python\n(.*?)```", text, flags=re.DOTALL)
    assert m is not None
    code = m.group(1)
    assert len([line for line in code.splitlines() if line.strip()]) <= 10
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)
    res = ns["res"]
    assert res.prediction.stable is False and res.outcome.value == "local_minimum"
    assert res.prediction.max_real > 1.0
    out = capsys.readouterr().out
    assert out.startswith("False local_minimum")
    scaled = code.replace("np.full_like(z, 0.62)", "1.1 * z")
    exec(compile(scaled, "README.md", "exec"), ns)
    assert ns["res"].outcome.value == "converged" and ns["res"].prediction.stable
