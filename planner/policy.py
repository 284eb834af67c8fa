"""The onboard DT planner: onnxruntime only (no torch), driven entirely by the model card.

Each 2 Hz step encodes the new map once (the context keeps latents, never maps), appends (RTG, latent, target)
to the K-step context, runs the DT and turns the predicted a3..a5 into a quintic from the observation's reference
state. The RTG can change at any step (an RC knob, a QGC parameter, a mid-flight switch); values outside the
training range are clamped, with one warning per new out-of-range request. A non-finite output gives no plan,
so the fallback takes over.
"""

from __future__ import annotations

import logging
import os
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner import quintic
from planner.card import ModelCard, load_card
from planner.fallback import FallbackConfig, then_stop
from planner.localgrid import LocalGrid
from planner.observation import Observation
from planner.train_data import Normalization, symmetries, transform_actions, transform_maps, transform_xy
from planner.trajectory import Trajectory

log = logging.getLogger(__name__)


def _session(path: Path, threads: int):  # -> onnxruntime.InferenceSession
    os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    # At 2 Hz a spinning thread pool burns a core for nothing (17 % → 2 % idle CPU measured).
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def normalization_from_card(card: ModelCard) -> Normalization:
    return Normalization(np.asarray(card["target_norm"]["mean"], float), np.asarray(card["target_norm"]["std"], float),
                         float(card["action_norm"]["length_m"]), np.asarray(card["action_norm"]["scale"], float),
                         float(card["action_norm"]["horizon_s"]), float(card["rtg_scale"]), float(card["rtg_norm"]))


@dataclass(frozen=True)
class DTRuntimeConfig:
    threads: int = field(default=1, metadata={"min": 1})
    check_s: float = field(default=1.5, metadata={"min": 0.0, "max": 10.0})
    """How much of each plan is checked against the local map before it is returned, followed by the stop the
    fallback would fly from there: after withheld replans the fallback keeps a plan while 1 s of it is left
    (1.5 s of a 2 s plan at 2 Hz), then brakes. Checking the plan alone let a plan that was clear for 1.5 s
    end in a collision during that stop (measured on a dev world)."""
    stop_decel_m_s2: float = field(default=1.5, metadata={"min": 0.1})
    """Mean deceleration of that stop: the fallback's (``planner.fallback.FallbackConfig.decel_m_s2``)."""
    min_clearance_m: float = field(default=0.3, metadata={"min": 0.0})
    """A plan that comes closer than this to a known obstacle within ``check_s`` is not returned (the fallback
    flies instead); 0 turns the check off. When the reference is already closer (a late-seen obstacle, a
    re-anchor), a plan is returned only if it gets out: never more than ``dip_m`` closer than where it starts,
    and no closer at all from ``recover_s`` on. A looser rule (never ``dip_m`` closer) let a model that kept
    pressing towards a pillar ratchet in by ``dip_m`` per replan until it collided (measured on dev worlds)."""
    max_speed_m_s: float = field(default=1.2, metadata={"min": 0.1})
    """A plan faster than this within ``check_s`` is not returned: the experts fly 0.8 m/s, and a model driven
    outside its data ran away at 2–3 m/s (measured on dev worlds)."""
    max_vertical_m: float = field(default=0.4, metadata={"min": 0.05})
    """A plan that leaves the band of ± this about the goal's altitude within ``check_s`` is not
    returned (one already outside may only come back): the map window is 1 m tall (10 cells) about the vehicle,
    so beyond ±0.5 m nothing is known, and the clearance check is horizontal. Without it, out-of-data plans sank
    replan by replan into the ground (dev worlds, with and without symmetric retries)."""
    dip_m: float = field(default=0.02, metadata={"min": 0.0, "max": 0.2})
    recover_s: float = field(default=0.5, metadata={"min": 0.0})
    """The next replan (2 Hz): where each accepted plan hands over, the clearance may not have shrunk."""
    view_half_angle_deg: float = field(default=70.0, metadata={"min": 0.0, "max": 180.0})
    """A plan may only go where the forward camera has looked: each checked point more than ``view_free_m``
    from the start must lie within ± this of the heading, widened by ``yaw_rate_deg_s`` for each second until
    it is reached (the vehicle turns towards its plan meanwhile). 0 turns it off; it needs the observation's
    heading. On the camera's map what it has not seen is free (docs/decisions.md D26)."""
    yaw_rate_deg_s: float = field(default=45.0, metadata={"min": 0.0})
    """How fast the heading follows the plan (PX4's MPC_YAWRAUTO_MAX default, as simulated)."""
    view_delay_s: float = field(default=0.5, metadata={"min": 0.0, "max": 5.0})
    """What the camera turns to shows on the map this much later (three frames at 6 fps make a cell occupied),
    so the view widens with the yaw rate only after it. Without it, a vehicle curling round a pillar at 45°/s
    flew into the pillar's unmapped back (dev world, docs/decisions.md D30)."""
    view_free_m: float = field(default=0.15, metadata={"min": 0.0})
    """Points this close to the plan's start are not held to the view (the vehicle's own cell and its edge)."""
    restart_withheld: bool = True
    """When the plan is withheld, the context restarts from the newest step and the DT is asked again at once
    (the symmetric retries, if needed, then see that one-step context). Stopped in front of an obstacle, the
    context fills with one repeated state, a history no expert flight holds, and the DT's answer repeats with
    it; a vehicle at rest with a one-step context is how every training flight began (docs/decisions.md D25)."""
    repair_iters: int = field(default=4, metadata={"min": 0, "max": 20})
    """When the DT's plan, its restart and the symmetric retries are all withheld, the DT's (restarted) plan is
    pushed out of the clearance floor, up to this many rounds, and flown if it then passes the whole check; 0 =
    off. Without it, a vehicle stopped beside a pillar that the DT kept pressing towards stayed there until the
    time limit (docs/decisions.md D30)."""
    repair_margin_m: float = field(default=0.05, metadata={"min": 0.0, "max": 0.5})
    """How far past ``min_clearance_m`` a repair pushes the plan's samples."""
    mode_min_prob: float = field(default=0.05, metadata={"min": 0.0, "max": 1.0})
    """With a several-mode model (D32), the modes are tried most likely first wherever a plan is asked for (the
    plan, the restart, each symmetric copy), and the first that passes the check flies; modes the DT gives less
    than this probability are not tried. A one-mode model has nothing to try."""
    symmetric_retries: bool = True
    """When the DT's plan fails the check, ask the same DT again with the whole context seen under each of the
    other 7 plane symmetries (rotations and reflections the model was trained under, D18) and turn each answer
    back; of those that pass the check, fly the one ending nearest the local target. The learned model is not
    exactly symmetric, so the copies differ, and where "straight on" is withheld one of them may go round
    (docs/decisions.md D23). Only rejected steps pay for it (up to 7 more encoder and DT runs)."""


