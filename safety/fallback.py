"""What flies when the planner has no plan: keep the last plan while enough of it remains, else brake.

A plan was checked when it was made, so flying on along it for a while is what EGO-Planner does after a failed
replan. But a plan that runs out while the vehicle still moves would leave the setpoint jumping to its end point
and the vehicle overshooting it, so close to its end the fallback switches to a smooth stop: a quintic from the
reference state to rest, decelerating at ``decel_m_s2`` on average, along the current direction of travel or
toward where the plan itself goes, whichever the newest map finds clearer (D40: a straight stop from a plan
curving round a pillar cuts the corner into it).

The last plan was checked against the map it was made on. Given the newest map's clearance, the fallback keeps
it only while it still keeps clear there (``keep_clearance_m``, or no closer than it is now where it is already
nearer): a replan withheld because the new map shows an obstacle must not leave the vehicle flying on towards it.

Once stopped, the vehicle holds where its estimate says the stop ended, and PX4's estimate wanders: over a long
hold the true vehicle strays from the hold point (``px4_sih``: p95 0.29 m, p99 0.35 m), so a hold that was clear
enough for a plan passing by is not clear enough to wait at. Given ``hold_clearance_m``, a hold the newest map
finds nearer than that to an obstacle backs off: a short rest-to-rest move, at most ``hold_reach_m``, to the
nearest point that clear (else the clearest within reach, if clearer), never nearer to an obstacle on the way.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from planner import quintic
from planner.trajectory import Trajectory


@dataclass(frozen=True)
class FallbackConfig:
    keep_min_s: float = field(default=1.0, metadata={"min": 0.0})
    """Keep flying the last plan while at least this much of it is left."""
    decel_m_s2: float = field(default=1.5, metadata={"min": 0.1})
    min_stop_s: float = field(default=0.6, metadata={"min": 0.1})
    keep_clearance_m: float = field(default=0.3, metadata={"min": 0.0})
    """The last plan is kept only if what is left of it, and the stop after it, keep this far from obstacles on
    the newest map (or, if it is nearer already, get no nearer); else the vehicle brakes (docs/decisions.md
    D29). 0: keep regardless, as EGO-Planner does."""
    hold_clearance_m: float = field(default=0.55, metadata={"min": 0.0})
    """A vehicle at rest backs off to keep this far from obstacles on the newest map, and a stop ends where it
    can: the vehicle radius 0.25 m plus the p95 of a ``px4_sih`` hold's wander, 0.29 m (docs/decisions.md D67);
    0: it holds where it stopped, and stops as before."""
    hold_reach_m: float = field(default=0.5, metadata={"min": 0.05})
    """How far one back-off moves the hold at most."""


Clearance = Callable[[np.ndarray], np.ndarray]
"""Distance (m) to the nearest known obstacle at points (n, 3): the newest map's, e.g. ``LocalGrid.distance``."""


def brake(stamp_s: float, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, cfg: FallbackConfig,
          along: Trajectory | None = None, clearance: Clearance | None = None) -> Trajectory:
    """Come to rest from (pos, vel, acc) in 2|v|/decel (at least min_stop_s): stopping |v|·T/2 straight ahead, or,
    given the plan being flown (``along``), at the point that plan reaches T/2 later: where the plan flown on at
    a speed falling linearly to zero would stop, its way round an obstacle kept. Given the newest map's
    ``clearance``, the stop that keeps further from obstacles is taken (the plan's on a tie); with
    ``hold_clearance_m``, stops ending aside of the straight one (as far as ``decel_m_s2`` allows) compete too, and
    any that keeps ``hold_clearance_m`` is clear enough (the first such: the plan's, the straight, the nearest)."""
    speed = float(np.linalg.norm(vel))
    t = max(2.0 * speed / cfg.decel_m_s2, cfg.min_stop_s)
    head = quintic.head_from_state(pos, vel, acc)
    ends = [np.asarray(pos, float) + np.asarray(vel, float) * t / 2.0]
    if along is not None and along.end_s >= stamp_s + t / 2.0:
        ends.insert(0, along.sample(np.array([stamp_s + t / 2.0]))[0])
    if clearance is None:
        ends = ends[:1]  # nothing to compare them on: the plan's stop where there is one
    elif cfg.hold_clearance_m > 0.0:  # stops that end aside, as far as the deceleration allows, for the hold
        reach = min(cfg.hold_reach_m, cfg.decel_m_s2 * t * t / _PEAK_ACC)
        straight = ends[-1]
        ends += [straight + np.array([dx, dy, 0.0]) for dx, dy in _rings((reach / 2.0, reach), 8)]
    stops = [_to_rest(stamp_s, head, end, t, "brake") for end in ends]
    if len(stops) == 1:
        return stops[0]
    ts = stamp_s + np.linspace(0.0, t, 12)
    margins = [float(clearance(stop.sample(ts)).min()) for stop in stops]
    if cfg.hold_clearance_m > 0.0:  # clear enough to hold is enough: the nearest such stop, the plan's first
        margins = [min(m, cfg.hold_clearance_m) for m in margins]
    return stops[int(np.argmax(margins))]  # argmax takes the first (the plan's) on a tie


