"""``make mutation``: mutation testing (mutmut 3) of the core onboard modules, each against its own tests, and the
report ``runs/mutation/report.md`` (+ ``report.json``): per module the mutants, killed, survived, equivalent and the
score over the non-equivalent ones, then every survivor's diff. Not part of ``make test`` (it takes minutes a
module).

Each module runs in a copy of the working tree (``runs/mutation/<module>/``) so that mutmut's ``mutants/`` tree
and its config never touch the checkout. Mutants judged equivalent (no test could tell them apart, e.g. a dropped
``dtype=float`` on values that are floats already) are listed with the reason in ``docs/mutation-equivalent.md``
and left out of the score.

    python scripts/mutation.py                       # every module below
    python scripts/mutation.py planner/quintic.py    # one
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "runs" / "mutation"
EQUIVALENT = ROOT / "docs" / "mutation-equivalent.md"
PACKAGES = ["core", "perception", "planner", "safety", "control", "recorder", "flightstack", "sim", "learning"]
MODULES: dict[str, list[str]] = {
    "planner/quintic.py": ["tests/planner/test_quintic.py", "tests/planner/test_quintic_properties.py"],
    "planner/trajectory.py": ["tests/planner/test_trajectory.py", "tests/planner/test_quintic_properties.py"],
    "perception/voxelmap.py": ["tests/perception/test_voxelmap.py", "tests/perception/test_voxelmap_properties.py"],
    "safety/gate.py": ["tests/safety/test_gate.py", "tests/safety/test_gate_unseen.py",
                       "tests/safety/test_gate_properties.py", "tests/safety/test_gate_rules.py"],
    "safety/watchdog.py": ["tests/safety/test_watchdog.py", "tests/safety/test_watchdog_edges.py", "-k",
                           "not hung and not without_the_guard"],
    "control/setpoints.py": ["tests/control/test_setpoint_shaping.py", "tests/control/test_streamer.py"],
    "control/rc_knob.py": ["tests/control/test_rc_knob.py", "tests/control/test_rc_knob_edges.py"],
    "sim/metrics.py": ["tests/sim/test_metrics.py"],
}
"""Module → its own tests (pytest arguments). The watchdog's flight tests (a simulated PX4) are left out: they
take seconds a mutant and test the application, not the module."""
TARGET = 90.0
STATUS = re.compile(r"^\s*(\S+): (.+)$")


def equivalent() -> dict[str, str]:
    """Mutant name → why it is equivalent, from the table in docs/mutation-equivalent.md."""
    out: dict[str, str] = {}
    if EQUIVALENT.exists():
        for line in EQUIVALENT.read_text().splitlines():
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) >= 3 and cells[1].startswith("`") and "__mutmut_" in cells[1]:
                out[cells[1].strip("`")] = cells[2]
    return out


def dtype_only(diff: str) -> bool:
    """The one rule of docs/mutation-equivalent.md: the mutant only drops the ``float`` dtype of an ``np.asarray``
    / ``np.array`` (or makes it None) — the same values wherever the inputs are numbers."""
    minus = [x[1:] for x in diff.splitlines() if x.startswith("-") and not x.startswith("---")]
    plus = [x[1:] for x in diff.splitlines() if x.startswith("+") and not x.startswith("+++")]
    if len(minus) != 1 or len(plus) != 1 or not re.search(r"\bnp\.(asarray|array)\(", minus[0]):
        return False

    def norm(line: str) -> str:
        line = re.sub(r",\s*(dtype=)?(float|None)(?=\s*[),])", "", line)
        return re.sub(r"\s+", "", line).replace(",)", ")")

    return norm(minus[0]) == norm(plus[0]) and minus[0] != plus[0]


def _copy_tree(dst: Path) -> None:
    """The working tree's files (tracked and untracked, not ignored) into ``dst``."""
    if dst.exists():
        shutil.rmtree(dst)
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, check=True,
                           capture_output=True, text=True).stdout.split("\n")
    for name in filter(None, files):
        src = ROOT / name
        if src.is_file() and not name.startswith("runs/"):
            (dst / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / name)


def _toml_list(items: list[str]) -> str:
    return "[" + ", ".join(json.dumps(i) for i in items) + "]"


