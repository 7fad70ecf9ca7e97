"""Rooms of one job (issue 28): no module in mavformation/ or sitl_shim/ over 500 lines, no
function (or method) over 60. Read with ``ast``, nothing imported; a function's length is
``end_lineno - lineno + 1``, its decorators not counted, its docstring and comments counted."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("mavformation", "sitl_shim")
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 60


def sources() -> list[Path]:
    return [f for pkg in PACKAGES for f in sorted((ROOT / pkg).rglob("*.py"))]


def functions(path: Path) -> list[tuple[str, int, int]]:
    """(qualified name, first line, lines) of every function in a module, nested ones too."""
    out: list[tuple[str, int, int]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f"{prefix}{child.name}"
                out.append((name, child.lineno, (child.end_lineno or child.lineno) - child.lineno + 1))
                visit(child, f"{name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)
    visit(ast.parse(path.read_text(), str(path)), "")
    return out


def test_the_walk_sees_the_packages():
    names = {f.relative_to(ROOT).as_posix() for f in sources()}
    assert "mavformation/runtime/controller.py" in names and "sitl_shim/world.py" in names
    assert any(name == "Controller.run" for name, _, _ in functions(ROOT / "mavformation/runtime/controller.py"))


def test_no_module_over_500_lines():
    long = [f"{f.relative_to(ROOT)} ({n})" for f in sources()
            if (n := len(f.read_text().splitlines())) > MAX_MODULE_LINES]
    assert not long, f"modules over {MAX_MODULE_LINES} lines: " + ", ".join(long)


def test_no_function_over_60_lines():
    long = [f"{f.relative_to(ROOT)}:{line} {name} ({n})" for f in sources()
            for name, line, n in functions(f) if n > MAX_FUNCTION_LINES]
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: " + ", ".join(long)
