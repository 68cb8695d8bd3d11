"""Benchmark: the shape of the code, read from the source with ``ast`` (no import of the project).

Prints the largest classes and functions (lines, from the ``def`` / ``class`` line to the last line
of the body), every module over 400 lines, the instance attributes of the run's state objects (the
names assigned on ``self`` in their methods, and the fields of dataclasses), and, per module of
``missions/``, how many other project modules it imports.  Run it on two checkouts to compare a
refactor before and after::

    .venv/bin/python bench/bench_house.py [--root DIR] [--top 12] [--classes Monitor,VehicleState]
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

FOLDERS = ("twin", "missions", "policies", "tools", "uav_twin")


def _files(root: Path) -> list[Path]:
    return sorted(f for d in FOLDERS for f in (root / d).rglob("*.py"))


def _span(node: ast.AST) -> int:
    return node.end_lineno - node.lineno + 1


def _defs(tree: ast.AST, kind: type) -> list[ast.AST]:
    return [n for n in ast.walk(tree) if isinstance(n, kind)]


def _attributes(cls: ast.ClassDef) -> set[str]:
    """Names assigned on ``self`` in the class's methods, and annotated class-level fields."""
    names = {n.target.id for n in cls.body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}
    for n in ast.walk(cls):
        targets = []
        if isinstance(n, ast.Assign):
            targets = n.targets
        elif isinstance(n, ast.AnnAssign | ast.AugAssign):
            targets = [n.target]
        for t in targets:
            for e in ast.walk(t):
                if isinstance(e, ast.Attribute) and isinstance(e.value, ast.Name) and e.value.id == "self":
                    names.add(e.attr)
    return names


def _project_imports(tree: ast.AST) -> set[str]:
    out = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom) and n.module and n.module.startswith("uav_twin."):
            out.add(n.module)
        elif isinstance(n, ast.Import):
            out.update(a.name for a in n.names if a.name.startswith("uav_twin."))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", default=str(Path(__file__).resolve().parents[1]), help="checkout to read")
    ap.add_argument("--top", type=int, default=12, help="how many classes and functions to list")
    ap.add_argument(
        "--classes",
        default="Monitor,RunOptions,RunConfig,VehicleState,Window,DaySummary,Tracker,Watch",
        help="classes whose attributes to count (those present)",
    )
    a = ap.parse_args()
    root = Path(a.root)
    classes, funcs, modules, imports, wanted = [], [], [], {}, set(a.classes.split(","))
    for f in _files(root):
        rel = str(f.relative_to(root))
        text = f.read_text()
        tree = ast.parse(text)
        modules.append((len(text.splitlines()), rel))
        for c in _defs(tree, ast.ClassDef):
            classes.append((_span(c), f"{rel}:{c.name}"))
            if c.name in wanted:
                print(f"attributes {rel}:{c.name}: {len(_attributes(c))}")
        for fn in _defs(tree, ast.FunctionDef):
            funcs.append((_span(fn), f"{rel}:{fn.name}"))
        if rel.startswith("missions/"):
            imports[rel] = len(_project_imports(tree))
    for title, rows in (("classes", classes), ("functions", funcs)):
        print(f"largest {title}:")
        for n, name in sorted(rows, reverse=True)[: a.top]:
            print(f"  {n:5d}  {name}")
    print("modules over 400 lines:")
    for n, name in sorted(modules, reverse=True):
        if n > 400:
            print(f"  {n:5d}  {name}")
    print(
        f"classes over 300 lines: {sum(n > 300 for n, _ in classes)}; "
        f"functions over 60 lines: {sum(n > 60 for n, _ in funcs)}"
    )
    print("project modules imported, per missions/ module (most first):")
    for rel, n in sorted(imports.items(), key=lambda kv: -kv[1])[: a.top]:
        print(f"  {n:3d}  {rel}")


if __name__ == "__main__":
    main()
