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
eigensolver: a shift-invert Lanczos iteration (ARPACK) on (H + tol·I)⁻¹, whose eigenvalues
1/(λ + tol) are negative exactly when some λ < −tol.
"""
import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

#: Default negative-curvature tolerance of the minimum test, eV/Å².
CURVATURE_TOL = 1e-10
#: Largest number of reduced coordinates for the dense eigensolver.
DENSE_LIMIT = 3000


def lifted(h, zero_modes):
    """h + κ Z Zᵀ: the exact zero modes Z (orthonormal columns) moved to the top of the
    spectrum (κ = 1 + the largest |diagonal entry|); dense or sparse like ``h``."""
    if zero_modes.shape[1] == 0:
        return h
    if scipy.sparse.issparse(h):
        kappa = 1.0 + float(np.abs(h.diagonal()).max(initial=0.0))
        z = scipy.sparse.csr_matrix(zero_modes)
        return (h + kappa * (z @ z.T)).tocsc()
    kappa = 1.0 + float(np.abs(np.diag(h)).max(initial=0.0))
    return h + kappa * (zero_modes @ zero_modes.T)


def lowest_mode(h, zero_modes, curvature_tol=CURVATURE_TOL):
    """Lowest eigenpair ``(λ, v)`` of the reduced Hessian ``h`` (dense array, or sparse for
    the sparse test) outside its exact zero modes.  For the sparse test λ is exact when it is
    below −``curvature_tol`` and otherwise the eigenvalue just above −curvature_tol."""
    a = lifted(h, zero_modes)
    n = a.shape[0]
    if n == 0:
        return np.inf, np.zeros(0)
    if not scipy.sparse.issparse(a):
        lam, vec = scipy.linalg.eigh(a, subset_by_index=[0, 0], check_finite=False)
        return float(lam[0]), vec[:, 0]
    if n <= 2:
        lam, vec = np.linalg.eigh(a.toarray())
        return float(lam[0]), vec[:, 0]
    sigma = -float(curvature_tol)
    lu = scipy.sparse.linalg.splu((a - sigma * scipy.sparse.identity(n)).tocsc())
    op = scipy.sparse.linalg.LinearOperator((n, n), matvec=lu.solve, dtype=float)
    # ν = 1/(λ − σ): some ν < 0 ⇔ some λ < σ; the most negative ν is the λ just below σ,
    # the largest ν the λ just above it
    nu, vec = scipy.sparse.linalg.eigsh(op, k=1, which="SA", tol=1e-8)
    if nu[0] < 0:
        return float(sigma + 1.0 / nu[0]), vec[:, 0]
    nu, vec = scipy.sparse.linalg.eigsh(op, k=1, which="LA", tol=1e-8)
    return float(sigma + 1.0 / nu[0]), vec[:, 0]


def hessian_uncertainty(gradient_norm, arms, length):
    """How much the reduced Hessian depends on the coordinates away from a critical point,
    eV/Å²: ‖g‖ × largest arm / L² (the curvature term of the rotations, Σ f·a / L², changes
    with the rotation centre by the residual force times the shift)."""
    reach = float(np.sqrt((arms * arms).sum(axis=1)).max(initial=0.0))
    return float(gradient_norm) * (reach + length) / length**2
