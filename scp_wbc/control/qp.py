"""Dense QP over the joint accelerations, with a proxsuite object kept alive between ticks.

Problem::

    min_x 0.5 x^T H x + g^T x   s.t.   l <= C x <= u,   lb <= x <= ub

``backend="proxsuite"`` creates one ``proxsuite.proxqp.dense.QP`` (with box constraints) at the
first solve, then calls ``update()`` + ``solve()`` warm-started from the previous result
(``WARM_START_WITH_PREVIOUS_RESULT``). If it fails it retries once cold, then once with
``retry_backend`` (daqp) before reporting failure. ``daqp``, ``quadprog`` and ``osqp`` go through
``qpsolvers`` with the same problem written as ``G x <= h`` plus the box, for comparisons.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import proxsuite

BACKENDS = ("proxsuite", "daqp", "quadprog", "osqp")


class QPBackendError(ValueError):
    """Unknown or unavailable QP backend."""


@dataclass
class QPResult:
    """Solution ``x`` (None when the solver failed), success flag, iterations and wall time (s)."""

    x: np.ndarray | None
    success: bool
    iterations: int
    solve_time: float
    status: str


class DenseQP:
    """A fixed-size QP (n variables, ``n_in`` general two-sided rows, box on all variables)."""

    def __init__(self, n: int, n_in: int, backend: str = "proxsuite", eps: float = 1e-9, max_iter: int = 200,
                 retry_backend: str | None = "daqp") -> None:
        if backend not in BACKENDS:
            raise QPBackendError(f"unknown QP backend '{backend}'; expected one of {list(BACKENDS)}")
        if backend != "proxsuite":
            import qpsolvers

            if backend not in qpsolvers.available_solvers:
                raise QPBackendError(f"QP backend '{backend}' is not installed (qpsolvers has "
                                     f"{qpsolvers.available_solvers})")
        self.n, self.n_in, self.backend = n, n_in, backend
        self.eps, self.max_iter = eps, max_iter
        self.retry_backend = retry_backend
        self._qp = None

    def _proxsuite(self, H, g, C, l, u, lb, ub) -> QPResult:
        t0 = time.perf_counter()
        res = self._proxsuite_once(H, g, C, l, u, lb, ub, t0)
        if not res.success:
            # a stale warm start or preconditioner can stall proxsuite: retry once from scratch,
            # then with the active-set solver daqp (robust on badly scaled problems)
            self._qp = None
            res = self._proxsuite_once(H, g, C, l, u, lb, ub, t0)
            res.status += " (cold retry)"
            if not res.success and self.retry_backend:
                status = res.status
                res = self._qpsolvers(H, g, C, l, u, lb, ub, backend=self.retry_backend)
                res.status = f"{status}; {self.retry_backend}: {res.status}"
                res.solve_time = time.perf_counter() - t0
        return res

    def _proxsuite_once(self, H, g, C, l, u, lb, ub, t0) -> QPResult:
        if self._qp is None:
            qp = proxsuite.proxqp.dense.QP(self.n, 0, self.n_in, True)
            qp.settings.eps_abs = self.eps
            qp.settings.eps_rel = 0.0
            qp.settings.max_iter = self.max_iter
            qp.settings.verbose = False
            qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            qp.init(H, g, None, None, C, l, u, lb, ub)
            self._qp = qp
        else:
            self._qp.update(H, g, None, None, C, l, u, lb, ub)
        self._qp.solve()
        dt = time.perf_counter() - t0
        info = self._qp.results.info
        ok = info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        x = self._qp.results.x.copy() if ok else None
        return QPResult(x, ok, int(info.iter), dt, str(info.status).rsplit(".", 1)[-1])

    def _qpsolvers(self, H, g, C, l, u, lb, ub, backend: str | None = None) -> QPResult:
        import qpsolvers

        backend = backend or self.backend
        t0 = time.perf_counter()
        G = np.vstack([C, -C]) if C is not None else None
        h = np.concatenate([u, -l]) if C is not None else None
        kwargs = {}
        if backend == "osqp":
            import scipy.sparse as sp

            kwargs = dict(eps_abs=1e-10, eps_rel=1e-10, polishing=True, max_iter=20000, verbose=False)
            H = sp.csc_matrix(H)
            G = sp.csc_matrix(G) if G is not None else None
        elif backend == "daqp":
            kwargs = dict(primal_tol=1e-10)
        problem = qpsolvers.Problem(H, g, G, h, None, None, lb, ub)
        try:
            sol = qpsolvers.solve_problem(problem, solver=backend, **kwargs)
            ok = bool(sol.found) and sol.x is not None
            x = np.asarray(sol.x, float) if ok else None
        except Exception as exc:  # solvers raise their own types on infeasible problems
            return QPResult(None, False, 0, time.perf_counter() - t0, f"error: {exc}")
        return QPResult(x, ok, 0, time.perf_counter() - t0, "solved" if ok else "failed")

    def solve(self, H: np.ndarray, g: np.ndarray, C: np.ndarray | None, l: np.ndarray | None,
              u: np.ndarray | None, lb: np.ndarray, ub: np.ndarray) -> QPResult:
        """Solve; returns a :class:`QPResult` (``x`` None and ``success`` False on failure)."""
        if self.backend == "proxsuite":
            res = self._proxsuite(H, g, C, l, u, lb, ub)
        else:
            res = self._qpsolvers(H, g, C, l, u, lb, ub)
        if res.x is not None and not math.isfinite(float(res.x.sum())):
            return QPResult(None, False, res.iterations, res.solve_time, "non-finite solution")
        return res

    def reset(self) -> None:
        """Forget the warm start (the next solve initialises a new proxsuite object)."""
        self._qp = None
