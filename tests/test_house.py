"""The house rules of the tree, checked: thin entry scripts that import no script, library
modules of at most 400 lines, no private name used outside its file, and a project that never
reaches for a folder beside it."""

from __future__ import annotations

import ast
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
ENTRY_SCRIPTS = sorted(p for p in SCENARIOS.glob("*.py") if p.name != "__init__.py")
LIBRARY = sorted(
    p
    for d in ("controllers", "sim", "scenarios")
    for p in (ROOT / d).rglob("*.py")
    if p.parent != SCENARIOS or p.name == "__init__.py"
)


def imports(path: Path) -> list[tuple[str, list[str]]]:
    """(module, names) of every ``from … import …`` and ``import …`` of a file."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.append((node.module, [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
    return out


def test_entry_scripts_are_thin_and_few():
    assert 1 <= len(ENTRY_SCRIPTS) <= 12, [p.name for p in ENTRY_SCRIPTS]
    for p in ENTRY_SCRIPTS:
        assert len(p.read_text().splitlines()) <= 30, p.name
        tree = ast.parse(p.read_text())
        assert ast.get_docstring(tree), f"{p.name}: says what it runs"


def test_no_script_imports_a_script():
    scripts = {f"scenarios.{p.stem}" for p in ENTRY_SCRIPTS}
    for p in [*ENTRY_SCRIPTS, *LIBRARY]:
        for module, names in imports(p):
            assert module not in scripts or (SCENARIOS / module.split(".")[1]).is_dir(), (p, module)
            if module == "scenarios":
                assert not set(names) & {s.split(".")[1] for s in scripts}, (p, names)


def test_scenarios_library_modules_are_at_most_400_lines():
    long = {
        str(p.relative_to(ROOT)): n
        for p in LIBRARY
        if p.is_relative_to(SCENARIOS) and (n := len(p.read_text().splitlines())) > 400
    }
    assert not long, long


def test_no_private_name_is_used_outside_its_file():
    """``from project.module import _name`` and ``module._name`` across files."""
    project = ("controllers", "sim", "scenarios")
    offenders = []
    for p in [*LIBRARY, *ENTRY_SCRIPTS]:
        tree = ast.parse(p.read_text())
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(project):
                offenders += [
                    f"{p.name}: {node.module}.{a.name}"
                    for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")
                ]
                aliases.update({a.asname or a.name: node.module for a in node.names})
            elif isinstance(node, ast.Import):
                aliases.update(
                    {(a.asname or a.name): a.name for a in node.names if a.name.startswith(project)}
                )
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
            ):
                offenders.append(f"{p.name}: {node.value.id}.{node.attr}")
    assert not offenders, offenders


def test_the_project_never_reaches_for_a_folder_beside_it():
    found = subprocess.run(
        ["git", "grep", "-n", "-I", "-F", "../" + "shared", "--", "."],
        cwd=ROOT,
        capture_output=True,
        text=True,
    ).stdout
    assert found == "", found
