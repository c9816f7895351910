"""Run the documented copy-paste example (the paper's 6 % case, docs/architecture.md) and,
with ``--readme``, write its output into the page (block "example-output"), so the numbers
shown there are the ones the code prints.

Usage: uv run scenarios/experiment.py example [--readme]
"""

from __future__ import annotations

import contextlib
import io
import re
import sys

from scenarios.core.readme_blocks import page, write_block

PAGE = page("example-output")


def example_code(readme=PAGE) -> str:
    """The first ```python block after the heading line mentioning the 6 % example."""
    text = readme.read_text()
    start = text.index("The paper's 6 % example")
    m = re.search(r"```python\n(.*?)```", text[start:], flags=re.DOTALL)
    return m.group(1)


def run_example(readme=PAGE) -> str:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(compile(example_code(readme), "README example", "exec"), {})
    return buf.getvalue()


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    out = run_example()
    print(out, end="")
    if "--readme" in argv:
        write_block("example-output", "scenarios/experiment.py example", f"```text\n{out}```")
    return 0
