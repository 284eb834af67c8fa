"""Closed-loop flight of one planner in one simulated world (offline: imports ``sim``).

The loop mirrors the onboard one: at 2 Hz the map source gives the local window, the planner plans from the
reference state, and the trajectory is sampled into position + velocity + acceleration setpoints at 50 Hz for the
PX4-like controller, integrated at 100 Hz. The flight ends at the goal, at a collision, or at the time limit.
Everything onboard (map registration, planner, gate, fallback, heading) sees the vehicle's estimated state; the
camera sees from the true pose, and collisions and the record are the truth's.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from control.setpoints import SetpointConfig, heading, sample
from planner.observation import Observation, ObservationConfig, build_observation
from planner.protocol import Planner
from planner.trajectory import Trajectory
from safety.decision import decide
from safety.fallback import FallbackConfig
from safety.gate import Gate, GateConfig
from sim.dynamics import DynamicsConfig, Multicopter, VehicleState
from sim.world import World


@dataclass(frozen=True)
class EpisodeConfig:
    plan_rate_hz: float = field(default=2.0, metadata={"min": 0.5, "max": 20.0})
    setpoint_rate_hz: float = field(default=50.0, metadata={"min": 2.0, "max": 200.0})
    record_rate_hz: float = field(default=20.0, metadata={"min": 10.0, "max": 100.0})
    goal_tolerance_m: float = field(default=0.5, metadata={"min": 0.05})
    """The flight succeeds when the vehicle centre comes this close to the goal."""
    time_limit_s: float = field(default=240.0, metadata={"min": 1.0})
    vehicle_radius_m: float = field(default=0.25, metadata={"min": 0.05})
    """A collision is the vehicle centre coming closer than this to an obstacle surface."""
    stray_limit_m: float = field(default=1.0, metadata={"min": 0.1})
    """If the vehicle is this far from the reference, the next plan starts from the vehicle's own state."""
    yaw_lookahead_s: float = field(default=1.0, metadata={"min": 0.0})
    """The heading setpoint points at the trajectory this far ahead (the camera looks where the drone goes)."""
    look_at_withheld: bool = True
    """Where the fallback holds the heading and the plan was withheld for ``unseen``, turn toward that plan
    instead, so that the camera can observe what kept it from flying (docs/decisions.md D38)."""
    gate: GateConfig = field(default_factory=GateConfig)
    """The safety gate every planner's plan passes before it flies."""
    fallback: FallbackConfig = field(default_factory=FallbackConfig)
    setpoints: SetpointConfig = field(default_factory=SetpointConfig)
    """What the setpoint stage feeds forward (drag, lead): the vehicle's, so a preset brings its own."""


