"""Uniform cubic B-splines for the gradient-based experts (EGO-Planner and ViGO style).

A spline is its control points ``ctrl`` (n, d) and the knot interval ``ts`` (s). Segment k (k = 0..n-4) is
driven by ctrl[k:k+4] and runs for t in [k ts, (k+1) ts]; with u = t / ts - k in [0, 1]

    p(u) = [1, u, u², u³] · M · ctrl[k:k+4],   M = 1/6 [[1, 4, 1, 0], [-3, 0, 3, 0], [3, -6, 3, 0], [-1, 3, -3, 1]].

The start state is fixed by the first three control points (:func:`start_points` solves for them), and each
segment is exactly a cubic in time, so a spline converts to the stack's quintic :class:`Trajectory` without loss
(a4 = a5 = 0). The cost terms both experts share (jerk smoothness, per-axis feasibility) live here too, with
their analytic gradients, and :func:`optimize` runs scipy's L-BFGS-B over the free control points.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from planner.trajectory import Segment, Trajectory

_M = np.array([[1.0, 4.0, 1.0, 0.0], [-3.0, 0.0, 3.0, 0.0], [3.0, -6.0, 3.0, 0.0], [-1.0, 3.0, -3.0, 1.0]]) / 6.0
"""Rows: the coefficients of u⁰..u³ as weights on the segment's four control points."""

CostFn = Callable[[np.ndarray], tuple[float, np.ndarray]]


# -- geometry -----------------------------------------------------------------------------------------------------
def start_points(pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, ts: float) -> np.ndarray:
    """The three control points (3, d) whose spline starts at position ``pos``, velocity ``vel`` and acceleration
    ``acc``: p = (Q0 + 4Q1 + Q2)/6, v = (Q2 − Q0)/(2ts), a = (Q0 − 2Q1 + Q2)/ts²."""
    p, v, a = (np.asarray(x, dtype=float) for x in (pos, vel, acc))
    q1 = p - a * ts**2 / 6.0
    return np.stack([q1 - v * ts + a * ts**2 / 2.0, q1, q1 + v * ts + a * ts**2 / 2.0])


