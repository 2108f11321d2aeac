"""Size limits of the product code (issue #11): classes, functions, attributes.

``python tests/sizes.py`` prints every breach; ``tests/test_structure.py`` asserts none.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("chaoswarm", "sim3d", "autopilot")
MAX_CLASS_LINES = 400
MAX_FUNCTION_LINES = 80
MAX_ATTRIBUTES = 25


def _attributes(cls: ast.ClassDef) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(cls):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.ctx, ast.Store)
            and isinstance(node.value, ast.Name)
            and node.value.id == "self"
        ):
            names.add(node.attr)
    for node in cls.body:  # dataclass fields and class-level annotations
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return names


def breaches() -> list[str]:
    out: list[str] = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            rel = path.relative_to(ROOT)
            for node in ast.walk(tree):
                if isinstance(node, ast.ClassDef):
                    n = node.end_lineno - node.lineno + 1
                    if n > MAX_CLASS_LINES:
                        out.append(f"{rel}:{node.lineno} class {node.name}: {n} lines")
                    k = len(_attributes(node))
                    if k > MAX_ATTRIBUTES:
                        out.append(f"{rel}:{node.lineno} class {node.name}: {k} attributes")
                elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    n = node.end_lineno - node.lineno + 1
                    if n > MAX_FUNCTION_LINES:
                        out.append(f"{rel}:{node.lineno} def {node.name}: {n} lines")
    return out


if __name__ == "__main__":
    found = breaches()
    print("\n".join(found) or "no breaches")
    sys.exit(1 if found else 0)
