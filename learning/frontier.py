"""The trade-off frontier of `flightstack results`: mean flight time against mean clearance per suite (and the
obstacle count in random worlds) for the DT across its RTGs, the ``straight`` baseline across its cruise speeds and
each expert; and the issue's test of it — for every ``straight`` speed, an RTG that flies no slower with no less
clearance (random worlds: no more obstacles within 0.5 m)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from learning.evalreport import COLORS, DISPLAY

SAFETY = {"grid": (("mean_clearance_m", "mean clearance per metre (m), higher is safer"),),
          "random": (("mean_clearance_m", "mean clearance per metre (m), higher is safer"),
                     ("obs_count", "obstacles within 0.5 m, lower is safer"))}
"""Per suite, the safety measures the frontier is drawn (and judged) against."""


def knob_rows(summary: dict[str, Any], suite: str, prefix: str) -> list[tuple[float, str, dict[str, Any]]]:
    """(knob value, label, figures) of the rows ``prefix@value`` in ``suite``, by knob value."""
    rows = [(float(lab.split("@")[1]), lab, per[suite]) for lab, per in summary.items()
            if lab.startswith(prefix + "@") and suite in per]
    return sorted(rows, key=lambda r: r[0])


def _better_or_equal(dt: dict[str, Any], base: dict[str, Any], suite: str) -> bool:
    """Whether the DT row flies no slower than ``base`` with no less safety on every measure of the suite."""
    if None in (dt.get("flight_time_s"), base.get("flight_time_s")) or dt["flight_time_s"] > base["flight_time_s"]:
        return False
    for key, _ in SAFETY[suite]:
        a, b = dt.get(key), base.get(key)
        if a is None or b is None:
            return False
        if (a > b) if key == "obs_count" else (a < b):
            return False
    return True


def frontier_claim(summary: dict[str, Any], suite: str) -> dict[str, Any] | None:
    """The claim row: each straight speed with an RTG that dominates it, or none; None without both series."""
    dts, straights = knob_rows(summary, suite, "dt"), knob_rows(summary, suite, "straight")
    if not dts or not straights:
        return None
    found = []
    for speed, _, base in straights:
        rtg = next((r for r, _, v in dts if _better_or_equal(v, base, suite)), None)
        found.append((speed, rtg))
    measures = " and ".join("no more obstacles within 0.5 m" if k == "obs_count" else "no less mean clearance"
                            for k, _ in SAFETY[suite])
    return {"claim": f"{suite}: for every straight speed an RTG that flies no slower with {measures}",
            "measured": ", ".join(f"{v:g} m/s: {'RTG ' + format(r, 'g') if r is not None else 'none'}"
                                  for v, r in found),
            "holds": all(r is not None for _, r in found)}


def _goals(v: dict[str, Any]) -> str:
    return f"{v.get('successes', '?')}/{v.get('episodes', '?')}"


def plot_frontier(summary: dict[str, Any], suite: str, experts: tuple[str, ...], path: Path) -> bool:
    """``path``: one panel per safety measure of the suite, flight time on x; the DT's RTGs and straight's
    speeds joined in knob order and labelled, each expert a point. False (nothing written) without rows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dts, straights = knob_rows(summary, suite, "dt"), knob_rows(summary, suite, "straight")
    points = [(e, summary[e][suite]) for e in experts if e in summary and suite in summary[e]]
    if not dts and not straights and not points:
        return False
    measures = SAFETY[suite]
    fig, axes = plt.subplots(1, len(measures), figsize=(6.2 * len(measures), 4.6), squeeze=False)
    for ax, (key, ylabel) in zip(axes[0], measures):
        for rows, name, colour, fmt in ((dts, "DT, RTG", "tab:red", "o-"),
                                        (straights, "Straight, m/s", COLORS["straight"], "s--")):
            xy = [(knob, v["flight_time_s"], v[key]) for knob, _, v in rows
                  if v.get("flight_time_s") is not None and v.get(key) is not None]
            if not xy:
                continue
            ax.plot([x for _, x, _ in xy], [y for _, _, y in xy], fmt, color=colour, label=name)
            goals = {knob: v for knob, _, v in rows}
            for knob, x, y in xy:
                ax.annotate(f"{knob:g} ({_goals(goals[knob])})", (x, y), textcoords="offset points", xytext=(4, 4),
                            fontsize=7, color=colour)
        for name, v in points:
            if v.get("flight_time_s") is not None and v.get(key) is not None:
                ax.plot(v["flight_time_s"], v[key], "D", color=COLORS.get(name, "k"),
                        label=f"{DISPLAY.get(name, name)} ({_goals(v)})")
        ax.set_xlabel("mean flight time of successful flights (s), lower is faster")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    unplaced = [f"{lab} ({_goals(v)})" for lab, v in (*[(f"RTG {k:g}", v) for k, _, v in dts],
                                                       *[(f"straight {k:g} m/s", v) for k, _, v in straights],
                                                       *[(DISPLAY.get(n, n), v) for n, v in points])
                if v.get("flight_time_s") is None]
    fig.suptitle(f"{suite} worlds: mean over each row's successful flights (goals in brackets)", fontsize=10)
    if unplaced:
        fig.text(0.01, 0.01, "no successful flight, not placed: " + ", ".join(unplaced), fontsize=7)
    fig.tight_layout(rect=(0, 0.04 if unplaced else 0, 1, 1))
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True

