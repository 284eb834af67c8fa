"""`flightstack config check FILE...` and `flightstack config show FILE|KIND`: every file of ``config/`` read strictly
into the dataclass it configures, the way the commands that use it read it."""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from core.config import CONFIG_DIR, ConfigError, Problem, load, to_dict
from flightstack.usage import UsageError

EXIT_BAD = 2


@dataclass(frozen=True)
class QGCAction:
    """One button of QGroundControl's Fly View (a MavlinkActions entry): a COMMAND_LONG with these fields."""

    label: str
    mavCmd: int = field(metadata={"min": 0, "max": 65535})
    description: str = ""
    compId: int = field(default=1, metadata={"min": 0, "max": 255})
    """Target component; QGC's default is the autopilot (1)."""
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    param5: float = 0.0
    param6: float = 0.0
    param7: float = 0.0


@dataclass(frozen=True)
class QGCActions:
    """``config/qgc_custom_actions.json``: QGroundControl's MavlinkActions file (QGC refuses other versions)."""

    version: int = field(metadata={"choices": (1,)})
    fileType: str = field(metadata={"choices": ("MavlinkActions",)})
    actions: tuple[QGCAction, ...] = ()


@dataclass(frozen=True)
class Kind:
    """A kind of config file: the dataclass it loads into and the shipped file (in ``config/``) of that kind."""

    name: str
    module: str
    cls_name: str
    shipped: str | None
    """The file's name in ``config/``; None for the dynamics presets (any file of ``config/dynamics``)."""

    def cls(self) -> type:
        # Imported by name when a file of this kind is read, not at start-up: train's module loads torch (~2 s),
        # and the vehicle's install has neither sim nor learning (an offline command's lazy import).
        return getattr(importlib.import_module(self.module), self.cls_name)


KINDS = {k.name: k for k in (
    Kind("sim", "learning.settings", "SimConfig", "sim.yaml"),
    Kind("planners", "planner.registry", "PlannersConfig", "planners.yaml"),
    Kind("perception", "learning.settings", "PerceptionConfig", "perception.yaml"),
    Kind("collect", "learning.collect", "CollectConfig", "collect.yaml"),
    Kind("train", "learning.train", "TrainConfig", "train.yaml"),
    Kind("onboard", "flightstack.onboard_config", "OnboardConfig", "onboard.yaml"),
    Kind("dynamics", "sim.presets", "DynamicsPreset", None),
    Kind("qgc-actions", "flightstack.config_cmd", "QGCActions", "qgc_custom_actions.json"),
)}


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    cp = sub.add_parser("config", help="check config files strictly, or show one resolved (defaults included)")
    actions = cp.add_subparsers(dest="config_cmd", metavar="check|show", required=True)
    kinds = ", ".join(KINDS)
    ch = actions.add_parser("check", help="load each file into its dataclass; every problem on stderr with its "
                                          "key and line, exit code 2 if any file is bad")
    ch.add_argument("files", nargs="+", metavar="FILE", help="config files, e.g. config/*.yaml config/dynamics/*.yaml")
    ch.add_argument("--kind", default=None, choices=tuple(KINDS),
                    help="what the files are (default: from the name: sim.yaml is sim, a file of a dynamics/ "
                         "directory is dynamics, a .json file qgc-actions)")
    sh = actions.add_parser("show", help="print a config resolved, every key with its value (defaults included), "
                                         "as YAML")
    sh.add_argument("target", metavar="FILE|KIND",
                    help=f"a config file, a kind ({kinds}: its file in config/; dynamics: the code's defaults) "
                         "or a dynamics preset by name (ideal, px4_sih)")
    sh.add_argument("--kind", default=None, choices=tuple(KINDS), help="what FILE is (default: from its name)")
    return cp


def cmd_config(args: argparse.Namespace) -> int:
    return _check(args) if args.config_cmd == "check" else _show(args)


def kind_of(path: Path, kind: str | None = None) -> Kind:
    """The kind ``--kind`` names, else the one the file's name or directory says."""
    if kind is not None:
        return KINDS[kind]
    for k in KINDS.values():
        if path.name == k.shipped or (path.stem == k.name and path.suffix in (".yaml", ".yml")):
            return k
    if path.parent.name == "dynamics" and path.suffix in (".yaml", ".yml"):
        return KINDS["dynamics"]
    if path.suffix == ".json":  # the one JSON file in config/
        return KINDS["qgc-actions"]
    raise UsageError(f"{path}: cannot tell which config this is from its name; say it with --kind "
                     f"({', '.join(KINDS)})")


def check_file(path: Path, kind: Kind) -> list[Problem]:
    """Every problem of one file, named with the path as given (empty: the file is good)."""
    try:
        load(kind.cls(), path)
    except ConfigError as exc:
        if not exc.problems:  # unreadable or not YAML: the message names the path already
            return [Problem("", str(exc))]
        return [dataclasses.replace(p, file=str(path)) for p in exc.problems]
    return []


def _check(args: argparse.Namespace) -> int:
    paths = [Path(f) for f in args.files]
    kinds = [kind_of(p, args.kind) for p in paths]  # every name understood before anything is read
    bad = 0
    for path, kind in zip(paths, kinds):
        problems = check_file(path, kind)
        for p in problems:
            print(p, file=sys.stderr)
        if problems:
            bad += 1
        else:
            print(f"{path}: ok")
    if bad:
        print(f"flightstack config: error: {bad} of {len(paths)} files bad", file=sys.stderr)
        return EXIT_BAD
    return 0


def resolve(target: str, kind: str | None = None) -> tuple[Any, str]:
    """The config ``target`` names, loaded, and what it was loaded from (only the kind's own module is imported:
    on the vehicle, without sim and learning, ``show onboard`` works)."""
    path = Path(target)
    if path.is_file() or path.suffix in (".yaml", ".yml", ".json") or "/" in target:
        return load(kind_of(path, kind).cls(), path), str(path)
    if target in KINDS:
        k = KINDS[target]
        if k.shipped is None:
            return k.cls()(), f"the code's {k.cls_name} defaults"
        return load(k.cls(), CONFIG_DIR / k.shipped), f"config/{k.shipped}"
    from sim.presets import PRESET_DIR, preset_names

    if target in preset_names():
        return load(KINDS["dynamics"].cls(), PRESET_DIR / f"{target}.yaml"), f"config/dynamics/{target}.yaml"
    raise UsageError(f"{target}: no such file, kind or dynamics preset (kinds: {', '.join(KINDS)}; "
                     f"presets: {', '.join(preset_names())})")


def _show(args: argparse.Namespace) -> int:
    obj, source = resolve(args.target, args.kind)
    print(f"# {source}, resolved: every key, defaults included")
    print(dump_yaml(obj), end="")
    return 0


class _Dumper(yaml.SafeDumper):
    """Lists of numbers on one line (``shape: [100, 100, 10]``), sections as blocks."""


def _represent_list(dumper: yaml.SafeDumper, data: list) -> yaml.Node:
    flat = all(not isinstance(v, (list, dict)) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flat)


_Dumper.add_representer(list, _represent_list)


def dump_yaml(obj: Any) -> str:
    """A dataclass config as YAML, in its fields' order, that loads back to the same config."""
    return yaml.dump(to_dict(obj), Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=120)
