"""``flightstack replay FILE.mcap``: a flight recording fed through the same onboard cores as in flight — depth
frames into the map (``flightstack.stages.MapStage``), the map window and the recorded vehicle state into an
observation, the planner, the gate and the fence (``safety.decision.decide``) — on the recording's own clock, as
fast as it goes.

- ``open-loop``: every plan step is made again and judged; the summary says what flew.
- ``compare``: each replayed plan is checked against the recorded one. The same model and config give the same
  plans within ``atol`` (exit 0); anything else is a per-step diff (RTG, coefficient deltas, the plans' clearance,
  the decision) and exit 1.

Each step is replayed from what the application had when it planned: the frames fused before it cut its window
(``frames_fused``), the vehicle state and commanded reference it planned from, the RTG it set, and the plan it was
flying (the fallback brakes from that one). Ground-station parameter changes apply at their times.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core.config import ConfigError, from_dict, load_yaml
from flightstack.onboard_config import OnboardConfig, repo_path
from flightstack.stages import MapStage
from perception.config import OnboardPerception
from perception.pointcloud import DepthToCloud
from perception.types import CameraIntrinsics, DepthFrame, Pose
from planner.observation import build_observation, window_origin
from planner.protocol import PlanResult
from planner.registry import PlannersConfig, load_planners_config, make_planner
from planner.trajectory import Trajectory
from recorder.reader import Recording, RecordingError, read_recording
from safety.decision import decide, map_clearance
from safety.gate import Gate
from safety.geofence import FencedGate, Geofence, GeofenceConfig

MODES = ("open-loop", "compare")
ATOL = 1e-5
"""Coefficients, durations and stamps within this of the recorded ones are the same plan."""
REQUIRED = ("/config", "/planner/step")
RETIRED = {"dt": ("wide_clearance_m", "wide_guide_weight", "repair_iters", "repair_clearance_m")}
"""Planner settings, by ``planners.yaml`` section, that a recording's ``/config`` may hold and this runtime does
not have: a replay drops them from the recorded config and says so in its notes."""


@dataclass
class StepDiff:
    step: int
    t_s: float
    """Seconds since the first plan step."""
    what: list[str]
    rtg_recorded: float | None
    rtg_replayed: float | None
    coeff_delta: float
    """Largest |Δ| over the plan's coefficients (inf: one side has no plan)."""
    clearance_recorded_m: float | None
    clearance_replayed_m: float | None

    def to_json(self) -> dict[str, Any]:
        return {k: (round(v, 6) if isinstance(v, float) and math.isfinite(v) else v)
                for k, v in dataclasses.asdict(self).items()}


@dataclass
class ReplayResult:
    path: str
    mode: str
    steps: int = 0
    frames: int = 0
    flight_s: float = 0.0
    """The recording's span of plan steps (s)."""
    wall_s: float = 0.0
    identical: int = 0
    diffs: list[StepDiff] = field(default_factory=list)
    flown_new: int = 0
    gated: int = 0
    fallback: int = 0
    truncated: bool = False
    complete_until_s: float | None = None
    end_reason: str = ""
    notes: list[str] = field(default_factory=list)
    rtgs: list[float] = field(default_factory=list)
    held_steps: int = 0

    @property
    def speedup(self) -> float:
        return self.flight_s / self.wall_s if self.wall_s > 0 else math.inf

    @property
    def ok(self) -> bool:
        return self.mode != "compare" or not self.diffs

    def summary(self) -> dict[str, Any]:
        return {"recording": self.path, "mode": self.mode, "steps": self.steps, "frames_fused": self.frames,
                "identical_steps": self.identical if self.mode == "compare" else None,
                "differing_steps": len(self.diffs) if self.mode == "compare" else None,
                "new_plans_flown": self.flown_new, "gate_refusals": self.gated, "fallback_steps": self.fallback,
                "held_steps": self.held_steps, "rtg_values": sorted(set(self.rtgs)),
                "flight_s": round(self.flight_s, 2), "replay_wall_s": round(self.wall_s, 2),
                "speedup_x": round(self.speedup, 1) if math.isfinite(self.speedup) else None,
                "truncated": self.truncated, "complete_until_s": self.complete_until_s,
                "end_reason": self.end_reason, "notes": self.notes, "ok": self.ok}


