"""Strict, typed configuration.

Each component owns a frozen dataclass of its parameters (defaults and units in the field names; ranges in the
field metadata as ``{"min": ..., "max": ...}``). YAML only overrides: an unknown key, a wrong type or a value out
of range is a :class:`ConfigError` that names the key and, for a file, the line, e.g.
``sim.yaml:42: vehicle.radius_m: must be >= 0.05``. Every problem of a file is collected in one pass; a dataclass's
own ``__post_init__`` check (a ``ValueError``) is reported the same way, under its section's key.
"""

from __future__ import annotations

import dataclasses
import json
import re
import types
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")

CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"


@dataclass(frozen=True)
class Problem:
    """One thing wrong in a config: the dotted key path (``episode.gate.min_clearance_m``, ``shape[1]``), what is
    wrong, and where, when known (the file's name and a 1-based line)."""

    key: str
    message: str
    file: str | None = None
    line: int | None = None

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.file and self.line else (self.file or "")
        what = f"{self.key}: {self.message}" if self.key else self.message
        return f"{where}: {what}" if where else what


class ConfigError(ValueError):
    """A configuration value is wrong; the message names the file and key (one line per problem, in
    :attr:`problems`)."""

    def __init__(self, message: str | Iterable[Problem]) -> None:
        problems = () if isinstance(message, str) else tuple(message)
        super().__init__(message if isinstance(message, str) else "\n".join(map(str, problems)))
        self.problems: tuple[Problem, ...] = problems


class _Invalid:
    """What a value that failed to convert becomes, so that its siblings are still checked."""


_INVALID = _Invalid()


class _Report:
    """The problems found so far, located on the file's lines where there are lines to locate them on."""

    def __init__(self, lines: Mapping[str, int] | None) -> None:
        self.lines = lines or {}
        self.problems: list[Problem] = []

    def add(self, key: str, message: str, at: str | None = None) -> _Invalid:
        self.problems.append(Problem(key, message, line=_line_of(self.lines, key if at is None else at)))
        return _INVALID