class DTPlanner:
    """Decision Transformer planner (implements :class:`planner.protocol.Planner`)."""

    name = "dt"

    def __init__(self, model_dir: Path | str, rtg: float | None = None, cfg: DTRuntimeConfig | None = None):
        self.cfg = cfg or DTRuntimeConfig()
        threads = self.cfg.threads
        self.card = load_card(model_dir)
        self.norm = normalization_from_card(self.card)
        self.k = int(self.card["context_len"])
        self.horizon_s = float(self.card["horizon_s"])
        self._enc = _session(self.card.path("encoder"), threads)
        self._dt = _session(self.card.path("dt"), threads)
        self._obs_shape = tuple(self.card["obs_shape"])
        # A model trained on level flight (every expert holds altitude) saw z ≡ 0 in its target vector and its
        # actions: both normalizers sit at their 1e-3 floor. Fed a 1 cm drift, it would see a value 10 sigma out
        # of its data, and its z output is no control at all, so drift would persist. Such a model plans the
        # horizontal; the vertical is an altitude hold to the goal's altitude (docs/decisions.md D23).
        floor = 1.01e-3
        self.planar = bool(np.all(self.norm.target_std[2::3] <= floor) and np.all(self.norm.action_scale[6:] <= floor))
        # Cards before the option existed fed past actions.
        self._context_actions = bool(self.card.data.get("context_actions", True))
        self._warned_for: float | None = None
        self.last_reject: str | None = None
        """Why the last plan() returned None: 'non_finite', 'too_fast', 'vertical', 'unseen' or 'unsafe'."""
        self.rtg = self.card["rtg_default"] if rtg is None else self._clamp(float(rtg))
        self.reset(np.zeros(3))

    # -- RTG ---------------------------------------------------------------------------------------------------
    def _clamp(self, rtg: float) -> float:
        lo, hi = self.card.rtg_range
        if not np.isfinite(rtg):
            raise ValueError(f"RTG must be a finite number, got {rtg}")
        clamped = float(np.clip(rtg, lo, hi))
        if clamped != rtg and self._warned_for != rtg:
            log.warning("RTG %.3g is outside the model's training range [%.3g, %.3g]; using %.3g", rtg, lo, hi,
                        clamped)
            self._warned_for = rtg
        return clamped

    def set_rtg(self, rtg: float) -> float:
        """Ask for a new RTG from the next plan on; returns the value actually used (clamped to the range)."""
        self.rtg = self._clamp(float(rtg))
        return self.rtg

    # -- Planner protocol --------------------------------------------------------------------------------------
    def reset(self, goal_ned_m: np.ndarray) -> None:
        self._ctx: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray, bytes, np.ndarray]] = deque(maxlen=self.k)
        """Per step: the DT inputs (RTG, latent, normalized target, action), then the bit-packed map and the raw
        target vector, from which the symmetric retries build their copies."""
        self._sym_latents: dict[tuple[int, bytes], np.ndarray] = {}
        self._last_map: bytes | None = None
        self._last_latent: np.ndarray | None = None
        self._checked_for: tuple[Trajectory, tuple[np.ndarray, np.ndarray]] | None = None
        self.last_symmetry = 0
        """Which plane symmetry gave the last plan (0: the DT as it is; see ``symmetric_retries``)."""
        self.last_restart = False
        """Whether the last step restarted the context (``restart_withheld``)."""
        self.last_repaired = False
        """Whether the last plan was the DT's pushed out of the clearance floor (``repair_iters``)."""
        self.last_mode = 0
        """Which of the DT's modes, by rank (0: its most likely), gave the last plan (``mode_min_prob``)."""

    def encode(self, o_map: np.ndarray) -> np.ndarray:
        """Latent of a map; an unchanged map (hovering, a stale camera) reuses the last latent."""
        if o_map.shape != self._obs_shape:
            raise ValueError(f"o_map has shape {o_map.shape}, the model expects {self._obs_shape}")
        key = np.packbits(o_map.astype(bool)).tobytes()
        if key != self._last_map:
            x = o_map.astype(np.float32)[None]
            self._last_latent = self._enc.run(None, {"o_map": x})[0][0]
            self._last_map = key
        return self._last_latent

    def plan(self, obs: Observation) -> Trajectory | None:
        latent = self.encode(obs.o_map)
        raw = np.array(obs.o_target, dtype=float)
        if self.planar:
            raw[2::3] = 0.0  # as in its data
        target = self.norm.target_in(raw)
        rtg_in = float(self.norm.rtg_in(self.rtg))
        self._ctx.append((rtg_in, latent, target, np.zeros(9, np.float32), self._last_map, raw))
        self.last_mode = 0
        traj, self.last_reject = self._ask(obs)
        if traj is None:
            self._ctx.pop()  # a bad output must not become context for the next step
            return None
        self.last_symmetry, self.last_restart, self.last_repaired = 0, False, False
        if self.last_reject in ("too_fast", "vertical", "unseen", "unsafe"):
            retry = None
            if self.cfg.restart_withheld and len(self._ctx) > 1:
                traj, retry = self._restart(obs, traj)
            if retry is None and self.cfg.symmetric_retries:
                retry = self._symmetric_retry(obs)
            if retry is None and self.cfg.repair_iters > 0:
                retry = self._repair(traj, obs)
            if retry is not None:
                self.last_reject = None
                return retry
        return None if self.last_reject else traj

    def _trajectory(self, action: np.ndarray, obs: Observation) -> Trajectory:
        """The plan of a raw action (9,) a3..a5 from the observation's reference state."""
        tail = np.array(action, dtype=float).reshape(3, 3)
        head = quintic.head_from_state(obs.pos_ned_m, obs.vel_ned_m_s, obs.acc_ned_m_s2)
        if self.planar:  # back to the goal's altitude at rest by the end of the horizon
            level = np.array(obs.pos_ned_m, dtype=float)
            level[2] = obs.goal_ned_m[2]
            tail[2] = quintic.solve_boundary(head, level, np.zeros(3), np.zeros(3), self.horizon_s)[2]
        return Trajectory.single(obs.stamp_s, quintic.from_head_tail(head, tail), self.horizon_s, self.name)

    def _check(self, traj: Trajectory, obs: Observation) -> str | None:
        """Why the plan may not fly ('non_finite', 'too_fast', 'vertical', 'unseen', 'unsafe'), or None."""
        if not traj.is_finite():
            return "non_finite"
        span = obs.stamp_s + np.linspace(0.0, min(self.cfg.check_s, traj.duration_s), 16)
        if np.linalg.norm(traj.sample(span, 1), axis=1).max() > self.cfg.max_speed_m_s:
            return "too_fast"
        dev = np.abs(traj.sample(span)[:, 2] - obs.goal_ned_m[2])
        if dev.max() > max(self.cfg.max_vertical_m, dev[0] + 1e-6):
            return "vertical"
        if self.cfg.view_half_angle_deg > 0 and obs.yaw_rad is not None and not self._seen(traj, obs):
            return "unseen"
        if self.cfg.min_clearance_m > 0 and not self._clear(traj, obs):
            return "unsafe"
        return None

    def _restart(self, obs: Observation, withheld: Trajectory) -> tuple[Trajectory, Trajectory | None]:
        """``restart_withheld``: the context cut to its newest step. Returns (the DT's plan now, the same plan if
        it may fly, else None); the first is the withheld plan again if the DT's answer was not finite."""
        newest = self._ctx[-1]
        self._ctx.clear()
        self._ctx.append(newest)
        self.last_restart = True
        traj, reject = self._ask(obs)
        if traj is None:
            return withheld, None
        return traj, traj if reject is None else None

    def _repair(self, traj: Trajectory, obs: Observation) -> Trajectory | None:
        """``repair_iters``: the DT's withheld plan pushed out of the clearance floor, or None if that fails.

        Each round moves every sample of the plan that lies within ``min_clearance_m`` + ``repair_margin_m`` of a
        known obstacle outward along the map's clearance gradient by the shortfall, then refits a3..a5 to the
        samples from the same reference state. The DT's intent (where it heads, how fast) is kept where the way is
        clear; near an obstacle the plan slides along its side (docs/decisions.md D30)."""
        if self.cfg.min_clearance_m <= 0:
            return None
        grid = LocalGrid.from_observation(obs)
        tau = np.linspace(0.0, traj.duration_s, 11)[1:]
        head = quintic.head_from_state(obs.pos_ned_m, obs.vel_ned_m_s, obs.acc_ned_m_s2)
        want = self.cfg.min_clearance_m + self.cfg.repair_margin_m
        for _ in range(self.cfg.repair_iters):
            pts = traj.sample(traj.stamp_s + tau)
            d, g = grid.distance_gradient(pts[:, :2])
            norm = np.linalg.norm(g, axis=1)
            low = (d < want) & (norm > 1e-6)
            if not low.any():
                break
            pts[low, :2] += ((want - d[low]) / norm[low])[:, None] * g[low]
            traj = self._trajectory(quintic.fit_tail(head, tau, pts).ravel(), obs)
            if self._check(traj, obs) is None:
                self.last_repaired = True
                return traj
        return None

    def _ask(self, obs: Observation) -> tuple[Trajectory | None, str | None]:
        """The DT's answer to the context as it stands, checked: (plan, None) if it may fly, (plan, why not),
        or (None, 'non_finite'). Cards that feed past actions keep the answer in the newest context step."""
        modes = self._predict()
        if modes is None:
            return None, "non_finite"
        if self._context_actions:
            r, z, t, _, key, raw = self._ctx[-1]
            self._ctx[-1] = (r, z, t, modes[0].astype(np.float32), key, raw)
        first = None
        for rank, pred in enumerate(modes):
            traj = self._trajectory(self.norm.action_out(pred), obs)
            reject = self._check(traj, obs)
            if reject is None:
                self.last_mode = rank
                return traj, None
            first = first or (traj, reject)
        return first

    def _symmetric_retry(self, obs: Observation) -> Trajectory | None:
        """The DT asked under each other plane symmetry (``symmetric_retries``): the passing plan that ends
        nearest the local target, or None."""
        best, best_d = None, np.inf
        mats = symmetries()
        n_cells = int(np.prod(self._obs_shape))
        for i in range(1, len(mats)):
            m = mats[i]
            ctx = []
            for r, _z, _t, a, key, raw in self._ctx:
                if self._context_actions:  # past actions (older cards) turn with everything else
                    a = self.norm.action_in(transform_actions(self.norm.action_out(a)[None], m[None])[0])
                if (i, key) not in self._sym_latents:
                    grid = np.unpackbits(np.frombuffer(key, np.uint8), count=n_cells).reshape(self._obs_shape)
                    x = transform_maps(grid[None].astype(np.float32), m)
                    if len(self._sym_latents) >= 8 * self.k:
                        self._sym_latents.clear()
                    self._sym_latents[(i, key)] = self._enc.run(None, {"o_map": x})[0][0]
                ctx.append((r, self._sym_latents[(i, key)], self.norm.target_in(transform_xy(raw[None], m[None])[0]),
                            a))
            modes = self._predict(ctx)
            for pred in () if modes is None else modes:
                traj = self._trajectory(transform_actions(self.norm.action_out(pred)[None], m.T[None])[0], obs)
                if self._check(traj, obs) is None:
                    d = float(np.linalg.norm(traj.sample(np.array([obs.stamp_s + traj.duration_s]))[0]
                                             - obs.local_target_ned_m))
                    if d < best_d:
                        best, best_d, self.last_symmetry = traj, d, i
                    break  # this copy's most likely passing mode
        return best

    def _checked(self, traj: Trajectory, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """(times after the plan's start (n,), points (n, 3)): the plan's first ``check_s`` and the fallback's
        stop after them; the view and the clearance checks of one plan share them."""
        if self._checked_for is not None and self._checked_for[0] is traj:
            return self._checked_for[1]
        checked = then_stop(traj, obs.stamp_s, self.cfg.check_s, FallbackConfig(decel_m_s2=self.cfg.stop_decel_m_s2),
                            16, 8)
        self._checked_for = (traj, checked)
        return checked

    def _seen(self, traj: Trajectory, obs: Observation) -> bool:
        """Whether the checked points lie where the camera looks, or can look by then (``view_half_angle_deg``)."""
        dt, pts = self._checked(traj, obs)
        rel = pts[:, :2] - pts[0, :2]
        far = np.hypot(rel[:, 0], rel[:, 1]) > self.cfg.view_free_m
        if not far.any():
            return True
        bearing = np.arctan2(rel[far, 1], rel[far, 0])
        off = np.abs((bearing - obs.yaw_rad + np.pi) % (2 * np.pi) - np.pi)
        turned = self.cfg.yaw_rate_deg_s * np.maximum(dt[far] - self.cfg.view_delay_s, 0.0)
        allowed = np.radians(self.cfg.view_half_angle_deg + turned)
        return bool(np.all(off <= allowed))

    def _clear(self, traj: Trajectory, obs: Observation) -> bool:
        """Whether the plan's first ``check_s`` and the stop after them keep clear on the local map."""
        dt, pts = self._checked(traj, obs)
        d = LocalGrid.from_observation(obs).distance(pts[:, :2])
        if d[0] <= 0.0:  # the map puts the vehicle inside an obstacle: no plan from here is known to be safe
            return False
        if d.min() >= self.cfg.min_clearance_m:
            return True
        late = dt >= self.cfg.recover_s - 1e-9
        return bool(d.min() >= d[0] - self.cfg.dip_m and np.all(d[late] >= d[0] - 1e-6))

    def _predict(self, ctx: list | None = None) -> np.ndarray | None:
        """The DT's raw network actions for the newest step, (M, 9) most likely first (M = 1 for a one-mode
        model; modes under ``mode_min_prob`` left out), or None if any is not finite."""
        ctx = list(self._ctx) if ctx is None else ctx
        k, n = self.k, len(ctx)
        rtg = np.zeros((1, k, 1), np.float32)
        lat = np.zeros((1, k, len(ctx[0][1])), np.float32)
        tgt = np.zeros((1, k, 12), np.float32)
        act = np.zeros((1, k, 9), np.float32)
        mask = np.zeros((1, k), np.float32)
        for i, (r, z, t, a, *_) in enumerate(ctx):
            j = k - n + i  # left padding: the newest step is always last
            rtg[0, j, 0], lat[0, j], tgt[0, j], act[0, j], mask[0, j] = r, z, t, a, 1.0
        out = self._dt.run(None, {"rtg": rtg, "latent": lat, "target": tgt, "action": act, "mask": mask})
        modes = out[0][0, -1].reshape(-1, out[0].shape[-1])
        if len(out) > 1:  # several modes: order by the DT's logits
            logits = out[1][0, -1].astype(np.float64)
            if not np.all(np.isfinite(logits)):
                return None
            p = np.exp(logits - logits.max())
            p /= p.sum()
            order = np.argsort(-p, kind="stable")
            modes = modes[order[(p[order] >= self.cfg.mode_min_prob) | (np.arange(len(p)) == 0)]]
        return modes if np.all(np.isfinite(modes)) else None
