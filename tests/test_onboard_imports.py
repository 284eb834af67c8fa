"""The onboard application as the Jetson has it: only the base install (pyproject's dependencies), Python 3.10.

- In a fresh interpreter where torch, sim, learning and every offline extra's packages cannot be imported, every
  onboard module imports and the DT planner loads and plans; `flightstack run --help` parses without the extras'
  packages (and, once the command line builds its parser without them, without sim and learning).
- The base dependencies are exactly the third-party packages the onboard packages import (no offline package in
  the base, no onboard import left out of it).
- vermin finds nothing in the onboard packages that needs a Python newer than 3.10.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import platform
import re
import subprocess
import sys
from importlib.metadata import distributions
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ONBOARD = ("core", "perception", "planner", "safety", "control", "recorder", "flightstack")
OFFLINE = ("sim", "learning")
BLOCKED = ("torch", "sim", "learning", "onnx", "onnxscript", "ray", "pymavlink", "dtaidistance", "pyulog",
           "matplotlib", "tqdm", "rerun", "pyrealsense2")
"""Top-level modules the Jetson's base install lacks: ours that stay offline, and the extras' packages
(pyrealsense2 is the realsense extra, imported only when the camera starts)."""
ONBOARD_EXTRAS = {"pyrealsense2": "realsense"}
"""Third-party modules the onboard packages import inside a function only, and the extra that brings them."""

BLOCKER = r"""
import importlib.abc, json, sys
BLOCKED = set(sys.argv[1].split(","))

class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked: not in the onboard install)", name=name)
        return None

sys.meta_path.insert(0, Refuse())
"""
MODULES = BLOCKER + r"""
import importlib, pkgutil
imported = []
for pkg in sys.argv[2].split(","):
    imported.append(importlib.import_module(pkg).__name__)
    for info in pkgutil.walk_packages(sys.modules[pkg].__path__, pkg + "."):
        imported.append(importlib.import_module(info.name).__name__)

import numpy as np
from planner.observation import ObservationConfig, build_observation, window_origin
from planner.registry import load_planners_config, make_planner

planner = make_planner("dt", load_planners_config())
cfg = ObservationConfig()
pos, goal = np.array([0.0, 0.0, -1.5]), np.array([10.0, 0.0, -1.5])
empty = np.zeros(tuple(cfg.shape), dtype=np.uint8)
planner.reset(goal)
result = planner.plan(build_observation(0.0, empty, window_origin(pos, tuple(cfg.shape), cfg.res_m), pos,
                                        np.zeros(3), np.zeros(3), goal, cfg))
print(json.dumps({"imported": imported, "planned": result.trajectory is not None, "planner": result.planner,
                  "leaked": sorted({m.split(".")[0] for m in sys.modules} & BLOCKED)}))
"""
RUN_HELP = BLOCKER + r"""
import contextlib, io
from flightstack.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        main(["run", "--help"])
        code = None
    except SystemExit as exc:
        code = exc.code
print(json.dumps({"help_exit": code, "help": out.getvalue(),
                  "leaked": sorted({m.split(".")[0] for m in sys.modules} & BLOCKED)}))
