"""The package's layout: modules that must not import each other."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "ftf_offboard"


def _imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return names


def test_preflight_does_not_import_the_config_that_calls_it() -> None:
    assert "ftf_offboard.preflight" in _imported_modules(PACKAGE / "config.py")
    assert "ftf_offboard.config" not in _imported_modules(PACKAGE / "preflight.py")
