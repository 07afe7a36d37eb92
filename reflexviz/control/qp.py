"""The joint-space QP of eq. 12: tasks and damping in, bounded joint velocities out.

minimise ½ q̇ᵀHq̇ − bᵀq̇, H = Σ_t w_t J_tᵀJ_t + diag(λ), b = Σ_t w_t J_tᵀv_t
(Σ_t w_t ‖v_t − J_t q̇‖² + λ‖q̇‖² up to a constant), subject to one box per joint,
lo ≤ q̇ ≤ hi, and the rows in force, lower ≤ A q̇ ≤ upper.

When the unconstrained minimiser H⁻¹b is feasible it is the solution (a Cholesky solve);
otherwise OSQP solves. OSQP fixes its sparsity at set-up, so there is one set-up per set
of rows in force, kept in a small LRU cache: the set changes a few times per grasp.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from osqp import ext_builtin as osqp_ext  # OSQP's C extension, its built-in linear algebra
from scipy.linalg import lapack

from reflexviz.control.limits import Rows
from reflexviz.control.tasks import VelocityTask

BIG = 1e20  # beyond OSQP's infinity (1e30 would do too): an open bound
BINDING = 1e-7  # a dual larger than this: its row is at its bound


@dataclass(slots=True)  # not frozen: a frozen dataclass's __init__ costs 0.5 µs more, every tick
class QPResult:
    qdot: np.ndarray
    status: str
    solved: bool
    solve_time_s: float
    """This call's wall time: assembly, Cholesky and, when a row binds, OSQP."""
    iterations: int
    """OSQP's iterations; 0 when the unconstrained minimiser was feasible."""
    unclipped: np.ndarray
    """The solver's q̇ before the clip into the box (zero when not solved)."""
    osqp_set_up: bool = False
    """OSQP was set up on a new set of rows in force this call (else its problem was updated)."""
    osqp_prepare_s: float = 0.0
    """Inside solve_time_s: OSQP's set-up or update (0 when OSQP did not run)."""
    osqp_solve_s: float = 0.0
    """Inside solve_time_s: OSQP's solve (0 when OSQP did not run)."""


@dataclass
class _Setup:
    """OSQP set up for one set of rows in force: A = [I; the rows in force], with their pattern."""

    active: np.ndarray
    robust: bool
    """With OSQP's Ruiz scaling (see ``JointVelocityQP.SETTINGS``)."""
    solver: object | None
    """OSQP's extension object, driven directly: the ``osqp.OSQP`` wrapper's ``solve`` builds
    a namespace of every info field per call (8 µs here)."""
    A: sp.csc_matrix
    """A's pattern (the box rows first), in OSQP's CSC order."""
    take: np.ndarray
    """Flat indices into the rows' A of A's non-box entries, in OSQP's (CSC) order..."""
    where: np.ndarray
    """...and their positions among OSQP's Ax (the box entries stay 1)."""
    data: np.ndarray
    """One buffer (one finiteness check) holding OSQP's P values (upper triangle), q and A
    values (non-box), viewed as:"""
    Px: np.ndarray
    q: np.ndarray
    Ax: np.ndarray
    l: np.ndarray
    u: np.ndarray
    gap: np.ndarray
    """Scratch for l − u."""


def _inside(lower: np.ndarray, x: np.ndarray, upper: np.ndarray) -> bool:
    """lower ≤ x ≤ upper everywhere (False where any of them is NaN); Python's ``all`` on the
    comparisons' lists costs a third of two numpy reductions on these few numbers."""
    return all((lower <= x).tolist()) and all((x <= upper).tolist())


def _osqp_settings(settings: dict):
    """OSQP's defaults, then ``settings`` (names as in ``osqp.OSQP.setup``)."""
    out = osqp_ext.OSQPSettings()
    osqp_ext.osqp_set_default_settings(out)
    for k, v in settings.items():
        setattr(out, k, v)
    return out