class MapSource(Protocol):
    """Gives the local occupancy window around the vehicle (ground truth, or the camera's rolling map)."""

    name: str

    def reset(self) -> None: ...

    def window(self, state: VehicleState, truth: VehicleState | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The window about ``state``, the vehicle's estimate; ``truth`` is where the vehicle really is (where a
        camera sees from; None: the estimate is the truth)."""
        ...


@dataclass
class EpisodeLog:
    """What one flight produced: samples at the record rate, events, plan latencies."""

    t: list[float] = field(default_factory=list)
    pos: list[list[float]] = field(default_factory=list)
    vel: list[list[float]] = field(default_factory=list)
    yaw: list[float] = field(default_factory=list)
    ref: list[list[float]] = field(default_factory=list)
    """The flown plan's position at each sample: ``pos`` - ``ref`` is the vehicle's tracking error."""
    events: list[dict[str, Any]] = field(default_factory=list)
    plan_ms: list[float] = field(default_factory=list)
    outcome: str = "timeout"
    """'goal', 'collision' or 'timeout'."""
    sim_s: float = 0.0
    wall_s: float = 0.0

    def event(self, t: float, kind: str, **detail: Any) -> None:
        self.events.append({"t": round(float(t), 4), "kind": kind, **detail})


StepHook = Callable[[Observation, "Trajectory | None", VehicleState], None]
"""Sees each plan step: the observation, the trajectory the gate let fly (None: the fallback flew), the state
estimate the planner saw."""


class Flight:
    """One flight's running state (vehicle, map source, reference, log), advanced one plan period at a time.

    :func:`fly` runs one to its end; :meth:`branch` copies it (vehicle, map and log, sharing the world), so that
    another planner can fly on from the same moment while this flight goes on (on-policy relabelling,
    ``learning/onpolicy.py``)."""

    def __init__(self, world: World, sensing: MapSource, obs_cfg: ObservationConfig, ep_cfg: EpisodeConfig,
                 dyn_cfg: DynamicsConfig, seed: int = 0, gate: Gate | None = None):
        self.world, self.sensing, self.obs_cfg, self.ep_cfg = world, sensing, obs_cfg, ep_cfg
        self.log = EpisodeLog()
        self.goal = world.goal
        yaw0 = float(np.arctan2(self.goal[1] - world.start[1], self.goal[0] - world.start[0]))
        self.dyn = Multicopter(dyn_cfg, world.start, seed=seed, yaw_rad=yaw0)
        sensing.reset()
        self.traj = Trajectory.hold(0.0, world.start)
        self.steps_per_plan = max(round(dyn_cfg.rate_hz / ep_cfg.plan_rate_hz), 1)
        self.sp_every = max(round(dyn_cfg.rate_hz / ep_cfg.setpoint_rate_hz), 1)
        self.rec_every = max(round(dyn_cfg.rate_hz / ep_cfg.record_rate_hz), 1)
        self.n_step = 0
        if gate is not None and (gate.cfg != ep_cfg.gate or gate.stop != ep_cfg.fallback):
            raise ValueError("the gate handed to a flight must be its episode's (ep_cfg.gate, ep_cfg.fallback)")
        # The planner may hold the same gate (a DT is handed its check): its verdicts on a plan then serve the loop.
        self.gate = gate or Gate(ep_cfg.gate, ep_cfg.fallback)
        _record(self.log, self.dyn, self.traj)

    @property
    def running(self) -> bool:
        return self.log.outcome == "timeout" and self.dyn.t < self.ep_cfg.time_limit_s - 1e-9

    def branch(self) -> Flight:
        """An independent copy from this moment, with a log of its own that starts empty (the world and the
        configs are shared, everything that changes is copied)."""
        return copy.deepcopy(self, memo={id(self.world): self.world, id(self.obs_cfg): self.obs_cfg,
                                         id(self.ep_cfg): self.ep_cfg, id(self.log): EpisodeLog()})

    def observe(self) -> Observation:
        """The map source's window and the reference state now (re-anchored to the vehicle if it strayed), all
        from the vehicle's estimate of its state, as onboard; the camera sees from the truth."""
        state = self.dyn.estimate()
        ref_pos, ref_vel, ref_acc = self.traj.state(state.stamp_s)
        stray = float(np.linalg.norm(ref_pos - state.pos_ned_m))
        if stray > self.ep_cfg.stray_limit_m:
            self.log.event(state.stamp_s, "reanchor", error_m=round(stray, 3))
            ref_pos, ref_vel, ref_acc = state.pos_ned_m, state.vel_ned_m_s, state.acc_ned_m_s2
        o_map, origin = self.sensing.window(state, self.dyn.state())
        s = self.sensing
        return build_observation(state.stamp_s, o_map, origin, ref_pos, ref_vel, ref_acc, self.goal, self.obs_cfg,
                                 state.yaw_rad, getattr(s, "last_known", None), getattr(s, "last_struck", None))

    def period(self, planner: Planner, on_step: StepHook | None = None) -> bool:
        """Observe, plan, gate and fly one plan period; True when the flight ended in it (goal or collision)."""
        log, ep_cfg, dyn = self.log, self.ep_cfg, self.dyn
        state = dyn.estimate()
        obs = self.observe()
        t0 = time.perf_counter()
        result = planner.plan(obs)
        d = decide(result, obs, self.gate, self.traj, ep_cfg.fallback)
        log.plan_ms.append((time.perf_counter() - t0) * 1e3)
        new, withheld, reason = d.new, d.withheld, d.reason
        log.event(state.stamp_s, "plan", source=result.source if new is not None else None, own=result.own and
                  new is not None, guided=result.guided,
                  reasons=[*result.reasons, *([reason] if d.gated else [])])
        if new is None:
            log.event(state.stamp_s, "no_plan", fallback=d.fallback, reason=reason, gate=d.gated)
        self.traj = d.flown
        if on_step is not None:
            on_step(obs, new, state)
        traj, steps_per_plan, sp_every = self.traj, self.steps_per_plan, self.sp_every
        # Setpoints for this plan period, sampled at the setpoint rate (held between samples, as PX4 does).
        ts = state.stamp_s + np.arange(0, steps_per_plan, sp_every) * dyn.dt
        sp_p, sp_v, sp_a = sample(traj, ts, ep_cfg.setpoints)
        look = new is None and ep_cfg.look_at_withheld and reason == "unseen"
        yaw_sp = heading(traj, state.pos_ned_m, state.stamp_s, ep_cfg.yaw_lookahead_s, withheld if look else None)
        batch = np.empty((steps_per_plan, 7))
        for k in range(steps_per_plan):
            j = k // sp_every
            dyn.step(sp_p[j], sp_v[j], sp_a[j], yaw_sp)
            batch[k, :3] = dyn.pos
            batch[k, 3:6] = dyn.vel
            batch[k, 6] = dyn.yaw
            self.n_step += 1
            if self.n_step % self.rec_every == 0:
                _record(log, dyn, traj)
        return _check_end(self.world, log, batch, self.goal, ep_cfg, dyn, steps_per_plan, self.n_step, traj)

    def finish(self) -> EpisodeLog:
        if self.log.outcome == "timeout":
            self.log.event(self.log.t[-1], "timeout")
        self.log.sim_s = self.log.t[-1]
        return self.log