def start_state(ctrl: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration at t = 0."""
    q0, q1, q2 = ctrl[0], ctrl[1], ctrl[2]
    return (q0 + 4.0 * q1 + q2) / 6.0, (q2 - q0) / (2.0 * ts), (q0 - 2.0 * q1 + q2) / ts**2


def duration(n_ctrl: int, ts: float) -> float:
    """Length (s) of a spline of ``n_ctrl`` control points."""
    return (n_ctrl - 3) * ts


def basis_matrix(n_ctrl: int, ts: float, t: np.ndarray, deriv: int = 0) -> np.ndarray:
    """(m, n_ctrl) matrix B with B @ ctrl = derivative ``deriv`` at times ``t`` (clipped to the spline)."""
    t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, duration(n_ctrl, ts))
    k = np.minimum(np.floor(t / ts).astype(int), n_ctrl - 4)
    u = t / ts - k
    powers = np.zeros((len(t), 4))
    for j in range(deriv, 4):
        falling = np.prod(np.arange(j - deriv + 1, j + 1)) if deriv else 1.0  # j!/(j-deriv)!
        powers[:, j] = falling * u ** (j - deriv)
    w = powers @ _M / ts**deriv
    b = np.zeros((len(t), n_ctrl))
    b[np.arange(len(t))[:, None], k[:, None] + np.arange(4)[None, :]] = w
    return b


def evaluate(ctrl: np.ndarray, ts: float, t: np.ndarray | float, deriv: int = 0) -> np.ndarray:
    """Derivative ``deriv`` (0 position .. 3 jerk) at times ``t``: (m, d)."""
    return basis_matrix(len(ctrl), ts, t, deriv) @ ctrl


def segment_coeffs(ctrl: np.ndarray, ts: float) -> np.ndarray:
    """Each segment as a cubic in seconds from its start: (n-3, d, 4), columns a0..a3."""
    windows = sliding_window_view(np.asarray(ctrl, dtype=float), 4, axis=0)  # (n-3, d, 4)
    in_u = np.einsum("ij,kdj->kdi", _M, windows)  # coefficients of u^i
    return in_u / ts ** np.arange(4)


def to_trajectory(ctrl: np.ndarray, ts: float, stamp_s: float, planner: str,
                  duration_s: float | None = None) -> Trajectory:
    """The spline (n, 3) as a chain of quintic segments, cut at ``duration_s`` (default: its whole length)."""
    coeffs = segment_coeffs(ctrl, ts)
    total = duration(len(ctrl), ts) if duration_s is None else min(duration_s, duration(len(ctrl), ts))
    segments = []
    for k, c in enumerate(coeffs):
        left = total - k * ts
        if left <= 1e-9:
            break
        segments.append(Segment(np.concatenate([c, np.zeros((c.shape[0], 2))], axis=1), min(ts, left)))
    return Trajectory(float(stamp_s), tuple(segments), planner)


# -- shared cost terms --------------------------------------------------------------------------------------------
def difference_matrix(n: int, order: int) -> np.ndarray:
    """(n - order, n) matrix of ``order``-th forward differences of n points."""
    return np.diff(np.eye(n), order, axis=0)


class SmoothFeasibleCost:
    """Both experts' shared terms over n control points, as one stacked linear map (a few small matrix products
    per evaluation instead of dozens of array operations, which dominate at this size):

    - smoothness: EGO-Planner's Σ‖Q_{i+3} − 3Q_{i+2} + 3Q_{i+1} − Q_i‖² (jerk);
    - feasibility: squared excess of the velocity control points (Q_{i+1} − Q_i)/ts over ``v_max`` and of the
      acceleration control points over ``a_max``, per axis; as in EGO-Planner the velocity part is multiplied
      by 1/ts² so that both parts have similar magnitudes."""

    def __init__(self, n: int, ts: float, w_smooth: float, w_feas: float, v_max: float, a_max: float):
        self.ts, self.w_smooth, self.w_feas, self.v_max, self.a_max = ts, w_smooth, w_feas, v_max, a_max
        self.n3, self.n1 = n - 3, n - 1
        self.op = np.vstack([difference_matrix(n, 3), difference_matrix(n, 1) / ts, difference_matrix(n, 2) / ts**2])

    def __call__(self, ctrl: np.ndarray) -> tuple[float, np.ndarray]:
        z = self.op @ ctrl
        jerk, vel, acc = z[:self.n3], z[self.n3:self.n3 + self.n1], z[self.n3 + self.n1:]
        ev = vel - np.minimum(np.maximum(vel, -self.v_max), self.v_max)
        ea = acc - np.minimum(np.maximum(acc, -self.a_max), self.a_max)
        wv = self.w_feas / self.ts**2
        f = self.w_smooth * np.vdot(jerk, jerk) + wv * np.vdot(ev, ev) + self.w_feas * np.vdot(ea, ea)
        dz = np.concatenate([2.0 * self.w_smooth * jerk, 2.0 * wv * ev, 2.0 * self.w_feas * ea])
        return float(f), self.op.T @ dz

    def hessian(self, ctrl: np.ndarray, lo: int, hi: int) -> np.ndarray:
        """Gauss-Newton curvature (k·d, k·d) over ctrl[lo:hi] (flattened point-major) at ``ctrl``: the jerk
        term, and each feasibility row that is active there."""
        d = ctrl.shape[1]
        z = self.op @ ctrl
        active = np.abs(z) > np.concatenate([np.full(self.n3, np.inf), np.full(self.n1, self.v_max),
                                             np.full(len(z) - self.n3 - self.n1, self.a_max)])[:, None]
        w = np.concatenate([np.full(self.n3, self.w_smooth), np.full(self.n1, self.w_feas / self.ts**2),
                            np.full(len(z) - self.n3 - self.n1, self.w_feas)])
        op = self.op[:, lo:hi]
        jerk = op[:self.n3]
        h = np.kron(2.0 * self.w_smooth * jerk.T @ jerk, np.eye(d))
        for a in range(d):
            rows = active[:, a]
            h[a::d, a::d] += 2.0 * (op[rows].T * w[rows]) @ op[rows]
        return h


def point_hessian(sel: np.ndarray, direction: np.ndarray, curvature: np.ndarray) -> np.ndarray:
    """Curvature (k·d, k·d) of per-point terms f(S_m Q · v_m): Σ f''_m (s_m s_mᵀ) ⊗ (v_m v_mᵀ); ``sel`` holds the
    rows s_m restricted to the free points."""
    k, d = sel.shape[1], direction.shape[1]
    h = np.zeros((k * d, k * d))
    for s_m, v, c in zip(sel, direction, curvature):
        if c > 0.0:
            h += c * np.kron(np.outer(s_m, s_m), np.outer(v, v))
    return h


def barrier(c: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """EGO-Planner's penalty j(c) and j'(c): 0 for c ≤ 0, c³ up to s, 3s c² − 3s² c + s³ beyond (C², and
    quadratic so that a deep violation does not explode); written as c₊³ − (c − s)₊³."""
    cp, cs = np.maximum(c, 0.0), np.maximum(c - s, 0.0)
    return cp**3 - cs**3, 3.0 * (cp * cp - cs * cs)


def barrier_curvature(c: np.ndarray, s: float) -> np.ndarray:
    """j''(c) of :func:`barrier`."""
    return 6.0 * (np.maximum(c, 0.0) - np.maximum(c - s, 0.0))


def selector(idx: np.ndarray, n: int) -> np.ndarray:
    """(m, n) matrix picking control points ``idx`` (rows of the identity): S @ ctrl = ctrl[idx]."""
    return np.eye(n)[np.asarray(idx, dtype=int)]


def optimize(ctrl: np.ndarray, lo: int, hi: int, cost: CostFn, max_iter: int,
             hessian: np.ndarray | None = None) -> np.ndarray:
    """Minimize ``cost`` (full control points → value, full gradient) over ctrl[lo:hi] with L-BFGS-B (memory 16,
    as EGO-Planner); the other points stay fixed. Returns the new control points.

    ``hessian`` (k·d, k·d; free points flattened point-major), an SPD approximation of the cost's curvature at
    the start, preconditions the search: it runs over y with ctrl[lo:hi] = start + R⁻¹ y, H = RᵀR, so that the
    problem looks round to L-BFGS. The jerk term alone has a condition number in the thousands, the active
    feasibility rows are stiffer still, and plain L-BFGS then needs hundreds of iterations."""
    work = np.array(ctrl, dtype=float)
    start = work[lo:hi].ravel().copy()
    shape = work[lo:hi].shape
    r_inv = np.eye(len(start)) if hessian is None else np.linalg.inv(np.linalg.cholesky(hessian).T)

    def fun(y: np.ndarray) -> tuple[float, np.ndarray]:
        work[lo:hi] = (start + r_inv @ y).reshape(shape)
        f, g = cost(work)
        return f, r_inv.T @ g[lo:hi].ravel()

    from scipy.optimize import minimize  # here: scipy.optimize costs the onboard start ~0.2 s, only EGO/ViGO use it

    res = minimize(fun, np.zeros(len(start)), jac=True, method="L-BFGS-B",
                   options={"maxiter": max_iter, "maxcor": 16, "gtol": 1e-2, "ftol": 1e-5})
    work[lo:hi] = (start + r_inv @ res.x).reshape(shape)
    return work
