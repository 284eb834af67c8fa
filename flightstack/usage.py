"""Command-line usage errors, the output-directory check, the RTG list and switch parsers and the recorded command
line, shared by every command."""

from __future__ import annotations

import argparse
import dataclasses
import math
import shlex
import sys
from pathlib import Path


def command_line(args: argparse.Namespace) -> str:
    """The command line as typed, for the files a run writes."""
    return "flightstack " + " ".join(shlex.quote(a) for a in getattr(args, "argv", sys.argv[1:]))


class UsageError(Exception):
    """Bad command-line input; printed as one line, exit code 2."""


def check_out_dir(out: Path, flag: str = "--out") -> None:
    """Fail before anything is written if ``out`` (given as ``flag``) cannot hold results. A probe file is created
    and removed; a directory made only for probing is removed again, so a failed check leaves nothing behind."""
    existed = out.exists()
    if existed and not out.is_dir():
        raise UsageError(f"{flag} {out}: exists and is not a directory")
    made = []
    try:
        for parent in reversed([out, *out.parents]):
            if not parent.exists():
                parent.mkdir()
                made.append(parent)
        probe = out / ".write-probe"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        for d in reversed(made):
            try:
                d.rmdir()
            except OSError:
                pass
        raise UsageError(f"{flag} {out}: not writable ({exc.strerror or exc})") from None
    for d in reversed(made):
        d.rmdir()


SUITES = ("grid", "random")
"""The world suites (``sim.worlds.SUITES``; named here so that the onboard command line needs no simulator)."""
SENSING_NAMES = ("oracle", "camera")
"""The map sources of the offline loop (``learning.planners.SENSING_NAMES``)."""

RTG_LIST_FORM = "RTG values A,B,... e.g. 9.5,16.5"
RTG_SWITCH_FORM = "T:R0:R1, fly RTG R0 until T s after the start, then R1, e.g. 15:9.5:16.5"


def _rtg_error(flag: str, text: str, problem: str, form: str) -> UsageError:
    """The one format of every RTG usage error: ``FLAG: PROBLEM (got 'TEXT'; expected FORM)``."""
    return UsageError(f"{flag}: {problem} (got {text!r}; expected {form})")


def _rtg_number(flag: str, text: str, item: str, form: str) -> float:
    try:
        value = float(item)
    except ValueError:
        raise _rtg_error(flag, text, f"{item!r} is not a number", form) from None
    if not math.isfinite(value):
        raise _rtg_error(flag, text, f"{item!r} is not a finite number", form)
    return value


def parse_rtgs(text: str, flag: str = "--rtg", min_count: int = 1, max_count: int | None = None) -> tuple[float, ...]:
    """``--rtg A,B,...``: distinct finite RTG values, in the order given; ``min_count``/``max_count`` bound how
    many the command takes (``sim`` flies one, ``results`` needs two for a trend)."""
    form = "one RTG value, e.g. 10.6" if max_count == 1 else RTG_LIST_FORM
    items = [t.strip() for t in text.split(",")]
    if not any(items):
        raise _rtg_error(flag, text, "no value given", form)
    if "" in items:
        raise _rtg_error(flag, text, "an empty value between commas", form)
    values = tuple(_rtg_number(flag, text, item, form) for item in items)
    twice = next((v for i, v in enumerate(values) if v in values[:i]), None)
    if twice is not None:
        raise _rtg_error(flag, text, f"{twice:g} is given twice", form)
    if len(values) < min_count:
        raise _rtg_error(flag, text, f"needs at least {min_count} values", form)
    if max_count is not None and len(values) > max_count:
        raise _rtg_error(flag, text, "takes one value here" if max_count == 1 else f"takes at most {max_count}",
                         form)
    return values


def parse_speeds(text: str, flag: str = "--straight-speeds") -> tuple[float, ...]:
    """``--straight-speeds A,B,...``: distinct cruise speeds in m/s, each within the baseline's range."""
    from planner.straight import StraightConfig

    meta = next(f.metadata for f in dataclasses.fields(StraightConfig) if f.name == "speed_m_s")
    try:
        values = tuple(float(t) for t in text.split(","))
    except ValueError:
        raise UsageError(f"{flag} {text!r}: comma-separated speeds in m/s, e.g. 0.6,0.8,1.0,1.2") from None
    bad = next((v for v in values if not meta["min"] <= v <= meta["max"]), None)
    if bad is not None:
        raise UsageError(f"{flag}: {bad:g} m/s is outside the baseline's range [{meta['min']:g}, {meta['max']:g}]")
    if len(set(values)) != len(values):
        raise UsageError(f"{flag} {text!r}: a speed is given twice")
    return values


def parse_rtg_switch(text: str, flag: str = "--rtg-switch") -> tuple[float, float, float]:
    """``--rtg-switch T:R0:R1``: fly RTG R0 until T seconds after the start, then R1. Returns (T, R0, R1)."""
    items = [t.strip() for t in text.split(":")]
    if len(items) != 3:
        raise _rtg_error(flag, text, f"needs three numbers T:R0:R1, not {len(items)}", RTG_SWITCH_FORM)
    t, r0, r1 = (_rtg_number(flag, text, item, RTG_SWITCH_FORM) for item in items)
    if t <= 0:
        raise _rtg_error(flag, text, f"the switch time T must be > 0 s, not {t:g}", RTG_SWITCH_FORM)
    if r0 == r1:
        raise _rtg_error(flag, text, "R0 and R1 are the same RTG: nothing switches", RTG_SWITCH_FORM)
    return t, r0, r1


def check_out_file(path: str, suffix: str, flag: str) -> Path:
    """An output file's path (``flag``): ending in ``suffix``, not a directory, in a folder that can hold it."""
    p = Path(path)
    if p.suffix != suffix:
        raise UsageError(f"{flag} {p}: give a path ending in {suffix}")
    if p.exists() and not p.is_file():
        raise UsageError(f"{flag} {p}: exists and is not a file")
    check_out_dir(p.parent if str(p.parent) else Path("."), flag)
    return p
