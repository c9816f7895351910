"""Run the README's copy-paste example and write its output into the README (block
"example-output"), so the numbers shown there are the ones the code prints.

Usage: uv run scenarios/readme_example.py
"""

from __future__ import annotations

import contextlib
import io
import re

from scenarios.readme_blocks import README, write_block


def example_code(readme=README) -> str:
    """The first ```python block after the heading line mentioning the 6 % example."""
    text = readme.read_text()
    start = text.index("The paper's 6 % example")
    m = re.search(r"```python\n(.*?)```", text[start:], flags=re.DOTALL)
    return m.group(1)


def run_example(readme=README) -> str:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(compile(example_code(readme), "README example", "exec"), {})
    return buf.getvalue()


def main() -> int:
    out = run_example()
    print(out, end="")
    write_block("example-output", "scenarios/readme_example.py", f"```text\n{out}```")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
