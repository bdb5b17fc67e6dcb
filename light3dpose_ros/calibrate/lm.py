"""A sparse robust Levenberg-Marquardt for the bundle adjustments of calibrate.

Why not scipy's least_squares: its sparse path (trf + lsmr) stalls on our board problems
(first-order optimality 1e3 after 200 evaluations: camera poses and intrinsics are strongly
correlated), and its exact path wants a dense Jacobian. Here the Jacobian is the finite
difference over column groups that share no residual (one function evaluation per group: ~20
however many boards or joints), the normal equations are sparse (scipy.sparse, SuperLU), and
the Huber loss is applied by iteratively reweighted least squares on each observation's
pixel error (the norm of its residual pair).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, csc_matrix, diags
from scipy.sparse.linalg import spsolve

Residuals = Callable[[np.ndarray], np.ndarray]


@dataclass
class Pattern:
    """Which parameters each residual depends on (rows, cols of the Jacobian's entries) and a
    colouring of the columns: columns of one group never share a row."""

    rows: np.ndarray
    cols: np.ndarray
    groups: np.ndarray  # (n,) group of every column
    shape: tuple[int, int]


@dataclass
class LMResult:
    x: np.ndarray
    cost: float  # Huber cost at x
    iterations: int
    converged: bool


def huber_weights(err: np.ndarray, delta: float) -> np.ndarray:
    return np.where(err <= delta, 1.0, delta / np.maximum(err, 1e-300))


def huber_cost(err: np.ndarray, delta: float) -> float:
    return float(np.sum(np.where(err <= delta, err**2, 2 * delta * err - delta**2)))


def jacobian(fun: Residuals, x: np.ndarray, f0: np.ndarray, p: Pattern) -> csc_matrix:
    """Forward differences, one evaluation per column group."""
    h = 1e-7 * np.maximum(1.0, np.abs(x))
    G = int(p.groups.max()) + 1 if len(p.groups) else 0
    df = np.empty((G, len(f0)))
    for g in range(G):
        dx = np.where(p.groups == g, h, 0.0)
        df[g] = fun(x + dx) - f0
    data = df[p.groups[p.cols], p.rows] / h[p.cols]
    return coo_matrix((data, (p.rows, p.cols)), shape=p.shape).tocsc()


def schur_solve(A: csc_matrix, b: np.ndarray, head: int, block: int) -> np.ndarray:
    """Solve A x = b where A's columns after `head` form independent blocks of `block` (the
    points of a bundle adjustment): they are eliminated (Schur complement) and the small dense
    system of the first `head` unknowns is solved."""
    A = A.tocsr()
    n = A.shape[0]
    nb = (n - head) // block
    Acc = A[:head, :head].toarray()
    Acp = A[:head, head:].tocsr()
    tail = A[head:, head:].tocoo()
    same = tail.row // block == tail.col // block
    blocks = np.zeros((nb, block, block))
    np.add.at(
        blocks, (tail.row[same] // block, tail.row[same] % block, tail.col[same] % block), tail.data[same]
    )
    inv = np.linalg.inv(blocks)  # (nb, block, block)
    r = np.repeat(np.arange(nb * block).reshape(nb, block), block, axis=1).ravel()
    c = np.tile(np.arange(nb * block).reshape(nb, block), (1, block)).ravel()
    Binv = coo_matrix((inv.reshape(nb, -1).ravel(), (r, c)), shape=(nb * block, nb * block)).tocsr()
    bc, bp = b[:head], b[head:]
    S = Acc - (Acp @ Binv @ Acp.T).toarray()
    xc = np.linalg.solve(S, bc - Acp @ (Binv @ bp)) if head else np.zeros(0)
    xp = Binv @ (bp - Acp.T @ xc)
    return np.r_[xc, xp]


def robust_lm(
    fun: Residuals,
    x0: np.ndarray,
    pattern: Pattern,
    delta: float,
    max_iter: int = 50,
    tol: float = 1e-10,
    schur: tuple[int, int] | None = None,
) -> LMResult:
    """Minimise the Huber cost of the per-observation errors |(r_2i, r_2i+1)|.
    `schur` = (head, block): solve the steps by eliminating blocks after `head` columns."""
    x = np.asarray(x0, np.float64).copy()
    f = fun(x)
    err = np.linalg.norm(f.reshape(-1, 2), axis=1)
    cost = huber_cost(err, delta)
    lam = 1e-3
    converged = False
    it = 0
    while it < max_iter:
        it += 1
        J = jacobian(fun, x, f, pattern)
        w = np.repeat(huber_weights(err, delta), 2)
        JtW = J.T.multiply(w).tocsc()
        A = (JtW @ J).tocsc()
        g = JtW @ f
        d = A.diagonal()
        d = np.where(d > 0, d, 1.0)
        improved = False
        for _ in range(10):
            damped = (A + diags(lam * d)).tocsc()
            step = -(spsolve(damped, g) if schur is None else schur_solve(damped, g, *schur))
            x_new = x + step
            f_new = fun(x_new)
            err_new = np.linalg.norm(f_new.reshape(-1, 2), axis=1)
            cost_new = huber_cost(err_new, delta)
            if np.isfinite(cost_new) and cost_new < cost:
                improved = True
                break
            lam *= 10.0
        if not improved:
            converged = True  # no step lowers the cost: a minimum (to rounding)
            break
        rel = (cost - cost_new) / max(cost, 1e-300)
        small = np.linalg.norm(step) <= tol * (np.linalg.norm(x) + tol)
        x, f, err, cost = x_new, f_new, err_new, cost_new
        lam = max(lam / 10.0, 1e-7)
        if rel < tol or small:
            converged = True
            break
    return LMResult(x, cost, it, converged)
