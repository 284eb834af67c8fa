"""The onboard DT planner: onnxruntime only (no torch), driven entirely by the model card.

Each 2 Hz step encodes the new map once, appends (RTG, map, target) to the K-step context (maps bit-packed, their
latents cached), runs the DT and turns the predicted a3..a5 into a quintic from the observation's reference
state. The RTG can change at any step (an RC knob, a QGC parameter, a mid-flight switch); values outside the
training range are clamped, with one warning per new out-of-range request. A non-finite output gives no plan,
so the fallback takes over.

The runtime is handed the safety gate's check (``check``) and asks it of every plan it considers: the DT's own plan
flies if it passes; where it is withheld the runtime tries its retries (``DTRuntimeConfig``). Every
result says which of them gave the plan (``PlanResult``).
"""

from __future__ import annotations

import logging
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from planner import quintic
from planner.dt.card import CardError, ModelCard, load_card
from planner.dt.guide import guided_target
from planner.dt.normalization import Normalization, symmetries, transform_actions, transform_maps, transform_xy
from planner.dt.runtime import DTRuntimeConfig
from planner.localgrid import LocalGrid
from planner.observation import Observation, target_velocity, with_struck
from planner.protocol import PlanResult
from planner.trajectory import Trajectory

log = logging.getLogger(__name__)

Check = Callable[[Trajectory, Observation], "str | None"]
"""Why a plan may not fly from an observation, or None: the safety gate's ``Gate.check``."""


def _session(path: Path, threads: int):  # -> onnxruntime.InferenceSession
    os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    # At 2 Hz a spinning thread pool burns a core for nothing (idle CPU 17 % with spinning, 2 % without).
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def normalization_from_card(card: ModelCard) -> Normalization:
    return Normalization(np.asarray(card["target_norm"]["mean"], float), np.asarray(card["target_norm"]["std"], float),
                         float(card["action_norm"]["length_m"]), np.asarray(card["action_norm"]["scale"], float),
                         float(card["action_norm"]["horizon_s"]), float(card["rtg_scale"]), float(card["rtg_norm"]))


def _passes(traj: Trajectory, obs: Observation) -> None:
    """The check of a runtime without a gate: every plan passes (the loop that flies it still gates it)."""
    return None


RETRIED = ("too_fast", "vertical", "unseen", "unsafe")
"""The gate's reasons the retries answer (a non-finite answer is not retried)."""


