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
from scipy.linalg import lapack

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
    unclipped: np.ndarray
    """The solver's q̇ before the ±vmax clip (zero when not solved)."""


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
        self._sizes = [p.shape[0] for p in patterns]
        self._damping: np.ndarray | None = None
        self._H0 = np.zeros((n, n))
        self.solver = osqp.OSQP()
        self.solver.setup(
            P, np.zeros(n), A, -np.full(self.m, BIG), np.full(self.m, BIG),
            verbose=False, eps_abs=eps, eps_rel=eps, max_iter=max_iter, polishing=False,
            warm_starting=True, adaptive_rho=True,
            # Warm-started from the last tick, a binding problem is solved in 1 iteration at the median
            # (19 at most on the bench's pressing trajectory); OSQP's default checks only every 25th.
            check_termination=1,
        )

    def solve(self, tasks: list[VelocityTask], limits: list[Rows], damping: np.ndarray, vmax: np.ndarray) -> QPResult:
        """Solve; a result that is not "solved" is zero velocity, and every command is clipped to ±vmax.
        ``damping`` is λ per joint (n,)."""
        n = self.n
        for t in tasks:
            if t.jacobian.shape[1] != n:
                raise ValueError(f"task jacobian has {t.jacobian.shape[1]} columns, the robot has {n} joints")
        damping = np.asarray(damping, dtype=float)
        if damping.shape != (n,):
            damping = np.full(n, float(damping)) if damping.size == 1 else damping
            if damping.shape != (n,):
                raise ValueError(f"damping must be a number or {n} numbers, got shape {damping.shape}")
        if self._damping is None or not np.array_equal(damping, self._damping):
            self._damping, self._H0 = damping.copy(), np.diag(damping)
        H = self._H0.copy()
        g = np.zeros(n)
        if tasks:
            J = np.concatenate([t.jacobian for t in tasks])
            v = np.concatenate([t.target for t in tasks])
            w = np.repeat([t.weight for t in tasks], [t.target.size for t in tasks])
            JtW = J.T * w
            H += JtW @ J
            g -= JtW @ v
        if len(limits) != len(self._sizes) or any(r.A.shape != (k, n) for r, k in zip(limits, self._sizes)):
            shape = (sum(r.A.shape[0] for r in limits), limits[0].A.shape[1] if limits else 0)
            raise ValueError(f"limit rows have shape {shape}, the QP was set up for {(self.m, n)}")
        A, lower, upper = self._A, self._lower, self._upper
        k = 0
        for j, r in enumerate(limits):
            e = k + r.A.shape[0]
            if r.A is not self._blocks[j]:  # constant blocks (the identities) are copied and checked once
                if not np.isfinite(r.A).all():
                    raise ValueError("QP data contains NaN or infinite values")
                A[k:e] = r.A
                self._blocks[j] = r.A if r.constant else None
            lower[k:e], upper[k:e] = r.lower, r.upper
            k = e
        if not (np.isfinite(H).all() and np.isfinite(g).all()):
            raise ValueError("QP data contains NaN or infinite values")
        if np.isnan(lower).any() or np.isnan(upper).any():
            raise ValueError("QP bounds contain NaN")
        if (lower > upper).any():
            # OSQP refuses such bounds in ``update`` and would then solve the previous problem.
            return QPResult(np.zeros(n), "primal infeasible (lower bound above upper bound)", False, 0.0, 0, np.zeros(n))
        t0 = time.perf_counter()
        # A convex QP whose unconstrained minimiser is feasible has it as its solution:
        # exact, and far cheaper than OSQP, which is only called when some row binds.
        _, x, info = lapack.dposv(H, -g)  # H is positive definite (damping > 0): Cholesky, 1/4 the cost of solve
        if info != 0:
            return QPResult(np.zeros(n), f"Hessian not positive definite (LAPACK info {info})", False, 0.0, 0, np.zeros(n))
        Ax = A @ x
        if (Ax >= lower).all() and (Ax <= upper).all() and (np.abs(x) <= vmax).all():
            return QPResult(x, "solved", True, time.perf_counter() - t0, 0, x)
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
        x = result.x if solved else np.zeros(n)
        return QPResult(np.minimum(np.maximum(x, -vmax), vmax), status, bool(solved), elapsed, int(result.info.iter), x)