def then_stop(plan: Trajectory, stamp_s: float, span_s: float, cfg: FallbackConfig, samples: int,
              stop_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Where a plan goes if it is flown for ``span_s`` from ``stamp_s`` and then braked to rest: (times after
    ``stamp_s`` (n,), points (n, 3)), ``samples`` along the plan and ``stop_samples`` along the stop after it."""
    span = min(span_s, plan.duration_s)
    dt = np.linspace(0.0, span, samples)
    p, v, a = plan.state(stamp_s + span)
    stop = brake(stamp_s + span, p, v, a, cfg)
    dt_stop = np.linspace(0.0, stop.duration_s, stop_samples + 1)[1:]
    pts = np.vstack([plan.sample(stamp_s + dt), stop.sample(stop.stamp_s + dt_stop)])
    times = np.concatenate([dt, span + dt_stop])
    return times, pts


def fallback(current: Trajectory, stamp_s: float, cfg: FallbackConfig, clearance: Clearance | None = None
             ) -> Trajectory:
    """The trajectory to fly when a replan gave nothing: ``current`` if enough of it is left (and, given the
    newest map's ``clearance``, it still keeps clear), else a stop."""
    if current.planner in ("brake", "hold"):
        if clearance is None or cfg.hold_clearance_m <= 0.0 or stamp_s < current.end_s:
            return current  # still stopping, or no back-off asked for
        return back_off(current.sample(np.array([stamp_s]))[0], stamp_s, cfg, clearance) or current
    if current.end_s - stamp_s >= cfg.keep_min_s and (clearance is None or _still_clear(current, stamp_s, cfg,
                                                                                        clearance)):
        return current
    p, v, a = current.state(stamp_s)
    return brake(stamp_s, p, v, a, cfg, current, clearance)


def _still_clear(current: Trajectory, stamp_s: float, cfg: FallbackConfig, clearance: Clearance) -> bool:
    """Whether the part of ``current`` the fallback would still fly, and the stop after it, keep clear."""
    if cfg.keep_clearance_m <= 0.0:
        return True
    _, pts = then_stop(current, stamp_s, max(current.end_s - stamp_s - cfg.keep_min_s, 0.0), cfg, 12, 6)
    d = clearance(pts)
    return bool(d.min() >= min(cfg.keep_clearance_m, d[0]) - 1e-6)


_BACK_OFF_RINGS = 5
_BACK_OFF_DIRECTIONS = 16
_PEAK_ACC = 5.8
"""A rest-to-rest quintic moving d in T peaks at 10 / sqrt(3) d / T^2 (5.77), rounded up: the moves and stops
sized with it stay within ``decel_m_s2``."""


def _to_rest(stamp_s: float, head: np.ndarray, end: np.ndarray, t: float, name: str) -> Trajectory:
    """The quintic from ``head`` (a0..a2) that comes to rest at ``end`` after ``t`` seconds."""
    tail = quintic.solve_boundary(head, end, np.zeros(3), np.zeros(3), t)
    return Trajectory.single(stamp_s, quintic.from_head_tail(head, tail), t, name)


def _rings(radii, n: int) -> np.ndarray:
    """(len(radii) * n, 2) horizontal offsets: ``n`` directions on each ring, the rings in the order given."""
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return (np.asarray(radii, float)[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)[None]).reshape(-1, 2)


def back_off(pos: np.ndarray, stamp_s: float, cfg: FallbackConfig, clearance: Clearance) -> Trajectory | None:
    """A rest-to-rest move from the hold at ``pos`` to where the newest map's ``clearance`` is at least
    ``hold_clearance_m`` (the nearest such point within ``hold_reach_m``; none: the clearest point within reach if
    clearer than here), whose samples get no nearer to an obstacle than ``pos`` is; None where the hold is clear
    enough or no such move exists. The move's mean deceleration is about ``decel_m_s2``."""
    pos = np.asarray(pos, float)
    here = float(clearance(pos[None])[0])
    if here >= cfg.hold_clearance_m - 1e-6:  # (a back-off's end point is that clear, to rounding)
        return None
    offsets = _rings(cfg.hold_reach_m * np.arange(1, _BACK_OFF_RINGS + 1) / _BACK_OFF_RINGS, _BACK_OFF_DIRECTIONS)
    cands = np.tile(pos, (len(offsets), 1))
    cands[:, :2] += offsets
    d = clearance(cands)
    dist = np.linalg.norm(offsets, axis=1)
    clear = d >= cfg.hold_clearance_m
    # The nearest point clear enough (the clearer on a tie of distance); else the clearest, if clearer than here.
    order = np.lexsort((-d, dist)) if clear.any() else np.argsort(-d)
    for i in order:
        if not clear[i] and (clear.any() or d[i] <= here + 1e-6):
            continue
        t = max(cfg.min_stop_s, float(np.sqrt(_PEAK_ACC * dist[i] / cfg.decel_m_s2)))
        move = _to_rest(stamp_s, quintic.head_from_state(pos, np.zeros(3), np.zeros(3)), cands[i], t, "hold")
        if float(clearance(move.sample(stamp_s + np.linspace(0.0, t, 12))).min()) >= here - 1e-6:
            return move
    return None