class DTPlanner:
    """Decision Transformer planner (implements :class:`planner.protocol.Planner`)."""

    name = "dt"

    def __init__(self, model_dir: Path | str, rtg: float | None = None, cfg: DTRuntimeConfig | None = None,
                 check: Check | None = None):
        self.cfg = cfg or DTRuntimeConfig()
        self.check = check or _passes
        self.card = load_card(model_dir)
        if self.card.data.get("context_actions", False):
            raise CardError(f"{self.card.root}: a past-action model; this runtime feeds the DT no past actions")
        self.knob = self.card.rtg_knob
        self.norm = normalization_from_card(self.card)
        self.k = int(self.card["context_len"])
        self.horizon_s = float(self.card["horizon_s"])
        self._enc = _session(self.card.path("encoder"), self.cfg.threads)
        self._dt = _session(self.card.path("dt"), self.cfg.threads)
        self._obs_shape = tuple(self.card["obs_shape"])
        self._mats = symmetries()
        # A model trained on level flight (every expert holds altitude) saw z ≡ 0 in its target vector and its
        # actions: both normalizers sit at their 1e-3 floor. Fed a 1 cm drift, it would see a value 10 sigma out
        # of its data, and its z output is no control at all, so drift would persist. Such a model plans the
        # horizontal; the vertical is an altitude hold to the goal's altitude (docs/decisions.md D23).
        floor = 1.01e-3
        self.planar = bool(np.all(self.norm.target_std[2::3] <= floor) and np.all(self.norm.action_scale[6:] <= floor))
        self._warned_for: float | None = None
        self.rtg = self.knob.default if rtg is None else self._clamp(float(rtg))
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
        self._ctx: deque[tuple[float, bytes, np.ndarray]] = deque(maxlen=self.k)
        """Per step: the normalized RTG, the bit-packed map and the raw target vector; the window is turned into
        the symmetry it is asked under (:meth:`_context`) when the DT is asked."""
        self._latents: dict[tuple[int, bytes], np.ndarray] = {}
        self._last_map: bytes | None = None

    def encode(self, o_map: np.ndarray) -> np.ndarray:
        """Latent of a map; a map seen before (hovering, a stale camera) reuses its latent."""
        if o_map.shape != self._obs_shape:
            raise ValueError(f"o_map has shape {o_map.shape}, the model expects {self._obs_shape}")
        key = np.packbits(o_map.astype(bool)).tobytes()
        self._last_map = key
        return self._latent(0, key, o_map)

    def forget_latents(self, o_map: np.ndarray | None = None, syms: range = range(8)) -> None:
        """Drop the cached latents of ``o_map`` (None: of every map) under the symmetries ``syms``: the next step
        encodes them again, as it would a new camera map (benchmarks time that)."""
        key = None if o_map is None else np.packbits(o_map.astype(bool)).tobytes()
        for cached in [c for c in self._latents if c[0] in syms and (key is None or c[1] == key)]:
            del self._latents[cached]

    def _latent(self, sym: int, key: bytes, grid: np.ndarray | None = None) -> np.ndarray:
        hit = self._latents.get((sym, key))
        if hit is None:
            if grid is None:
                n_cells = int(np.prod(self._obs_shape))
                grid = np.unpackbits(np.frombuffer(key, np.uint8), count=n_cells).reshape(self._obs_shape)
            x = grid.astype(np.float32)[None]
            if sym:
                x = transform_maps(x, self._mats[sym])
            if len(self._latents) >= 9 * self.k:  # every symmetry of a whole context, bounded
                self._latents.clear()
            hit = self._latents[(sym, key)] = self._enc.run(None, {"o_map": x})[0][0]
        return hit

    def plan(self, obs: Observation) -> PlanResult:
        t0 = time.perf_counter()
        o_map = obs.o_map  # the model's map; the plans are judged on the struck one
        if self.cfg.check_struck:
            obs = with_struck(obs)
        obs, guided = self._guided(obs)
        raw = np.array(obs.o_target, dtype=float)
        if self.planar:
            raw[2::3] = 0.0  # as in its data
        t1 = time.perf_counter()
        self.encode(o_map)
        timings = {"encoder": (time.perf_counter() - t1) * 1e3}
        self._ctx.append((float(self.norm.rtg_in(self.rtg)), self._last_map, raw))
        traj, reject = self._ask(obs)

        def result(plan: Trajectory | None, source: str = "plan", reasons: tuple[str, ...] = (),
                   withheld: Trajectory | None = None) -> PlanResult:
            timings["total"] = (time.perf_counter() - t0) * 1e3
            return PlanResult(plan, self.name, source, guided, reasons, withheld, timings)

        if traj is None:
            self._ctx.pop()  # a bad output must not become context for the next step
            return result(None, reasons=(reject,))
        if reject is None:
            return result(traj)
        reasons = [reject]
        if reject in RETRIED:
            if self.cfg.restart_withheld and len(self._ctx) > 1:
                traj, again = self._restart(obs, traj)
                if again is None:
                    return result(traj, "restart", tuple(reasons))
                reasons.append(again)
            if self.cfg.symmetric_retries:
                sym = self._symmetric_retry(obs)
                if sym is not None:
                    return result(sym, "symmetric", tuple(reasons))
        return result(None, reasons=tuple(reasons), withheld=traj)

    def _guided(self, obs: Observation) -> tuple[Observation, bool]:
        """The observation with its local target turned round what blocks the straight way
        (``guide_clearance_m``), and whether it was."""
        if self.cfg.guide_clearance_m <= 0:
            return obs, False
        target = guided_target(obs, self.cfg.guide_clearance_m)
        if target is None:
            return obs, False
        speed = float(np.linalg.norm(obs.target_vel_ned_m_s))
        guided = replace(obs, local_target_ned_m=target,
                         target_vel_ned_m_s=target_velocity(obs.pos_ned_m, target, speed))
        LocalGrid.carry_over(obs, guided)
        return guided, True

    def _trajectory(self, action: np.ndarray, obs: Observation) -> Trajectory:
        """The plan of a raw action (9,) a3..a5 from the observation's reference state."""
        tail = np.array(action, dtype=float).reshape(3, 3)
        head = quintic.head_from_state(obs.pos_ned_m, obs.vel_ned_m_s, obs.acc_ned_m_s2)
        if self.planar:  # back to the goal's altitude at rest by the end of the horizon
            level = np.array(obs.pos_ned_m, dtype=float)
            level[2] = obs.goal_ned_m[2]
            tail[2] = quintic.solve_boundary(head, level, np.zeros(3), np.zeros(3), self.horizon_s)[2]
        return Trajectory.single(obs.stamp_s, quintic.from_head_tail(head, tail), self.horizon_s, self.name)

    def _restart(self, obs: Observation, withheld: Trajectory) -> tuple[Trajectory, str | None]:
        """``restart_withheld``: the context cut to its newest step. Returns (the DT's plan now, why it may not
        fly or None); the first is the withheld plan again if the DT's answer was not finite."""
        newest = self._ctx[-1]
        self._ctx.clear()
        self._ctx.append(newest)
        traj, reject = self._ask(obs)
        return (withheld if traj is None else traj), reject

    def _ask(self, obs: Observation) -> tuple[Trajectory | None, str | None]:
        """The DT's answer to the context as it stands, checked: (its plan, why it may not fly or None), or
        (None, 'non_finite')."""
        traj = self._answer(obs, 0)
        return (None, "non_finite") if traj is None else (traj, self.check(traj, obs))

    def _answer(self, obs: Observation, sym: int) -> Trajectory | None:
        """The DT's plan for the context seen under symmetry ``sym``; None if its answer is not finite."""
        pred = self._predict(self._context(sym))
        return None if pred is None else self._trajectory(self._action_back(pred, sym), obs)

    def _context(self, sym: int) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """The DT's inputs (RTG, latent, normalized target) of each context step, seen under symmetry ``sym``."""
        m = self._mats[sym]
        turned = (lambda raw: transform_xy(raw[None], m[None])[0]) if sym else (lambda raw: raw)
        return [(r, self._latent(sym, key), self.norm.target_in(turned(raw))) for r, key, raw in self._ctx]

    def _action_back(self, pred: np.ndarray, sym: int) -> np.ndarray:
        """The raw action (9,) of a network answer given under symmetry ``sym``, turned back."""
        action = self.norm.action_out(pred)
        return transform_actions(action[None], self._mats[sym].T[None])[0] if sym else action

    def _symmetric_retry(self, obs: Observation) -> Trajectory | None:
        """The DT asked under each other plane symmetry (``symmetric_retries``): the passing plan that ends
        nearest the local target, or None."""
        best, best_d = None, np.inf
        for i in range(1, len(self._mats)):
            traj = self._answer(obs, i)
            if traj is None or self.check(traj, obs) is not None:
                continue
            if (d := self._to_target(traj, obs)) < best_d:
                best, best_d = traj, d
        return best

    @staticmethod
    def _to_target(traj: Trajectory, obs: Observation) -> float:
        """How far from the local target the plan ends."""
        return float(np.linalg.norm(traj.sample(np.array([obs.stamp_s + traj.duration_s]))[0]
                                    - obs.local_target_ned_m))

    def _predict(self, ctx: list[tuple[float, np.ndarray, np.ndarray]]) -> np.ndarray | None:
        """The DT's network action (9,) for the newest step of ``ctx`` (:meth:`_context`), or None if it is not
        finite."""
        k, n = self.k, len(ctx)
        rtg = np.zeros((1, k, 1), np.float32)
        lat = np.zeros((1, k, len(ctx[0][1])), np.float32)
        tgt = np.zeros((1, k, 12), np.float32)
        act = np.zeros((1, k, 9), np.float32)  # the model is fed no past actions
        mask = np.zeros((1, k), np.float32)
        for i, (r, z, t) in enumerate(ctx):
            j = k - n + i  # left padding: the newest step is always last
            rtg[0, j, 0], lat[0, j], tgt[0, j], mask[0, j] = r, z, t, 1.0
        out = self._dt.run(None, {"rtg": rtg, "latent": lat, "target": tgt, "action": act, "mask": mask})
        pred = out[0][0, -1]
        return pred if np.all(np.isfinite(pred)) else None
