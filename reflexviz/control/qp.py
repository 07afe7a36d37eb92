"""The joint-space QP of eq. 12, solved with OSQP on a sparsity pattern fixed at set-up.

minimise Σ_t w_t ‖v_t − J_t q̇‖² + λ‖q̇‖²  subject to the rows of each limit. The OSQP
object is built once and then only ``update``d and warm-started.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from reflexviz.control.limits import Rows
from reflexviz.control.tasks import VelocityTask

BIG = 1e20  # OSQP's infinity


@dataclass(frozen=True)
class QPResult:
    qdot: np.ndarray
    status: str
    solved: bool
    solve_time_s: float
    iterations: int


class JointVelocityQP:
    """OSQP set up once for ``n`` variables and the given row patterns (in order)."""

    def __init__(self, n: int, patterns: list[np.ndarray], eps: float = 1e-4, max_iter: int = 200):
        self.n = n
        pattern = np.vstack(patterns).astype(bool)
        self.m = pattern.shape[0]
        # Structural entries of A and of P's upper triangle, in CSC order, for Ax/Px updates.
        A = sp.csc_matrix(pattern.astype(float))
        A.sort_indices()
        self._a_rows, self._a_cols = A.indices, np.repeat(np.arange(n), np.diff(A.indptr))
        P = sp.csc_matrix(np.triu(np.ones((n, n))))
        P.sort_indices()
        self._p_rows, self._p_cols = P.indices, np.repeat(np.arange(n), np.diff(P.indptr))
        self._A, self._lower, self._upper = np.zeros((self.m, n)), np.zeros(self.m), np.zeros(self.m)
        self._blocks: list[np.ndarray | None] = [None] * len(patterns)
        self.solver = osqp.OSQP()
        self.solver.setup(
            P, np.zeros(n), A, -np.full(self.m, BIG), np.full(self.m, BIG),
            verbose=False, eps_abs=eps, eps_rel=eps, max_iter=max_iter, polishing=False,
            warm_starting=True, adaptive_rho=True,
        )

    def solve(self, tasks: list[VelocityTask], limits: list[Rows], damping: np.ndarray, vmax: np.ndarray) -> QPResult:
        """Solve; a result that is not "solved" is zero velocity, and every command is clipped to ±vmax.
        ``damping`` is λ per joint (n,)."""
        n = self.n
        for t in tasks:
            if t.jacobian.shape[1] != n:
                raise ValueError(f"task jacobian has {t.jacobian.shape[1]} columns, the robot has {n} joints")
        H = np.diag(np.broadcast_to(np.asarray(damping, dtype=float), (n,)))
        g = np.zeros(n)
        if tasks:
            J = np.concatenate([t.jacobian for t in tasks])
            v = np.concatenate([t.target for t in tasks])
            w = np.repeat([t.weight for t in tasks], [t.target.size for t in tasks])
            JtW = J.T * w
            H += JtW @ J
            g -= JtW @ v
        rows = sum(r.A.shape[0] for r in limits)
        if rows != self.m or any(r.A.shape[1] != n for r in limits):
            shape = (rows, limits[0].A.shape[1] if limits else 0)
            raise ValueError(f"limit rows have shape {shape}, the QP was set up for {(self.m, n)}")
        A, lower, upper = self._A, self._lower, self._upper
        k = 0
        for j, r in enumerate(limits):
            e = k + r.A.shape[0]
            if r.A is not self._blocks[j]:  # constant blocks (the identities) are copied once
                A[k:e] = r.A
                self._blocks[j] = r.A if r.constant else None
            lower[k:e], upper[k:e] = r.lower, r.upper
            k = e
        if not (np.isfinite(A).all() and np.isfinite(H).all() and np.isfinite(g).all()):
            raise ValueError("QP data contains NaN or infinite values")
        if np.isnan(lower).any() or np.isnan(upper).any():
            raise ValueError("QP bounds contain NaN")
        if (lower > upper).any():
            # OSQP refuses such bounds in ``update`` and would then solve the previous problem.
            return QPResult(np.zeros(n), "primal infeasible (lower bound above upper bound)", False, 0.0, 0)
        t0 = time.perf_counter()
        # A convex QP whose unconstrained minimiser is feasible has it as its solution:
        # exact, and far cheaper than OSQP, which is only called when some row binds.
        x = np.linalg.solve(H, -g)
        Ax = A @ x
        if (Ax >= lower).all() and (Ax <= upper).all() and (np.abs(x) <= vmax).all():
            return QPResult(x, "solved", True, time.perf_counter() - t0, 0)
        self.solver.update(
            q=g,
            l=np.maximum(lower, -BIG),
            u=np.minimum(upper, BIG),
            Px=H[self._p_rows, self._p_cols],
            Ax=A[self._a_rows, self._a_cols],
        )
        result = self.solver.solve(raise_error=False)
        elapsed = time.perf_counter() - t0
        status = str(result.info.status)
        solved = status == "solved" and result.x is not None and np.isfinite(result.x).all()
        qdot = np.minimum(np.maximum(result.x, -vmax), vmax) if solved else np.zeros(n)
        return QPResult(qdot, status, bool(solved), elapsed, int(result.info.iter))
