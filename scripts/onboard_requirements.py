"""The onboard install's requirements as the Jetson sees them: pyproject's base dependencies (plus any extras named)
with their environment markers evaluated for the target (JetPack 6: CPython 3.10 on aarch64 Linux), one a line.

Why a list and not `pip install --platform ... .`: pip evaluates markers against the machine it runs on, not the
``--platform`` it is asked about, so on an x86_64 workstation it asks for ``open3d-cpu``, which has no aarch64
wheel. `make jetson-check` resolves this list, binaries only, against constraints-onboard.txt.

    python scripts/onboard_requirements.py [--extra realsense] [--machine aarch64] [--python 3.10.12]
    python scripts/onboard_requirements.py --check-pinned runs/jetson-report.json
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

# The script has to run on the Jetson's own Python 3.10 too, before anything is installed: tomllib is 3.11+, and
# packaging is not always installed; pip vendors both.
try:
    import tomllib  # novermin: 3.11+, and the branch below is 3.10's
except ImportError:  # Python 3.10
    from pip._vendor import tomli as tomllib
try:
    from packaging.requirements import Requirement
except ImportError:
    from pip._vendor.packaging.requirements import Requirement

PYPROJECT = Path(__file__).resolve().parent.parent / "pyproject.toml"
JETPACK6_PYTHON = "3.10.12"
"""Ubuntu 22.04's python3 (JetPack 6)."""


def target_environment(machine: str, python: str) -> dict[str, str]:
    """PEP 508 marker variables of a CPython ``python`` on Linux ``machine``."""
    return {"platform_machine": machine, "sys_platform": "linux", "platform_system": "Linux", "os_name": "posix",
            "implementation_name": "cpython", "platform_python_implementation": "CPython",
            "python_version": ".".join(python.split(".")[:2]), "python_full_version": python,
            "implementation_version": python, "platform_release": "", "platform_version": ""}


def requirements(pyproject: Path, extras: list[str], env: dict[str, str]) -> list[str]:
    """The base dependencies and ``extras`` that apply in ``env``, markers dropped (a self-referencing extra,
    ``flightstack[sim]``, is expanded)."""
    project = tomllib.loads(pyproject.read_text())["project"]
    optional = project.get("optional-dependencies", {})
    unknown = [e for e in extras if e not in optional]
    if unknown:
        raise SystemExit(f"--extra {', '.join(unknown)}: not in pyproject (has {', '.join(optional)})")
    out: list[str] = []
    pending = list(project["dependencies"]) + [r for e in extras for r in optional[e]]
    while pending:
        req = Requirement(pending.pop(0))
        if req.marker is not None and not req.marker.evaluate({**env, "extra": ""}):
            continue
        if req.name == project["name"]:
            pending += [r for e in sorted(req.extras) for r in optional[e]]
            continue
        req.marker = None
        if str(req) not in out:
            out.append(str(req))
    return out


def unpinned(report: Path, constraints: Path) -> list[str]:
    """Packages in pip's ``--report`` that ``constraints`` does not pin to the version chosen (name==version)."""
    def norm(name: str) -> str:
        return re.sub(r"[-_.]+", "-", name).lower()

    pins = {}
    for line in constraints.read_text().splitlines():
        name, sep, version = line.split("#")[0].strip().partition("==")
        if sep:
            pins[norm(name)] = version.strip()
    chosen = [(i["metadata"]["name"], i["metadata"]["version"]) for i in json.loads(report.read_text())["install"]]
    return [f"{n}=={v}" for n, v in chosen if pins.get(norm(n)) != v]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--extra", action="append", default=[], help="also this extra's requirements (repeatable)")
    ap.add_argument("--machine", default="aarch64", help="platform_machine of the target")
    ap.add_argument("--python", default=JETPACK6_PYTHON, help="the target's Python version")
    ap.add_argument("--pyproject", type=Path, default=PYPROJECT)
    ap.add_argument("--check-pinned", type=Path, metavar="REPORT.json",
                    help="instead: fail if pip's --report chose a package constraints-onboard.txt does not pin")
    args = ap.parse_args(argv)
    if args.check_pinned is not None:
        missing = unpinned(args.check_pinned, args.pyproject.parent / "constraints-onboard.txt")
        if missing:
            print("constraints-onboard.txt does not pin what the Jetson would install (add these lines):\n  "
                  + "\n  ".join(missing), file=sys.stderr)
            return 1
        print(f"constraints-onboard.txt pins all {len(json.loads(args.check_pinned.read_text())['install'])} "
              "packages of the onboard install")
        return 0
    for line in requirements(args.pyproject, args.extra, target_environment(args.machine, args.python)):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