"""


def _child(code: str, blocked: tuple[str, ...], *args: str) -> dict:
    done = subprocess.run([sys.executable, "-c", code, ",".join(blocked), *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-4000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_every_onboard_module_imports_and_the_dt_plans_without_torch_sim_or_the_extras():
    got = _child(MODULES, BLOCKED, ",".join(ONBOARD))
    for module in ("flightstack.app", "flightstack.onboard_config", "flightstack.stages", "planner.dt.policy",
                   "safety.gate", "control.link", "perception.voxelmap", "core.config"):
        assert module in got["imported"]
    assert got["planned"] and got["planner"] == "dt"
    assert got["leaked"] == []


def test_flightstack_run_parses_with_the_base_install():
    """What the Jetson has: sim/ and learning/ ship in the package, their third-party packages do not."""
    got = _child(RUN_HELP, tuple(m for m in BLOCKED if m not in OFFLINE))
    assert got["help_exit"] == 0 and "--config" in got["help"]
    assert got["leaked"] == []


def test_flightstack_run_parses_without_sim_or_learning():
    got = _child(RUN_HELP, BLOCKED)
    assert got["help_exit"] == 0 and "--config" in got["help"]


def _third_party_imports(lazy: bool) -> dict[str, list[str]]:
    """Top-level third-party modules the onboard packages import (at module level, or also inside functions with
    ``lazy``), each with where."""
    found: dict[str, list[str]] = {}
    ours = set(ONBOARD) | set(OFFLINE)

    def visit(node: ast.AST, inside: bool, rel: str) -> None:
        for child in ast.iter_child_nodes(node):
            in_fn = inside or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            names = []
            if isinstance(child, ast.Import):
                names = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                names = [child.module]
            for name in names:
                top = name.split(".")[0]
                if top not in ours and top not in sys.stdlib_module_names and (lazy or not inside):
                    found.setdefault(top, []).append(f"{rel}:{child.lineno}")
            visit(child, in_fn, rel)

    for pkg in ONBOARD:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            visit(ast.parse(path.read_text(), str(path)), False, str(path.relative_to(ROOT)))
    return found


def _base_distributions() -> set[str]:
    spec = importlib.util.spec_from_file_location("onboard_requirements", ROOT / "scripts" / "onboard_requirements.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    env = script.target_environment(platform.machine(), platform.python_version())
    reqs = script.requirements(ROOT / "pyproject.toml", [], env)
    return {re.sub(r"[-_.]+", "-", script.Requirement(r).name).lower() for r in reqs}


def _module_distributions() -> dict[str, set[str]]:
    """Top-level module -> the installed distributions that provide it. Python 3.10's packages_distributions()
    reads only top_level.txt, which wheels built by meson-python (scikit-image) do not have: RECORD says too."""
    out: dict[str, set[str]] = {}
    for dist in distributions():
        tops = set((dist.read_text("top_level.txt") or "").split())
        tops |= {f.parts[0].split(".")[0] for f in dist.files or () if len(f.parts) > 1 or f.suffix in (".py", ".so")}
        for top in tops - {"", "..", "__pycache__"}:
            out.setdefault(top, set()).add(re.sub(r"[-_.]+", "-", dist.metadata["Name"]).lower())
    return out


def test_the_base_dependencies_are_what_the_onboard_packages_import():
    dists = _module_distributions()
    base = _base_distributions()
    module_level = _third_party_imports(lazy=False)
    missing = {m: where for m, where in module_level.items() if not dists.get(m, {m}) & base}
    assert not missing, f"onboard modules import these at module level, but the base install lacks them: {missing}"
    anywhere = _third_party_imports(lazy=True)
    lazy_extra = {m: where for m, where in anywhere.items()
                  if not dists.get(m, {m}) & base and m not in ONBOARD_EXTRAS}
    offline_cmds = {m: where for m, where in lazy_extra.items() if all(w.startswith("flightstack/") for w in where)}
    assert lazy_extra == offline_cmds, f"onboard code needs these on use, and no extra names them: {lazy_extra}"
    imported_dists = {d for m in anywhere for d in dists.get(m, {m})}
    unused = base - imported_dists
    assert not unused, f"in the base install but imported by no onboard module (move to an extra): {unused}"


def test_no_onboard_module_needs_a_python_newer_than_3_10(tmp_path):
    pytest.importorskip("vermin", reason="vermin comes with the dev extra")
    vermin = [sys.executable, "-c", "import sys; from vermin import main; sys.exit(main())",
              "--target=3.10-", "--no-tips", "--violations"]
    paths = [str(ROOT / p) for p in ONBOARD] + [str(ROOT / "scripts" / "onboard_requirements.py")]
    done = subprocess.run([*vermin, *paths], capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    (tmp_path / "new.py").write_text("import tomllib\n")  # 3.11: the check can fail
    planted = subprocess.run([*vermin, str(tmp_path)], capture_output=True, text=True, timeout=60, check=False)
    assert planted.returncode != 0 and "tomllib" in planted.stdout, planted.stdout