class JointVelocityQP:
    """Eq. 12 over ``n`` joint velocities; ``pattern`` (k, n) bool holds the structural
    non-zeros of the k rows that may come into force (the collision pairs')."""

    # Measured on the 1310 binding problems of the bench's pressing trajectory (the closing note
    # of issue 16). Warm-started from the last tick, OSQP needs 1 iteration at the median, 15 at
    # most, when it checks termination every iteration (its default: every 25th). Without Ruiz
    # scaling its update (a KKT refactorisation) costs 4.7 µs instead of 12 (OSQP rescales P and
    # A on every update), but cold problems take 3× the iterations: when 200 do not do, the same
    # problem goes to a scaled set-up, warm-started from where the first stopped. Polishing
    # (+7.6 µs a solve), adaptive ρ off, its interval, σ, α, the duality-gap check: no gain.
    SETTINGS = dict(
        verbose=False, polishing=False, warm_starting=True, adaptive_rho=True,
        check_termination=1, scaling=0,
    )
    ROBUST = dict(scaling=10)
    RETRY = ("maximum iterations reached", "solved inaccurate")

    def __init__(self, n: int, pattern: np.ndarray, eps: float = 1e-4, max_iter: int = 200, cache_size: int = 8):
        self.n = n
        self.pattern = np.asarray(pattern, dtype=bool).reshape(-1, n)
        self.settings = dict(self.SETTINGS, eps_abs=eps, eps_rel=eps, max_iter=max_iter)
        self._osqp_settings = {False: _osqp_settings(self.settings),
                               True: _osqp_settings(dict(self.settings, **self.ROBUST))}
        self.cache_size = cache_size
        self._cache: OrderedDict[tuple[bytes, bool], _Setup] = OrderedDict()
        self._last: _Setup | None = None  # the set-up of the last OSQP solve
        self._H, self._b = np.zeros((n, n)), np.zeros(n)
        self._S, self._s = np.empty((16, n)), np.empty(16)  # grown to the tasks' rows
        self._diag = self._H.reshape(-1)[:: n + 1]  # a view: H's diagonal
        rows, cols = np.triu_indices(n)
        order = np.lexsort((rows, cols))  # CSC order of P's upper triangle
        self._P = sp.csc_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
        self._P.sort_indices()
        self._p_take = (rows * n + cols)[order]
        self._damping: np.ndarray | None = None
        self._binding = False  # the last OSQP solution held a row at its bound
        self._no_rows = Rows(np.zeros((0, n)), np.zeros(0, dtype=int), np.zeros(0), np.zeros(0))

    def solve(self, tasks: list[VelocityTask], lower: np.ndarray, upper: np.ndarray,
              rows: Rows | None, damping: np.ndarray) -> QPResult:
        """Solve; a result that is not "solved" is zero velocity, and every command is clipped
        into the box [lower, upper]. ``damping`` is λ per joint (n,); ``rows`` None: none in force."""
        t0 = time.perf_counter()
        n = self.n
        if damping is not self._damping:
            self._set_damping(damping)
        S, s = self._stack(tasks)  # H = SᵀS + diag(λ), b = Sᵀs
        H, b = self._H, self._b
        np.dot(S.T, S, out=H)
        np.dot(S.T, s, out=b)
        self._diag += self._damping
        rows = self._no_rows if rows is None else rows
        if rows.A.shape != (rows.active.size, n):
            raise ValueError(f"{rows.active.size} rows in force of shape {rows.A.shape}, the QP has {n} joints")
        # A convex QP whose unconstrained minimiser is feasible has it as its solution: exact,
        # and far cheaper than OSQP. NaN anywhere fails these comparisons: checked below. While
        # the last OSQP solution held a row at its bound (a dual not zero), the next tick's row
        # binds too, nearly always: OSQP goes first, and the closed form is tried again once the
        # duals have gone to zero (a guess either way costs time, never the answer).
        info = 0
        if not self._binding:
            _, x, info = lapack.dposv(H, b)
            if info == 0 and _inside(lower, x, upper):
                if not rows.active.size:
                    return QPResult(x, "solved", True, time.perf_counter() - t0, 0, x)
                if _inside(rows.lower, rows.A @ x, rows.upper):
                    return QPResult(x, "solved", True, time.perf_counter() - t0, 0, x)
        # OSQP's data, in the buffers of the set-up for these rows (±inf bounds as ±BIG).
        s = self._setup(rows.active, robust=False)
        np.take(H, self._p_take, out=s.Px)
        np.negative(b, out=s.q)
        np.take(rows.A, s.take, out=s.Ax)
        np.maximum(lower, -BIG, out=s.l[:n])
        np.minimum(upper, BIG, out=s.u[:n])
        np.maximum(rows.lower, -BIG, out=s.l[n:])
        np.minimum(rows.upper, BIG, out=s.u[n:])
        if not np.isfinite(s.data.sum()):
            raise ValueError("QP data contains NaN or infinite values")
        gap = np.subtract(s.l, s.u, out=s.gap).max()  # NaN if a bound is
        if gap != gap:
            raise ValueError("QP bounds contain NaN")
        if gap > 0:
            # OSQP refuses such bounds in ``update`` and would then solve the previous problem.
            return self._failed("primal infeasible (lower bound above upper bound)", t0)
        if info != 0:
            return self._failed(f"Hessian not positive definite (LAPACK info {info})", t0)
        status, iterations, set_up, prepare_s, solve_s = self._run(s)
        if status in self.RETRY:
            r = self._setup(rows.active, robust=True)
            np.copyto(r.data, s.data)
            np.copyto(r.l, s.l)
            np.copyto(r.u, s.u)
            s = r
            status, more, again, prepare, solve = self._run(s)
            iterations, set_up, prepare_s, solve_s = iterations + more, set_up or again, prepare_s + prepare, solve_s + solve
        solution = s.solver.solution
        x = solution.x
        solved = status == "solved" and np.isfinite(x).all()
        self._binding = solved and np.abs(solution.y).max() > BINDING
        if not solved:
            x = np.zeros(n)
        return QPResult(np.minimum(np.maximum(x, lower), upper), status, bool(solved),
                        time.perf_counter() - t0, int(iterations), x, set_up, prepare_s, solve_s)

    def _stack(self, tasks: list[VelocityTask]) -> tuple[np.ndarray, np.ndarray]:
        """The tasks' rows, each weighted by √w, stacked (one task of weight 1: its own arrays)."""
        n = self.n
        for t in tasks:
            if t.jacobian.shape[1] != n:
                raise ValueError(f"task jacobian has {t.jacobian.shape[1]} columns, the robot has {n} joints")
        if len(tasks) == 1 and tasks[0].weight == 1.0:
            return tasks[0].jacobian, tasks[0].target
        r = sum(t.target.size for t in tasks)
        if r > self._S.shape[0]:
            self._S, self._s = np.empty((r, n)), np.empty(r)
        S, s, k = self._S[:r], self._s[:r], 0
        for t in tasks:
            e = k + t.target.size
            if t.weight == 1.0:
                S[k:e], s[k:e] = t.jacobian, t.target
            else:
                w = np.sqrt(t.weight)
                np.multiply(t.jacobian, w, out=S[k:e])
                np.multiply(t.target, w, out=s[k:e])
            k = e
        return S, s

    def _run(self, s: _Setup) -> tuple[str, int, bool, float, float]:
        """Solve the problem in the buffers of ``s`` with its OSQP: (status, iterations, whether
        OSQP was set up anew, the seconds its set-up or update took, and its solve with the warm start)."""
        t0 = time.perf_counter()
        set_up = s.solver is None
        if set_up:
            s.solver = self._osqp(s)
        else:
            self._update(s)
        t1 = time.perf_counter()
        if s is not self._last:
            self._warm_start(s)
        s.solver.solve()
        self._last = s
        info = s.solver.info
        return info.status, info.iter, set_up, t1 - t0, time.perf_counter() - t1

    def _update(self, s: _Setup) -> None:
        """Hand this tick's problem (P, q, A, l, u) to the set-up ``s``."""
        s.solver.update_data_vec(q=s.q, l=s.l, u=s.u)
        if s.where.size:
            s.solver.update_data_mat(P_x=s.Px, P_i=None, A_x=s.Ax, A_i=s.where)
        else:  # the box alone: OSQP would read empty A_x, A_i as a whole new Ax (and crash)
            s.solver.update_data_mat(P_x=s.Px, P_i=None, A_x=None, A_i=None)

    def _set_damping(self, damping: np.ndarray) -> None:
        damping = np.asarray(damping, dtype=float)
        if damping.shape != (self.n,):
            raise ValueError(f"damping must be {self.n} numbers, got shape {damping.shape}")
        if not np.isfinite(damping).all():
            raise ValueError("QP data contains NaN or infinite values")
        self._damping = damping

    def _failed(self, status: str, t0: float) -> QPResult:
        zero = np.zeros(self.n)
        return QPResult(zero, status, False, time.perf_counter() - t0, 0, zero)

    def _setup(self, active: np.ndarray, robust: bool) -> _Setup:
        """The cached set-up for the rows ``active``, scaled if ``robust``; a new one (its OSQP
        built by ``_osqp`` on the first problem) when this set is new, the least recently used
        dropped."""
        key = (active.tobytes(), robust)
        s = self._cache.get(key)
        if s is not None:
            self._cache.move_to_end(key)
            return s
        n, active = self.n, active.copy()
        # A's non-box entries: rows n + r of A in column c, read from A[r, c] of the rows in force.
        A = sp.vstack([sp.eye(n), sp.csc_matrix(self.pattern[active].astype(float))], format="csc")
        A.sort_indices()
        col = np.repeat(np.arange(n), np.diff(A.indptr))
        where = np.flatnonzero(A.indices >= n)
        take = (A.indices[where] - n) * n + col[where]
        m = n + active.size
        data = np.empty(self._p_take.size + n + where.size)
        Px, q, Ax = np.split(data, np.cumsum([self._p_take.size, n]))
        s = _Setup(active, robust, None, A, take, where.astype(np.int32), data, Px, q, Ax, np.empty(m), np.empty(m), np.empty(m))
        self._cache[key] = s
        if len(self._cache) > self.cache_size:
            if self._cache.popitem(last=False)[1] is self._last:
                self._last = None
        return s

    def _osqp(self, s: _Setup):
        """OSQP set up on the problem in the buffers of ``s``, through its extension: the
        ``osqp.OSQP`` wrapper's ``setup`` takes 250 µs here (it looks for the CUDA and MKL
        algebras on disk every time), the extension 20 µs."""
        P = sp.csc_matrix((s.Px.copy(), self._P.indices, self._P.indptr), shape=self._P.shape)
        A = s.A.copy()
        A.data[s.where] = s.Ax
        m, n = A.shape
        return osqp_ext.OSQPSolver(osqp_ext.CSC(P), s.q.copy(), osqp_ext.CSC(A), s.l.copy(), s.u.copy(), m, n,
                                   self._osqp_settings[s.robust])

    def _warm_start(self, s: _Setup) -> None:
        """Start ``s`` from the last OSQP solution: x, the box duals, and the duals of the rows
        still in force (zero for the rows new to the problem)."""
        last = self._last
        if last is None:
            return
        x, y = last.solver.solution.x, last.solver.solution.y
        n = self.n
        full = np.zeros(self.pattern.shape[0])
        full[last.active] = y[n:]
        s.solver.warm_start(x, np.concatenate([y[:n], full[s.active]]))