def _line_of(lines: Mapping[str, int], key: str) -> int | None:
    """The line of ``key``, else of the nearest enclosing key in the file (a missing key: its section's)."""
    while key:
        if key in lines:
            return lines[key]
        key = key[:max(key.rfind("."), key.rfind("["), 0)]
    return None


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, key: str, report: _Report) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        attempts = []
        for arg in args:
            if arg is type(None):
                continue
            trial = _Report(report.lines)
            out = _coerce(value, arg, key, trial)
            if not trial.problems:
                return out
            attempts.append(trial.problems)
        if not attempts:
            return report.add(key, f"bad value {value!r}")
        report.problems.extend(attempts[0])
        return _INVALID
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            return report.add(key, f"expected a mapping, got {type(value).__name__}")
        return _build(tp, value, key, report)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            return report.add(key, f"expected a list, got {type(value).__name__}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                return report.add(key, f"expected {len(args)} values, got {len(value)}")
            items = [_coerce(v, a, f"{key}[{i}]", report) for i, (v, a) in enumerate(zip(value, args))]
        else:
            item_tp = args[0] if args else Any
            items = [_coerce(v, item_tp, f"{key}[{i}]", report) for i, v in enumerate(value)]
        if any(v is _INVALID for v in items):
            return _INVALID
        return tuple(items) if origin is tuple else items
    return _scalar(value, tp, key, report)


def _scalar(value: Any, tp: Any, key: str, report: _Report) -> Any:
    if tp is Any:
        return value
    if tp is bool:
        return value if isinstance(value, bool) else report.add(key, f"expected true or false, got {value!r}")
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            return report.add(key, f"expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return report.add(key, f"expected a number, got {value!r}")
        return float(value)
    if tp is str:
        return value if isinstance(value, str) else report.add(key, f"expected a string, got {value!r}")
    return report.add(key, f"unsupported type {_type_name(tp)}")


def _check_range(value: Any, meta: Mapping[str, Any], key: str, report: _Report) -> bool:
    values = value if isinstance(value, (tuple, list)) else (value,)
    for v in values:
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            continue
        if "min" in meta and v < meta["min"]:
            report.add(key, f"must be >= {meta['min']}, got {v}")
            return False
        if "max" in meta and v > meta["max"]:
            report.add(key, f"must be <= {meta['max']}, got {v}")
            return False
    if "choices" in meta and value not in meta["choices"]:
        report.add(key, f"must be one of {list(meta['choices'])}, got {value!r}")
        return False
    return True


def _build(cls: type[T], data: Mapping[Any, Any], where: str, report: _Report) -> T | _Invalid:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    before = len(report.problems)
    known = ", ".join(sorted(fields))
    for name in data:
        if name not in fields:
            report.add(_join(where, str(name)), f"unknown key (known: {known})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = _join(where, name)
        if name in data:
            value = _coerce(data[name], hints[name], key, report)
        elif f.default is not dataclasses.MISSING:
            value = f.default
        elif f.default_factory is not dataclasses.MISSING:
            value = f.default_factory()
        else:
            value = report.add(key, "required")
        if value is not _INVALID and _check_range(value, f.metadata, key, report):
            kwargs[name] = value
    if len(report.problems) > before:
        return _INVALID
    try:
        return cls(**kwargs)
    except ValueError as exc:  # the dataclass's own cross-field check, e.g. "rc_knob.channel: RC channels ..."
        return _post_init_problem(str(exc), where, cls, report)


def _post_init_problem(text: str, where: str, cls: type, report: _Report) -> _Invalid:
    """A ``__post_init__`` message under the key the file knows it by. A message that starts with a key path is
    placed on that key: one of the section's own (``rate_hz``, ``mission.takeoff_alt_m``), or one under the
    component's own name (``rc_knob.channel`` in the file's ``rc`` section); any other stays on the section."""
    m = re.match(r"\w+(?:\.\w+)*", text)
    parts = m.group(0).split(".") if m else []
    skip = next((n for n in (0, 1) if parts[n:] and _resolves(cls, parts[n:])), None)
    if skip is None:
        return report.add(where, text)
    field_key = _join(where, ".".join(parts[skip:]))
    rest = text[m.end():]
    if rest.startswith(": "):
        return report.add(field_key, rest[2:])
    named = text[m.start() + sum(len(p) + 1 for p in parts[:skip]):]
    return report.add(where, named, at=field_key)


def _resolves(cls: Any, parts: list[str]) -> bool:
    """Whether ``a.b.c`` names a field of dataclass ``cls`` (through its nested dataclasses)."""
    for part in parts:
        if not dataclasses.is_dataclass(cls) or part not in {f.name for f in dataclasses.fields(cls)}:
            return False
        tp = typing.get_type_hints(cls)[part]
        cls = next((a for a in (tp, *typing.get_args(tp)) if dataclasses.is_dataclass(a)), None)
    return True


def from_dict(cls: type[T], data: Mapping[str, Any] | None, where: str = "", *,
              lines: Mapping[str, int] | None = None) -> T:
    """Build dataclass ``cls`` from ``data``, overriding its defaults; strict about keys, types and ranges.

    ``where`` is the key path of ``data`` in its document and ``lines`` the document's key paths to 1-based lines
    (:func:`read`), to place each problem on its line. Every problem is collected before the one ConfigError."""
    report = _Report(lines)
    obj = _build(cls, dict(data or {}), where, report)
    if report.problems:
        raise ConfigError(report.problems)
    return obj  # type: ignore[return-value]


def to_dict(obj: Any) -> Any:
    """A dataclass config as plain YAML/JSON-able data."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [to_dict(v) for v in obj]
    return obj


@dataclass(frozen=True)
class Document:
    """A config file's data, with the 1-based line of every key path (``a.b``, ``a.list[2]``) in it."""

    data: dict[str, Any]
    lines: dict[str, int]
    duplicates: tuple[Problem, ...] = ()
    """Keys given twice in one mapping (YAML would silently keep the last)."""


def read(path: Path | str) -> Document:
    """Parse a YAML file (or a ``.json`` one, strictly as JSON) keeping each key's line."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from exc
    node = None
    if path.suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from exc
        try:
            node, _ = _compose(text)
        except yaml.YAMLError:  # valid JSON that YAML 1.1 reads otherwise (tabs): kept, without lines
            pass
    else:
        try:
            node, data = _compose(text)
        except yaml.YAMLError as exc:
            raise ConfigError(_yaml_error(path, exc)) from exc
    if data is None:
        return Document({}, {})
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    lines: dict[str, int] = {}
    duplicates: list[Problem] = []
    if node is not None:
        _index(node, "", lines, duplicates)
    return Document(data, lines, tuple(duplicates))


def _yaml_error(path: Path, exc: yaml.YAMLError) -> str:
    """One line: the parser's problem at its line, and what it was parsing since which line."""
    if not isinstance(exc, yaml.MarkedYAMLError) or exc.problem_mark is None:
        return f"{path}: not valid YAML ({' '.join(str(exc).split())})"
    text = exc.problem or "bad syntax"
    if exc.context:
        since = f" from line {exc.context_mark.line + 1}" if exc.context_mark is not None else ""
        text += f"; {exc.context}{since}"
    return f"{path}:{exc.problem_mark.line + 1}: not valid YAML ({text})"


def _compose(text: str) -> tuple[yaml.Node | None, Any]:
    """The node tree (whose marks give the lines; ``safe_load`` drops them) and the data built from it."""
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        return node, (loader.construct_document(node) if node is not None else None)
    finally:
        loader.dispose()


def _index(node: yaml.Node, prefix: str, lines: dict[str, int], duplicates: list[Problem]) -> None:
    if isinstance(node, yaml.MappingNode):
        first: dict[str, int] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode) or key_node.value == "<<":
                continue
            path, line = _join(prefix, key_node.value), key_node.start_mark.line + 1
            if key_node.value in first:
                duplicates.append(Problem(path, f"given twice (first on line {first[key_node.value]})", line=line))
            first.setdefault(key_node.value, line)
            lines[path] = line
            _index(value_node, path, lines, duplicates)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            lines[f"{prefix}[{i}]"] = item.start_mark.line + 1
            _index(item, f"{prefix}[{i}]", lines, duplicates)


def load_yaml(path: Path | str) -> dict[str, Any]:
    """A YAML file's top-level mapping (a key given twice is an error)."""
    doc = read(path)
    if doc.duplicates:
        raise ConfigError(_in_file(doc.duplicates, Path(path).name))
    return doc.data


def load(cls: type[T], path: Path | str) -> T:
    """Load ``cls`` from a YAML file; every problem is named with the file's name and its line."""
    path = Path(path)
    doc = read(path)
    problems = list(doc.duplicates)
    try:
        obj = from_dict(cls, doc.data, lines=doc.lines)
    except ConfigError as exc:
        problems.extend(exc.problems)
    if problems:
        raise ConfigError(_in_file(problems, path.name)) from None
    return obj


def _in_file(problems: Iterable[Problem], name: str) -> list[Problem]:
    """The problems named with their file, in the file's order."""
    out = [dataclasses.replace(p, file=name) for p in problems]
    return sorted(out, key=lambda p: (p.line is None, p.line or 0))


def _join(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name