def load_replay_configs(rec: Recording, onboard_yaml: str | None, planners_yaml: str | None
                        ) -> tuple[OnboardConfig, OnboardPerception | None, PlannersConfig, dict | None]:
    """The configs the flight ran with, from the recording (or the YAML files given instead)."""
    c = rec.messages["/config"][0]
    try:
        onboard, planners = c["onboard"], without_retired(c.get("planners"))
        if onboard_yaml:  # the YAML's keys over the recorded config (ConfigError names a bad key in the file)
            onboard = merged(onboard, load_yaml(onboard_yaml))
        if planners_yaml:
            planners = merged(planners or {}, load_yaml(planners_yaml))
        where = "the recording's /config" + (" with the YAML given" if onboard_yaml or planners_yaml else "")
        cfg = from_dict(OnboardConfig, onboard, where)
        perc = from_dict(OnboardPerception, c["perception"], where) if c.get("perception") else None
        pcfg = from_dict(PlannersConfig, planners, where) if planners is not None \
            else load_planners_config(repo_path(cfg.planner.planners_config))
    except ConfigError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(f"{rec.path}: its /config does not load: {exc}") from None
    return cfg, perc, pcfg, c.get("model")


def without_retired(planners: dict | None) -> dict | None:
    """A recorded planners config less the :data:`RETIRED` settings."""
    if not isinstance(planners, dict):
        return planners
    out = dict(planners)
    for section, keys in RETIRED.items():
        if isinstance(out.get(section), dict):
            out[section] = {k: v for k, v in out[section].items() if k not in keys}
    return out


def retired_in(rec: Recording) -> list[str]:
    """The :data:`RETIRED` settings the recording's ``/config`` holds, as ``section.key``."""
    planners = rec.messages["/config"][0].get("planners")
    if not isinstance(planners, dict):
        return []
    return [f"{section}.{k}" for section, keys in RETIRED.items() if isinstance(planners.get(section), dict)
            for k in keys if k in planners[section]]


