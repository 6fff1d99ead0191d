"""Quadratic Q-function basis and the PSD-cone-and-ball projection of PICE.

PICE (Li et al. 2022, eq. 8-9) approximates the action value of one FSM phase as

    Q(x, u) = w @ phi(z) = z' H z,    z = [x; u] in R^n,  H = H' (n x n),

and constrains H to the set E = {H PSD} ∩ {||H||_F <= delta} (eq. 21).

Vector convention ("svec")
--------------------------
The weight vector holds the upper triangle of H in row-major order
(``numpy.triu_indices``), off-diagonal entries scaled by sqrt(2)::

    w = [H_00, sqrt2 H_01, ..., sqrt2 H_0(n-1), H_11, sqrt2 H_12, ..., H_(n-1)(n-1)]
    phi(z) = [z_0^2, sqrt2 z_0 z_1, ..., z_(n-1)^2]

so that ``w @ phi(z) == z' H z`` exactly and ``||w||_2 == ||H||_F``. The second
identity is why this convention was chosen: the Euclidean ball of eq. 21 in
w-space *is* the Frobenius ball in H-space, and the Euclidean projection of a
weight vector onto E is the Frobenius projection of its matrix. Any solver that
runs on w (least squares, gradient steps, ADMM) can therefore use the matrix
projections below without a change of metric.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

SQRT2 = np.sqrt(2.0)


def n_features(n: int) -> int:
    """Number of quadratic monomials of an ``n``-vector, ``n (n + 1) / 2``."""
    return n * (n + 1) // 2


@cache
def _svec_scale(n: int) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float64]]:
    # Cached: the solvers call the conversions in their inner loops.
    rows, cols = np.triu_indices(n)
    scale = np.where(rows == cols, 1.0, SQRT2)
    for a in (rows, cols, scale):
        a.setflags(write=False)
    return rows, cols, scale


@cache
def _smat_gather(n: int) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    # H = w[index] * factor: one gather instead of two scatters.
    rows, cols, scale = _svec_scale(n)
    index = np.zeros((n, n), dtype=np.intp)
    index[rows, cols] = index[cols, rows] = np.arange(rows.size)
    factor = np.where(np.eye(n, dtype=bool), 1.0, 1.0 / SQRT2)
    for a in (index, factor):
        a.setflags(write=False)
    return index, factor


def quadratic_features(z: ArrayLike) -> NDArray[np.float64]:
    """Quadratic basis phi(z) in the svec convention (module docstring).

    Parameters
    ----------
    z : array_like, shape (n,) or (N, n)
        One point or a batch of points ``[x; u]``.

    Returns
    -------
    phi : ndarray, shape (n(n+1)/2,) or (N, n(n+1)/2)
        Monomials ``z_i z_j`` (i <= j, row-major), off-diagonal ones times sqrt(2).
    """
    z = np.asarray(z, dtype=float)
    rows, cols, scale = _svec_scale(z.shape[-1])
    return z[..., rows] * z[..., cols] * scale


def matrix_to_weights(H: ArrayLike) -> NDArray[np.float64]:
    """svec of a symmetric matrix.

    Parameters
    ----------
    H : array_like, shape (n, n)
        Symmetric matrix; only its upper triangle is read.

    Returns
    -------
    w : ndarray, shape (n(n+1)/2,)
        Weights with ``w @ quadratic_features(z) == z @ H @ z`` and
        ``||w||_2 == ||H||_F``.
    """
    H = np.asarray(H, dtype=float)
    if H.ndim != 2 or H.shape[0] != H.shape[1]:
        raise ValueError(f"H must be square, got shape {H.shape}")
    rows, cols, scale = _svec_scale(H.shape[0])
    return H[rows, cols] * scale


def weights_to_matrix(w: ArrayLike, n: int) -> NDArray[np.float64]:
    """Inverse of :func:`matrix_to_weights`.

    Parameters
    ----------
    w : array_like, shape (n(n+1)/2,)
        Weights in the svec convention.
    n : int
        Dimension of z.

    Returns
    -------
    H : ndarray, shape (n, n)
        The symmetric matrix of the quadratic form.
    """
    w = np.asarray(w, dtype=float)
    if w.shape != (n_features(n),):
        raise ValueError(f"w must have shape ({n_features(n)},) for n={n}, got {w.shape}")
    index, factor = _smat_gather(n)
    return w[index] * factor


def quadratic_value(H: ArrayLike, z: ArrayLike) -> NDArray[np.float64] | float:
    """``z' H z`` for one z of shape (n,) or a batch of shape (N, n)."""
    H = np.asarray(H, dtype=float)
    z = np.asarray(z, dtype=float)
    return np.einsum("...i,ij,...j->...", z, H, z)


def min_eigenvalue(H: ArrayLike) -> float:
    """Smallest eigenvalue of the symmetric part of ``H``."""
    H = np.asarray(H, dtype=float)
    return float(np.linalg.eigvalsh(0.5 * (H + H.T))[0])