def fly(world: World, planner: Planner, sensing: MapSource, obs_cfg: ObservationConfig,
        ep_cfg: EpisodeConfig, dyn_cfg: DynamicsConfig, seed: int = 0,
        on_step: StepHook | None = None, gate: Gate | None = None) -> EpisodeLog:
    """Fly ``planner`` from the world's start to its goal; returns the log. ``on_step`` sees each plan step;
    ``gate``: the episode's gate, where the planner was handed the same one (default: a new one)."""
    wall0 = time.perf_counter()
    planner.reset(world.goal)
    flight = Flight(world, sensing, obs_cfg, ep_cfg, dyn_cfg, seed, gate)
    while flight.running:
        if flight.period(planner, on_step):
            break
    log = flight.finish()
    log.wall_s = time.perf_counter() - wall0
    return log


def _record(log: EpisodeLog, dyn: Multicopter, traj: Trajectory) -> None:
    log.t.append(round(dyn.t, 4))
    log.pos.append(dyn.pos.tolist())
    log.ref.append(traj.sample(dyn.t)[0].tolist())
    log.vel.append(dyn.vel.tolist())
    log.yaw.append(round(dyn.yaw, 5))


def _check_end(world: World, log: EpisodeLog, batch: np.ndarray, goal: np.ndarray, cfg: EpisodeConfig,
               dyn: Multicopter, steps: int, n_step: int, traj: Trajectory) -> bool:
    """Collision or goal within the last plan period: truncate the record at that physics step."""
    pos = batch[:, :3]
    hit = np.nonzero(world.collides(pos, cfg.vehicle_radius_m))[0]
    at_goal = np.nonzero(np.linalg.norm(pos - goal, axis=1) < cfg.goal_tolerance_m)[0]
    first_hit = hit[0] if len(hit) else steps
    first_goal = at_goal[0] if len(at_goal) else steps
    k = min(first_hit, first_goal)
    if k >= steps:
        return False
    t_end = round((n_step - steps + k + 1) * dyn.dt, 4)
    # Drop recorded samples after the end and close the record with the exact end sample.
    while log.t and log.t[-1] > t_end + 1e-9:
        log.t.pop(), log.pos.pop(), log.vel.pop(), log.yaw.pop(), log.ref.pop()
    if not log.t or log.t[-1] < t_end - 1e-9:
        log.t.append(t_end)
        log.pos.append(batch[k, :3].tolist())
        log.ref.append(traj.sample(t_end)[0].tolist())
        log.vel.append(batch[k, 3:6].tolist())
        log.yaw.append(round(float(batch[k, 6]), 5))
    if first_hit <= first_goal:
        log.outcome = "collision"
        d, oid = world.nearest(pos[k][None])
        log.event(t_end, "collision", obstacle=int(oid[0]), clearance_m=round(float(d[0]), 3))
    else:
        log.outcome = "goal"
        log.event(t_end, "goal")
    return True