def run_module(module: str, tests: list[str], children: int) -> dict:
    work = OUT / module.replace("/", "_").removesuffix(".py")
    _copy_tree(work)
    selection = [t for t in tests if t.startswith("tests/")]
    extra = [t for t in tests if not t.startswith("tests/")]
    with (work / "pyproject.toml").open("a") as f:
        f.write(f"""
[tool.mutmut]
source_paths = {_toml_list(PACKAGES)}
only_mutate = {_toml_list([module])}
also_copy = ["config", "models", "tests"]
pytest_add_cli_args_test_selection = {_toml_list(selection)}
pytest_add_cli_args = {_toml_list(["-p", "no:cacheprovider", *extra])}
""")
    mutmut = Path(sys.executable).parent / "mutmut"
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    t0 = time.perf_counter()
    run = subprocess.run([str(mutmut), "run", "--max-children", str(children)], cwd=work, env=env,
                         capture_output=True, text=True)
    wall = time.perf_counter() - t0
    listing = subprocess.run([str(mutmut), "results", "--all", "true"], cwd=work, env=env,
                             capture_output=True, text=True).stdout
    status = {m.group(1): m.group(2).strip() for m in map(STATUS.match, listing.splitlines()) if m}
    if not status:
        raise RuntimeError(f"{module}: mutmut ran no mutant (exit {run.returncode}):\n{run.stdout[-3000:]}"
                           f"\n{run.stderr[-3000:]}")
    listed = equivalent()
    diffs = {n: subprocess.run([str(mutmut), "show", n], cwd=work, env=env, capture_output=True,
                               text=True).stdout for n, s in status.items() if s == "survived" and n not in listed}
    by_rule = sorted(n for n, d in diffs.items() if dtype_only(d))
    survivors = {n: d for n, d in diffs.items() if n not in by_rule}
    killed = sum(s in ("killed", "timeout") for s in status.values())  # a mutant that hangs is caught
    equiv = sum(n in listed for n, s in status.items() if s == "survived") + len(by_rule)
    judged = len(status) - equiv
    other = {s for s in status.values() if s not in ("killed", "survived")}  # timeouts, "no tests", ...
    return {"module": module, "tests": tests, "mutants": len(status), "killed": killed,
            "survived": len(survivors), "equivalent": equiv,
            "other": {s: sum(v == s for v in status.values()) for s in sorted(other)},
            "score": round(100.0 * killed / judged, 1) if judged else None, "wall_s": round(wall, 1),
            "equivalent_by_rule": by_rule, "survivors": survivors}


def render(rows: list[dict], command: str) -> str:
    lines = ["# Mutation testing of the core modules", "",
             f"Generated by `{command}` (mutmut 3; each module against its own tests; equivalent mutants from "
             "`docs/mutation-equivalent.md` left out of the score).", "",
             "| module | mutants | killed | survived | equivalent | other | score | target |",
             "|---|---:|---:|---:|---:|---|---:|:---:|"]
    for r in rows:
        other = ", ".join(f"{k} {v}" for k, v in r["other"].items()) or "—"
        ok = "yes" if r["score"] is not None and r["score"] >= TARGET else "no"
        lines.append(f"| `{r['module']}` | {r['mutants']} | {r['killed']} | {r['survived']} | {r['equivalent']} | "
                     f"{other} | {r['score']} % | {ok} |")
    rule = [n for r in rows for n in r["equivalent_by_rule"]]
    if rule:
        lines += ["", f"Equivalent by the dtype rule of docs/mutation-equivalent.md ({len(rule)}): "
                  + ", ".join(f"`{n}`" for n in rule)]
    for r in rows:
        if r["survivors"]:
            lines += ["", f"## Survivors in `{r['module']}`", ""]
            for name, diff in r["survivors"].items():
                lines += [f"### `{name}`", "", "```diff", diff.strip(), "```", ""]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help=f"modules to mutate (default: all of {', '.join(MODULES)})")
    ap.add_argument("--children", type=int, default=os.cpu_count() or 2, help="mutants run at once")
    args = ap.parse_args(argv)
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        print(f"unknown module {', '.join(unknown)} (known: {', '.join(MODULES)})", file=sys.stderr)
        return 2
    rows = []
    for module in args.modules or list(MODULES):
        r = run_module(module, MODULES[module], args.children)
        print(f"{module}: {r['killed']}/{r['mutants'] - r['equivalent']} killed ({r['score']} %), "
              f"{r['survived']} survived, {r['wall_s']} s", flush=True)
        rows.append(r)
    OUT.mkdir(parents=True, exist_ok=True)
    command = " ".join(["python scripts/mutation.py", *(argv if argv is not None else sys.argv[1:])])
    (OUT / "report.md").write_text(render(rows, command))
    (OUT / "report.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(f"report: {OUT / 'report.md'}")
    return 0 if all(r["score"] is not None and r["score"] >= TARGET for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