def project_psd(H: ArrayLike) -> NDArray[np.float64]:
    """Frobenius projection onto the PSD cone: clip the eigenvalues at zero.

    Parameters
    ----------
    H : array_like, shape (n, n)
        Any square matrix; it is symmetrised first (the projection of H onto the
        symmetric matrices, so the composite is still the projection).

    Returns
    -------
    P : ndarray, shape (n, n)
        Nearest symmetric PSD matrix in the Frobenius norm.
    """
    H = np.asarray(H, dtype=float)
    lam, V = np.linalg.eigh(0.5 * (H + H.T))
    P = (V * np.maximum(lam, 0.0)) @ V.T
    return 0.5 * (P + P.T)


def project_ball(H: ArrayLike, radius: float) -> NDArray[np.float64]:
    """Projection onto the Frobenius ball of ``radius`` centred at 0 (radial scaling).

    The scaled matrix is put a few ulps inside the sphere so that its computed
    norm never exceeds ``radius`` through rounding.
    """
    H = np.asarray(H, dtype=float)
    norm = np.linalg.norm(H)
    return H if norm <= radius else H * (radius / norm * (1.0 - 4.0 * np.finfo(float).eps))


def project_psd_ball(H: ArrayLike, radius: float = 100.0) -> NDArray[np.float64]:
    """Exact Frobenius projection onto {PSD} ∩ {||H||_F <= radius} (PICE eq. 21).

    Parameters
    ----------
    H : array_like, shape (n, n)
        Matrix to project (symmetrised first).
    radius : float
        Ball radius delta (the seed's delta = 100 is the default; value recovered
        from the lab's code, not printed in the seed).

    Returns
    -------
    P : ndarray, shape (n, n)
        The nearest matrix of the intersection.

    Notes
    -----
    Projecting onto the cone K and then scaling into the ball B is exact.
    Proof: let P = P_K(H). By Moreau, <H - P, P> = 0 and <H - P, Y> <= 0 for all
    Y in K. Take X* = t P with t = min(1, radius / ||P||), which lies in K ∩ B.
    For Y in K ∩ B, using H - tP = (H - P) + (1 - t) P and <H - P, P> = 0,

        <H - X*, Y - X*> = <H - P, Y> + (1 - t) (<P, Y> - t ||P||^2).

    The first term is <= 0. The second is 0 if t = 1; if t < 1 then
    t ||P|| = radius and <P, Y> <= ||P|| ||Y|| <= ||P|| radius = t ||P||^2, so it
    is <= 0 too. Hence <H - X*, Y - X*> <= 0 for all Y in K ∩ B, which is the
    optimality condition of the projection onto a closed convex set. Scaling by
    t > 0 keeps P PSD, so the result is PSD to rounding.
    """
    return project_ball(project_psd(H), radius)


def dykstra_projection(
    H: ArrayLike, radius: float = 100.0, tol: float = 1e-4, max_iter: int = 500
) -> NDArray[np.float64]:
    """Projection onto {PSD} ∩ {||H||_F <= radius} by Dykstra's algorithm.

    The seed (Section III-C) applies Dykstra's alternating projection to E; the
    lab's code stopped at a change below 1e-4 or after 500 iterations (inferred
    defaults). :func:`project_psd_ball` gives the same point in closed form and is
    what the learner uses; this function exists to check that claim and to run
    the literal paper schedule.

    Parameters
    ----------
    H : array_like, shape (n, n)
        Matrix to project (symmetrised first).
    radius : float
        Ball radius delta.
    tol : float
        Stop when the Frobenius change of the iterate falls below ``tol``.
    max_iter : int
        Iteration cap.

    Returns
    -------
    P : ndarray, shape (n, n)
        Approximate projection. It is exactly feasible: the ball step comes first
        and the PSD step last in each sweep, so the iterate is PSD, and a final
        radial scaling (which keeps PSD) puts it inside the ball; that last step
        moves it by no more than its distance to the ball, O(tol) at convergence.
    """
    H = np.asarray(H, dtype=float)
    x = 0.5 * (H + H.T)
    p = np.zeros_like(x)  # Dykstra increments, one per set
    q = np.zeros_like(x)
    for _ in range(max_iter):
        y = project_ball(x + p, radius)
        p = x + p - y
        x_new = project_psd(y + q)
        q = y + q - x_new
        change = np.linalg.norm(x_new - x)
        x = x_new
        if change < tol:
            break
    return project_ball(x, radius)


def is_feasible(H: ArrayLike, radius: float, eig_tol: float = 1e-9) -> bool:
    """Whether ``H`` is PSD (min eigenvalue >= -eig_tol) and inside the ball."""
    H = np.asarray(H, dtype=float)
    return min_eigenvalue(H) >= -eig_tol and np.linalg.norm(H) <= radius