def merged(base: dict, over: dict) -> dict:
    """``over``'s keys over ``base``, section by section."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


class Replayer:
    """One recording through the onboard cores (see the module docstring)."""

    def __init__(self, rec: Recording, mode: str = "compare", model: str | None = None,
                 onboard_yaml: str | None = None, planners_yaml: str | None = None, view: Any = None,
                 atol: float = ATOL, rtg: float | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"--mode {mode!r}: choose from {', '.join(MODES)}")
        self.rec, self.mode, self.atol, self.view, self.rtg = rec, mode, atol, view, rtg
        cfg, perc, pcfg, model_rec = load_replay_configs(rec, onboard_yaml, planners_yaml)
        self.cfg = cfg
        self.result = ReplayResult(str(rec.path), mode, truncated=rec.truncated,
                                   complete_until_s=rec.complete_until_s, end_reason=rec.end_reason)
        self.gate = Gate(dataclasses.replace(cfg.gate, max_speed_m_s=min(cfg.gate.max_speed_m_s,
                                                                         cfg.planner.speed_max_m_s)), cfg.fallback)
        self._fences = list(rec.messages.get("/safety/geofence", []))
        self.checked = FencedGate(self.gate, Geofence(cfg.geofence))
        self._apply_fences(self._fences[0]["t"] if self._fences else -math.inf)
        model_dir = model or (model_rec or {}).get("dir") or cfg.planner.model
        if model is not None:
            self.result.notes.append(f"model {model} instead of the recorded {(model_rec or {}).get('dir')}")
        if rtg is not None:
            self.result.notes.append(f"RTG {rtg:g} at every step instead of the recorded")
        if onboard_yaml or planners_yaml:
            self.result.notes.append(f"config {onboard_yaml or planners_yaml} instead of the recorded one")
        retired = retired_in(rec)
        if retired:
            self.result.notes.append(f"recorded settings this runtime does not have, ignored: {', '.join(retired)}")
        self.planner = make_planner(cfg.planner.planner, pcfg, repo_path(str(model_dir)), cfg.planner.rtg,
                                    self.checked.check)
        self.map: MapStage | None = None
        if perc is not None and rec.messages.get("/map/fused"):
            obs = cfg.observation
            vmap = dataclasses.replace(perc.voxel_map, shape=tuple(obs.shape), res_m=obs.res_m)
            self.map = MapStage(DepthToCloud(perc.pointcloud, perc.mount), vmap, tuple(obs.shape), obs.res_m,
                                cfg.camera.swept_radius_m)
        self._fused = sorted(rec.messages.get("/map/fused", []), key=lambda m: m["seq"])
        self._images = {m["seq"]: m["image"] for m in rec.messages.get("/camera/depth", []) if "image" in m}
        self._next_frame = 0
        self._params = list(rec.messages.get("/gcs/param", []))
        self._plannings = [m["t"] for m in rec.messages.get("/mode", []) if m.get("to") == "PLANNING"]

    # ---- the steps --------------------------------------------------------------------------------------------

    def run(self) -> ReplayResult:
        steps = self.rec.messages["/planner/step"]
        wall0 = time.perf_counter()
        if self.view is not None:  # what flew, as recorded; the replayed steps are drawn beside it
            events = [(m["t"], topic, m) for topic in ("/mode", "/vehicle/state", "/setpoint")
                      for m in self.rec.messages.get(topic, [])]
            for _, topic, m in sorted(events, key=lambda e: e[0]):
                self.view.log(topic, m)
        last_t = -math.inf
        for msg in steps:
            if any(last_t < t <= msg["t"] for t in self._plannings) or last_t == -math.inf:
                self.planner.reset(np.asarray(msg["goal_ned_m"], float))  # as the application, each planning
            self._apply_params(msg["t"])
            self._step(msg)
            last_t = msg["t"]
        r = self.result
        r.wall_s = time.perf_counter() - wall0
        r.steps = len(steps)
        r.flight_s = (steps[-1]["t"] - steps[0]["t"]) + 1.0 / self.cfg.planner.rate_hz if steps else 0.0
        r.frames = self.map.frames if self.map is not None else 0
        return r

    def _apply_fences(self, t: float) -> None:
        """The fence the application had at ``t`` (set at READY about home; a fault may replace it)."""
        while self._fences and self._fences[0]["t"] <= t:
            f = self._fences.pop(0)
            try:
                fcfg = from_dict(GeofenceConfig, f["config"], "the recording's /safety/geofence")
            except ValueError as exc:
                raise RecordingError(f"{self.rec.path}: its /safety/geofence does not load: {exc}") from None
            self.checked.fence = Geofence(fcfg, np.nan_to_num(np.asarray(f["home_ned_m"], float)))

    def _apply_params(self, t: float) -> None:
        self._apply_fences(t)
        while self._params and self._params[0]["t"] <= t:
            p = self._params.pop(0)
            if p["name"] == "FS_SPEED_MAX":
                self.gate.cfg = dataclasses.replace(self.gate.cfg, max_speed_m_s=min(self.cfg.gate.max_speed_m_s,
                                                                                     float(p["value"])))

    def _fuse_until(self, frames_fused: int) -> None:
        while self._next_frame < len(self._fused) and self._fused[self._next_frame]["seq"] <= frames_fused:
            meta = self._fused[self._next_frame]
            self._next_frame += 1
            units = self._images.get(meta["seq"])
            if units is None:
                self.result.notes.append(f"frame {meta['seq']}: no depth image recorded")
                continue
            pose = Pose(float(meta["stamp_s"]), np.asarray(meta["pose"]["pos_ned_m"], float),
                        np.asarray(meta["pose"]["q_ned_frd"], float))
            k = meta["intrinsics"]
            intr = CameraIntrinsics(int(k["width"]), int(k["height"]), float(k["fx"]), float(k["fy"]),
                                    float(k["cx"]), float(k["cy"]))
            to_cloud = self.map.to_cloud
            if meta["layout"] == "sampled":
                cloud = to_cloud.from_sampled(units.astype(np.uint16), float(meta["depth_scale_m"]), intr,
                                              pose.stamp_s, pose, int(meta["frame_index"]))
            else:
                frame = DepthFrame(pose.stamp_s, units.astype(np.uint16), float(meta["depth_scale_m"]), intr,
                                   int(meta["frame_index"]), "replay")
                cloud = to_cloud(frame, pose)
            self.map.fuse(cloud, pose)
            if self.view is not None:
                self.view.cloud(meta["t"], cloud.points_ned_m)

    def _step(self, msg: dict) -> None:
        cfg, now = self.cfg, float(msg["t"])
        pos = np.asarray(msg["pos_ned_m"], float)
        if self.map is not None:
            self._fuse_until(int(msg["frames_fused"]))
            win = self.map.window(now, pos)
            o_map, origin, known, struck = win.o_map, win.origin_ned_m, win.o_known, win.o_struck
        else:
            shape = tuple(cfg.observation.shape)
            o_map, known, struck = np.zeros(shape, np.uint8), None, None
            origin = window_origin(pos, shape, cfg.observation.res_m)
        obs = build_observation(now, o_map, origin, np.asarray(msg["ref_pos_ned_m"], float),
                                np.asarray(msg["ref_vel_ned_m_s"], float), np.asarray(msg["ref_acc_ned_m_s2"], float),
                                np.asarray(msg["goal_ned_m"], float), cfg.observation, float(msg["yaw_rad"]),
                                known, struck)
        set_rtg = getattr(self.planner, "set_rtg", None)
        rtg = None
        if set_rtg is not None and msg.get("rtg") is not None:
            rtg = set_rtg(float(msg["rtg"] if self.rtg is None else self.rtg))
            self.result.rtgs.append(round(float(rtg), 4))
        try:
            result = self.planner.plan(obs)
        except Exception:  # as in flight: the fallback flies from a step whose planner crashed
            result = PlanResult(None, getattr(self.planner, "name", "planner"), reasons=("planner_error",))
        current = Trajectory.from_json(msg["current"]) if msg.get("current") else Trajectory.hold(now, pos)
        d = decide(result, obs, self.checked, current, cfg.fallback)
        r = self.result
        r.flown_new += int(d.new is not None)
        r.gated += int(d.gated)
        r.fallback += int(d.new is None)
        r.held_steps += int(bool(msg.get("held")))
        if self.view is not None:
            self.view.replayed_step(now, msg, result, d, o_map, origin, cfg.observation.res_m)
        if self.mode == "compare":
            diff = self._compare(msg, result, d, obs, rtg)
            if diff is None:
                r.identical += 1
            else:
                r.diffs.append(diff)

    def _compare(self, msg: dict, result: PlanResult, d: Any, obs: Any, rtg: float | None) -> StepDiff | None:
        rec_plan = msg["result"]["plan"]
        what: list[str] = []
        delta = _traj_delta(rec_plan, result.trajectory)
        if delta > self.atol:
            what.append("plan")
        if list(msg["result"]["reasons"]) != list(result.reasons):
            what.append("reasons")
        rd = msg["decision"]
        if bool(rd["new"]) != (d.new is not None) or bool(rd["gated"]) != bool(d.gated) or rd["reason"] != d.reason:
            what.append("decision")
        if _traj_delta(rd["flown"], d.flown) > self.atol:
            what.append("flown")
        rtg_rec = msg.get("rtg")
        if (rtg_rec is None) != (rtg is None) or (rtg is not None and abs(rtg - rtg_rec) > 1e-4):
            what.append("rtg")
        if not what:
            return None
        clear = map_clearance(obs)

        def clearance(plan: Trajectory | None) -> float | None:
            if plan is None:
                return None
            ts = np.linspace(plan.stamp_s, plan.end_s, 21)
            return float(np.min(clear(plan.sample(ts))))

        t0 = self.rec.messages["/planner/step"][0]["t"]
        return StepDiff(int(msg["step"]), float(msg["t"]) - t0, what, rtg_rec, rtg, delta,
                        clearance(Trajectory.from_json(rec_plan) if rec_plan else None), clearance(result.trajectory))


def _traj_delta(recorded: dict | None, replayed: Trajectory | None) -> float:
    """Largest |Δ| between two plans' coefficients, durations and stamps (inf: one has none; 0: neither)."""
    if recorded is None or replayed is None:
        return 0.0 if recorded is None and replayed is None else math.inf
    a = Trajectory.from_json(recorded)
    if len(a.segments) != len(replayed.segments):
        return math.inf
    worst = abs(a.stamp_s - replayed.stamp_s)
    for sa, sb in zip(a.segments, replayed.segments):
        worst = max(worst, abs(sa.duration_s - sb.duration_s),
                    float(np.max(np.abs(np.nan_to_num(sa.coeffs, nan=1e30) - np.nan_to_num(sb.coeffs, nan=1e30)))))
    return worst


