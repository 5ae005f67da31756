"""What counts as an equilibrium: a *verified* local minimum, not a small gradient.

A small gradient is also found on plateaus and at saddles: two aggregates 300 nm apart attract
with 1e-6 eV/Å, and a cluster balanced between two neighbours sits at a saddle whose negative
curvature is −1e-9 eV/Å²; stopping there leaves tens of eV of binding energy unclaimed (the
contacts they would form).  So :func:`~ase_vdwcomposite.rigid.minimise.minimise` stops only
where

* ‖g‖₂ ≤ gtol (the reduced gradient, eV/Å, torques divided by the rotation length L), and
* the reduced Hessian has no eigenvalue below −``curvature_tol`` (default
  :data:`CURVATURE_TOL` = 1e-10 eV/Å²), apart from the exact zero modes of every pair energy —
  the rigid translations of the whole system, and its rotations where the cell is not periodic
  — which are lifted out of the test (:meth:`RigidSystem.zero_modes`).

Why 1e-10 eV/Å²: rounding puts the zero modes at |λ| ≲ 1e-12 eV/Å² for the paper's systems
(stiffest mode ~5e3 eV/Å²), while the weakest saddles measured on System 1 starts have
λ ≈ −2e-9 eV/Å² (a pair of aggregates 300 nm apart: −2U/h² with U ≈ −0.1 eV).  Away from a
critical point the Hessian depends on the coordinates chosen, by about ‖g‖ × (largest arm) / L²
(:func:`hessian_uncertainty`); a state whose lowest eigenvalue lies within that of the
threshold is polished with more Newton steps before it is judged.

Large systems (more than :data:`DENSE_LIMIT` coordinates) use a sparse test instead of the dense
eigensolver: the inertia of H + tol·I from a sparse LDLᵀ factorisation counts the eigenvalues
below −tol exactly (Sylvester's law of inertia), and a negative pivot gives a direction of
negative curvature to leave along.
"""
import functools
import warnings

import numpy as np
import scipy.linalg
import scipy.linalg.lapack
import scipy.sparse
import scipy.sparse.linalg

#: Default negative-curvature tolerance of the minimum test, eV/Å².
CURVATURE_TOL = 1e-10
#: Default largest number of reduced coordinates for the dense eigensolver
#: (:attr:`~.newton.NewtonOptions.dense_limit`).
DENSE_LIMIT = 3000


def lifted(h, zero_modes, outer=None):
    """h + κ Z Zᵀ: the exact zero modes Z (orthonormal columns) moved to the top of the
    spectrum (κ = 1 + the largest |diagonal entry|); dense or sparse like ``h``.  ``outer``:
    Z Zᵀ (dense), when the caller keeps it."""
    if zero_modes.shape[1] == 0:
        return h
    if scipy.sparse.issparse(h):
        kappa = 1.0 + float(np.abs(h.diagonal()).max(initial=0.0))
        z = scipy.sparse.csr_matrix(zero_modes)
        return (h + kappa * (z @ z.T)).tocsc()
    kappa = 1.0 + float(np.abs(np.diag(h)).max(initial=0.0))
    return h + kappa * (zero_modes @ zero_modes.T if outer is None else outer)


def newton_step(h, g, zero_modes):
    """−H⁻¹g outside the exact zero modes (g's part along them dropped), by a Cholesky
    factorisation of the dense ``h``; raises ``numpy.linalg.LinAlgError`` when H is not
    positive definite there."""
    gz = g - zero_modes @ (zero_modes.T @ g)
    # LAPACK directly: scipy.linalg's cho_factor and cho_solve wrappers cost more than the work
    # at n = 150 (the same calls, upper triangle)
    c, info = scipy.linalg.lapack.dpotrf(lifted(h, zero_modes), lower=0, clean=0)
    if info != 0:
        raise np.linalg.LinAlgError(f"{info}-th leading minor of the matrix is not positive "
                                    "definite")
    x, info = scipy.linalg.lapack.dpotrs(c, gz, lower=0)
    return -x


def sparse_definite_factor(a):
    """SuperLU LDLᵀ-like factorisation of the sparse symmetric ``a`` with diagonal pivots, or
    None when ``a`` is not positive definite (a pivot ≤ 0, or SuperLU had to pivot off the
    diagonal, which leaves the inertia unknown)."""
    try:
        lu = scipy.sparse.linalg.splu(a, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                      options={"SymmetricMode": True})
    except RuntimeError:  # exactly singular
        return None
    if not np.array_equal(lu.perm_r, lu.perm_c) or not (lu.U.diagonal() > 0).all():
        return None
    return lu


