"""The project's folders, in one place: the repository root, the scenario and study files, the
docs pages and the README (for the doc generators and the entry scripts)."""

from __future__ import annotations

from pathlib import Path

SCENARIOS = Path(__file__).resolve().parent.parent
ROOT = SCENARIOS.parent
CASES_DIR = SCENARIOS / "cases"
STUDIES_DIR = SCENARIOS / "studies"
DOCS = ROOT / "docs"
README = ROOT / "README.md"
