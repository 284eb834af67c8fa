"""The house rules of ../shared/ARCHITECTURE.md, read from every module's imports (``ast``): a lower floor never
imports a higher one, the onboard path never imports torch, ``sim`` or ``learning``, and no modules import each
other in a circle."""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("core", "perception", "planner", "safety", "control", "recorder", "viz", "flightstack", "sim", "learning")
ONBOARD = ("core", "perception", "planner", "safety", "control", "recorder", "flightstack")
MAY_IMPORT = {
    "core": (),
    "perception": ("core",),
    "planner": ("core", "perception"),
    "safety": ("core", "perception", "planner"),
    "control": ("core", "perception", "planner", "safety"),
    "recorder": ("core",),
    "viz": ("core", "perception", "planner"),
    "flightstack": ("core", "perception", "planner", "safety", "control", "recorder"),
    "sim": ("core", "perception", "planner", "safety", "control"),
    "learning": ("core", "perception", "planner", "safety", "control", "sim"),
}
"""Which packages each package's modules may import at module level."""
LAZY_OFFLINE = {"flightstack": ("sim", "learning", "viz")}
"""What a package may import only inside a function: the application's offline commands (and the rerun view,
an extra: rerun-sdk)."""
TRAINING_ONLY = ("torch", "onnx", "onnxscript", "ray")
"""Third-party packages of the training pipeline alone."""


@dataclass(frozen=True)
class Edge:
    module: str
    line: int
    target: str
    lazy: bool
    """The import is inside a function (runs only when that function does)."""


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path, root: Path) -> list[Edge]:
    """Every import in a module, with whether it sits inside a function."""
    tree = ast.parse(path.read_text(), str(path))
    name = module_name(path, root)
    edges: list[Edge] = []

    def visit(node: ast.AST, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                edges.extend(Edge(name, child.lineno, a.name, lazy) for a in child.names)
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                edges.append(Edge(name, child.lineno, child.module, lazy))
                # ``from planner import quintic`` imports the module planner.quintic
                edges.extend(Edge(name, child.lineno, f"{child.module}.{a.name}", lazy) for a in child.names
                             if (root / child.module.replace(".", "/") / f"{a.name}.py").exists())
            visit(child, inner)

    visit(tree, False)
    return edges


def modules(root: Path) -> list[Path]:
    return sorted(p for pkg in PACKAGES if (root / pkg).is_dir() for p in (root / pkg).rglob("*.py"))


def violations(root: Path) -> list[str]:
    """Each forbidden edge, with the rule it breaks."""
    out, seen = [], set()
    for path in modules(root):
        rel = path.relative_to(root)
        for e in imports(path, root):
            pkg, top = e.module.split(".")[0], e.target.split(".")[0]
            if (rel, e.line, top) in seen:  # ``from safety import gate``: one import, reported once
                continue
            seen.add((rel, e.line, top))
            where = f"{rel}:{e.line} imports {e.target}"
            if top in TRAINING_ONLY and pkg != "learning":
                out.append(f"{where}: only learning/ may import {top} (the onboard path and sim/ never do)")
            elif top in PACKAGES and top != pkg and top not in MAY_IMPORT[pkg]:
                if e.lazy and top in LAZY_OFFLINE.get(pkg, ()):
                    continue
                allowed = ", ".join(MAY_IMPORT[pkg]) or "no other package"
                rule = "a lower floor never imports a higher one"
                if pkg in ONBOARD and top in ("sim", "learning"):
                    rule = ("the onboard path never imports sim or learning (flightstack: only inside an offline "
                            "command)")
                out.append(f"{where}: {pkg}/ may import {allowed} ({rule})")
    return out


def cycles(root: Path) -> list[list[str]]:
    """Circles of modules importing each other (any import, lazy or not)."""
    names = {module_name(p, root) for p in modules(root)}
    graph: dict[str, set[str]] = {n: set() for n in names}
    for path in modules(root):
        for e in imports(path, root):
            if e.target in names and e.target != e.module:
                graph[e.module].add(e.target)
    found, state = [], {}

    def walk(n: str, stack: list[str]) -> None:
        state[n] = 1
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                found.append([*stack[stack.index(m):], m])
            elif m not in state:
                walk(m, [*stack, m])
        state[n] = 2

    for n in sorted(names):
        if n not in state:
            walk(n, [n])
    # a package's __init__ importing its own modules is no circle of the kind meant here
    return [c for c in found if not any(len(x.split(".")) < len(c[0].split(".")) for x in c)] or found


def test_no_module_imports_across_the_house_rules():
    bad = violations(ROOT)
    assert not bad, "forbidden imports:\n" + "\n".join(bad)


def test_no_modules_import_each_other_in_a_circle():
    circles = cycles(ROOT)
    assert not circles, "import circles:\n" + "\n".join(" -> ".join(c) for c in circles)


def test_a_planted_forbidden_import_is_caught_with_its_rule(tmp_path):
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / "planner" / "plan.py").write_text("from safety import gate\n")
    (tmp_path / "safety" / "gate.py").write_text("import numpy\n")
    (tmp_path / "perception" / "cam.py").write_text("def f():\n    import torch\n")
    (tmp_path / "flightstack" / "app.py").write_text("import sim.world\n\ndef offline():\n    import learning.x\n")
    (tmp_path / "sim" / "world.py").write_text("")
    bad = violations(tmp_path)
    assert len(bad) == 3, bad
    assert bad[0].startswith("flightstack/app.py:1 imports sim.world: flightstack/ may import") and \
        "the onboard path never imports sim or learning" in bad[0]
    assert "perception/cam.py:2 imports torch: only learning/ may import torch" in bad[1]
    assert bad[2].startswith("planner/plan.py:1 imports safety")
    assert "a lower floor never imports a higher one" in bad[2]


def test_a_planted_circle_is_caught(tmp_path):
    (tmp_path / "sim").mkdir()
    (tmp_path / "sim" / "a.py").write_text("from sim import b\n")
    (tmp_path / "sim" / "b.py").write_text("def f():\n    import sim.a\n")
    assert cycles(tmp_path) == [["sim.a", "sim.b", "sim.a"]]
