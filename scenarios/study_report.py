"""The report of one or more studies: tables, figures, and (``--readme``) the README's block.

uv run scenarios/study_report.py DIR [DIR ...] [--readme]
"""

from scenarios.study.report import main

if __name__ == "__main__":
    raise SystemExit(main())
