"""The import rules of docs/architecture.md, read from the source with ``ast``: imports flow one way
(twin.model <- twin.emulator <- missions; twin.model <- policies; missions, policies <- tools <- the CLI),
the planners see only the domain model, nothing imports the CLI, no import circle inside a package, and
nothing imports the old top-level names."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: folder -> its import name
PACKAGES = {
    "twin/model": "uav_twin.twin.model",
    "twin/emulator": "uav_twin.twin.emulator",
    "missions": "uav_twin.missions",
    "policies": "uav_twin.policies",
    "tools": "uav_twin.tools",
    "uav_twin": "uav_twin",
}
#: which of the project's packages each package may import (besides itself)
TWIN = {"uav_twin.twin.model", "uav_twin.twin.emulator"}
ALLOWED = {
    "uav_twin.twin.model": set(),
    "uav_twin.twin.emulator": {"uav_twin.twin.model"},
    "uav_twin.missions": TWIN,
    "uav_twin.policies": {"uav_twin.twin.model"},
    "uav_twin.tools": {*TWIN, "uav_twin.missions", "uav_twin.policies"},
    "uav_twin": {*TWIN, "uav_twin.missions", "uav_twin.policies", "uav_twin.tools"},
}
OLD_NAMES = {"twin", "missions", "policies", "tools"}


def _modules() -> dict[str, Path]:
    out = {}
    for folder, name in PACKAGES.items():
        for f in sorted((ROOT / folder).rglob("*.py")):
            rel = f.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            out[".".join([name, *parts])] = f
    return out


def _imports(path: Path) -> list[tuple[str, bool]]:
    """(module imported, at module level: also under TYPE_CHECKING, not inside a function) for every
    import in ``path``."""
    tree = ast.parse(path.read_text())
    found: list[tuple[str, bool]] = []

    def visit(node: ast.AST, top: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import):
                found.extend((a.name, top) for a in child.names)
            elif isinstance(child, ast.ImportFrom) and child.module and not child.level:
                found.append((child.module, top))
                found.extend((f"{child.module}.{a.name}", top) for a in child.names)
            else:
                deeper = top and not isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
                visit(child, deeper)

    visit(tree, True)
    return found


def _dynamic_imports(path: Path) -> list[str]:
    """Module names given as strings to ``resources.files``, ``import_module`` or ``__import__``."""
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            fn = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
            if fn in ("files", "import_module", "__import__") and isinstance(node.args[0].value, str):
                names.append(node.args[0].value)
    return names


def _package(module: str) -> str:
    for name in sorted(PACKAGES.values(), key=len, reverse=True):
        if module == name or module.startswith(name + "."):
            return name
    return ""


def test_imports_flow_one_way_and_nothing_imports_the_cli():
    bad = []
    for mod, path in _modules().items():
        pkg = _package(mod)
        for name in _dynamic_imports(path):
            if name.split(".")[0] in OLD_NAMES:
                bad.append(f"{mod} loads the old top-level name {name!r}")
        for imp, _ in _imports(path):
            if imp.split(".")[0] in OLD_NAMES:
                bad.append(f"{mod} imports the old top-level name {imp}")
            target = _package(imp)
            if not target or target == pkg:
                continue
            if target == "uav_twin" and pkg != "uav_twin":
                bad.append(f"{mod} imports the CLI ({imp})")
            elif target not in ALLOWED[pkg] and target != "uav_twin":
                bad.append(f"{mod} imports {imp}: {pkg} may import {sorted(ALLOWED[pkg]) or 'none of ours'}")
    assert not bad, "\n".join(bad)


def test_no_import_circle_at_module_level():
    mods = _modules()
    graph = {m: {i for i, top in _imports(p) if top and i in mods and i != m} for m, p in mods.items()}
    state: dict[str, int] = {}
    circle: list[str] = []

    def dfs(m: str, stack: list[str]) -> bool:
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                circle.extend([*stack[stack.index(n) :], n] if n in stack else [m, n])
                return True
            if not state.get(n) and dfs(n, [*stack, n]):
                return True
        state[m] = 2
        return False

    for m in sorted(graph):
        if not state.get(m) and dfs(m, [m]):
            break
    assert not circle, " -> ".join(circle)


def test_the_rules_see_every_package():
    mods = _modules()
    assert "uav_twin.twin.model.physics" in mods and "uav_twin.missions.executor" in mods
    assert any(i == "uav_twin.twin.model.physics" for i, _ in _imports(mods["uav_twin.twin.model.evaluate"]))


def test_the_twin_has_two_rooms():
    """Every module of twin/ is the domain model's or the emulator's; nothing of the emulator is
    imported by the model (the rules above) and the planners import only the model."""
    loose = [
        str(f.relative_to(ROOT))
        for f in (ROOT / "twin").rglob("*.py")
        if f != ROOT / "twin" / "__init__.py"
        and f.relative_to(ROOT / "twin").parts[0] not in ("model", "emulator")
    ]
    assert not loose, f"modules outside twin/model and twin/emulator: {loose}"
    assert ALLOWED["uav_twin.policies"] == {"uav_twin.twin.model"}