def lowest_mode(h, zero_modes, curvature_tol=CURVATURE_TOL, keep=None):
    """Lowest eigenpair ``(λ, v)`` of the reduced Hessian ``h`` (dense array, or sparse for
    the sparse test) outside its exact zero modes.  The sparse test is exact about whether
    λ < −``curvature_tol``; below it, it returns an eigenvalue there, not always the lowest.
    ``keep`` (:meth:`RigidSystem.pinned`): for a sparse ``h``, test the matrix with the
    pinned coordinates removed instead of lifting the zero modes (which fills it); ``v`` is
    then expanded and made orthogonal to the zero modes.  A negative λ is then v's own
    curvature (at or above the lowest); a positive one the pinned matrix's lowest, a lower
    bound of the true one.  (The test is exact about the sign; the pinned norm can make a
    negative curvature look up to a few times weaker.)"""
    if keep is not None and scipy.sparse.issparse(h):
        lam, v_k = lowest_mode(h.tocsr()[keep][:, keep], np.zeros((int(keep.sum()), 0)),
                               curvature_tol)
        v = np.zeros(len(keep))
        v[keep] = v_k
        v -= zero_modes @ (zero_modes.T @ v)
        norm = float(np.linalg.norm(v))
        if norm > 0:
            v /= norm
            lam = min(float(lam), float(v @ (h @ v)))
        return lam, v
    a = lifted(h, zero_modes)
    n = a.shape[0]
    if n == 0:
        return np.inf, np.zeros(0)
    if not scipy.sparse.issparse(a):
        lam, vec = _lowest_dense(a)
        return float(lam[0]), vec[:, 0]
    if n <= 2:
        lam, vec = np.linalg.eigh(a.toarray())
        return float(lam[0]), vec[:, 0]
    return _sparse_lowest(a.tocsc(), float(curvature_tol))


def _lowest_dense(a):
    """``scipy.linalg.eigh(a, subset_by_index=[0, 0], check_finite=False)`` of a dense
    symmetric float64 ``a``: the same LAPACK call (dsyevr, its workspace sizes from the same
    query, kept per n) without the wrapper's checks (~0.1 ms at n = 150).  Other inputs, and
    a failed call, go through scipy."""
    if a.dtype != np.float64 or a.ndim != 2 or a.shape[0] != a.shape[1]:
        return scipy.linalg.eigh(a, subset_by_index=[0, 0], check_finite=False)
    lwork, liwork = _syevr_workspace(a.shape[0])
    w, v, m, _, info = scipy.linalg.lapack.dsyevr(a, compute_v=1, range="I", il=1, iu=1,
                                                   lower=1, lwork=lwork, liwork=liwork,
                                                   overwrite_a=0)
    if info != 0:
        return scipy.linalg.eigh(a, subset_by_index=[0, 0], check_finite=False)
    return w[:m], v[:, :m]


@functools.lru_cache(maxsize=8)
def _syevr_workspace(n):
    """(lwork, liwork) of dsyevr for an n × n matrix, as scipy.linalg.eigh asks LAPACK."""
    work, iwork, info = scipy.linalg.lapack.dsyevr_lwork(n, lower=1)
    if info != 0:
        raise ValueError(f"dsyevr_lwork failed: {info}")
    return int(work), int(iwork)


def _sparse_lowest(a, tol):
    """The sparse test: the inertia of A + tol·I from an LDLᵀ factorisation (SuperLU with
    diagonal pivots in symmetric mode; by Sylvester's law its negative pivots count the
    eigenvalues below −tol), then the eigenpair: the one just above −tol by shift-invert
    Lanczos when there is none below, else the direction of a negative pivot refined by LOBPCG
    (an eigenvalue below −tol and its vector; not always the lowest)."""
    n = a.shape[0]
    b = (a + tol * scipy.sparse.identity(n, format="csc")).tocsc()
    lu = scipy.sparse.linalg.splu(b, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                  options={"SymmetricMode": True})
    if not np.array_equal(lu.perm_r, lu.perm_c):  # pivoted off the diagonal: no inertia
        lam, vec = scipy.sparse.linalg.eigsh(a, k=1, which="SA", tol=1e-10, maxiter=100 * n)
        return float(lam[0]), vec[:, 0]
    pivots = lu.U.diagonal()
    if not (pivots < 0).any():
        op = scipy.sparse.linalg.LinearOperator((n, n), matvec=lu.solve, dtype=float)
        nu, vec = scipy.sparse.linalg.eigsh(op, k=1, which="LA", tol=1e-10)
        return float(1.0 / nu[0] - tol), vec[:, 0]
    k = int(np.argmin(pivots))
    e = np.zeros(n)
    e[k] = 1.0
    y = scipy.sparse.linalg.spsolve_triangular(lu.L.T.tocsr(), e, lower=False,
                                               unit_diagonal=True)
    x = y[lu.perm_c]  # x = P_c y, with P_r (A + tol·I) P_c = L U = L D Lᵀ: xᵀ(A + tol·I)x = d_k
    x /= np.linalg.norm(x)
    rho = float(x @ (a @ x))
    with warnings.catch_warnings():  # LOBPCG warns when it stops short: any lower ρ will do
        warnings.simplefilter("ignore", UserWarning)
        _, vec = scipy.sparse.linalg.lobpcg(a, x[:, None], largest=False, maxiter=200,
                                            tol=1e-9, verbosityLevel=0)
    v = vec[:, 0] / np.linalg.norm(vec[:, 0])
    lam = float(v @ (a @ v))
    return (lam, v) if lam <= rho else (rho, x)


def hessian_uncertainty(gradient_norm, arms, length):
    """How much the reduced Hessian depends on the coordinates away from a critical point,
    eV/Å²: ‖g‖ × largest arm / L² (the curvature term of the rotations, Σ f·a / L², changes
    with the rotation centre by the residual force times the shift)."""
    reach = float(np.sqrt((arms * arms).sum(axis=1)).max(initial=0.0))
    return float(gradient_norm) * (reach + length) / length**2