def replay_file(path: str | Path, mode: str = "compare", model: str | None = None, onboard_yaml: str | None = None,
                planners_yaml: str | None = None, view: Any = None, rtg: float | None = None) -> ReplayResult:
    rec = read_recording(path, require=REQUIRED)
    return Replayer(rec, mode, model, onboard_yaml, planners_yaml, view, rtg=rtg).run()


def render_report(res: ReplayResult, command: str) -> str:
    """The summary table and, in compare mode, one row per differing step."""
    s = res.summary()
    lines = [f"# Replay of {Path(res.path).name}", "", f"`{command}`", "", "| | |", "|---|---|"]
    for k in ("mode", "steps", "frames_fused", "identical_steps", "differing_steps", "new_plans_flown",
              "gate_refusals", "fallback_steps", "held_steps", "rtg_values", "flight_s", "replay_wall_s",
              "speedup_x", "truncated", "end_reason"):
        if s[k] is not None:
            lines.append(f"| {k.replace('_', ' ')} | {s[k]} |")
    for n in res.notes:
        lines.append(f"| note | {n} |")
    if res.diffs:
        lines += ["", "## Steps that differ", "",
                  "| step | t (s) | what | RTG rec → replay | max Δcoeff | clearance rec → replay (m) |",
                  "|---:|---:|---|---|---:|---|"]
        for d in res.diffs[:200]:
            cl = f"{_f(d.clearance_recorded_m)} → {_f(d.clearance_replayed_m)}"
            lines.append(f"| {d.step} | {d.t_s:.2f} | {', '.join(d.what)} | {_f(d.rtg_recorded)} → "
                         f"{_f(d.rtg_replayed)} | {_f(d.coeff_delta)} | {cl} |")
        if len(res.diffs) > 200:
            lines.append(f"| … | | {len(res.diffs) - 200} more in replay.json | | | |")
    return "\n".join(lines) + "\n"


def _f(x: float | None) -> str:
    if x is None:
        return "—"
    return "inf" if math.isinf(x) else f"{x:.4g}"


def write_outputs(res: ReplayResult, out_dir: Path, command: str) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "replay.json").write_text(json.dumps({"command": command, "summary": res.summary(),
                                                     "diffs": [d.to_json() for d in res.diffs]}, indent=2) + "\n")
    (out_dir / "replay.md").write_text(render_report(res, command))
