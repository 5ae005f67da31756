"""The stopping rule: converged means a verified local minimum (equilibrium.py, minimise.py).

A saddle and a plateau that a gradient-only stop accepts are left along their negative
curvature; a verified minimum is reported as one, with its smallest eigenvalue checked against
an independent finite-difference Hessian; the same in 3D; the sparse test of large systems."""

import numpy as np
import pytest
import scipy.sparse
from ase import Atoms

from ase_vdwcomposite import CompositeCalculator, RigidAggregates, RigidNewton, minimise
from ase_vdwcomposite.potentials.everaers import Everaers
from ase_vdwcomposite.rigid import equilibrium
from ase_vdwcomposite.rigid.equilibrium import CURVATURE_TOL, lowest_mode
from ase_vdwcomposite.rigid.newton import NewtonOptions, NewtonTrustRegion
from ase_vdwcomposite.rigid.system import RigidSystem

R = 500.0
WELL = Everaers(R, 3.4, 0.62415091).minimum()


def balanced_pair(dim, offset=0.0):
    """Two particles half a period apart along x: each pulled equally by the other and by its
    image, so the force is exactly zero (a saddle: moving either way pulls it on).  ``offset``
    (Å) breaks the balance a little (a plateau: a gradient of ~1e-6 eV/Å)."""
    side = 6000.0
    pos = [[0, 0, 0], [side / 2 + offset, 0, 0]]
    if dim == 2:
        atoms = Atoms("C2", positions=pos, cell=[side, 20000, 1000], pbc=(1, 1, 0))
    else:
        atoms = Atoms("C2", positions=pos, cell=[side, 20000, 20000], pbc=True)
        atoms.positions[:, 2] = 50.0  # z ≠ 0: a 3D scene
    atoms.set_tags([0, 1])
    atoms.info["radius"] = R
    RigidAggregates.attach(atoms)
    atoms.calc = CompositeCalculator(cutoff=4000.0)
    return atoms


def gradient_norm(atoms):
    system = RigidSystem(atoms)
    _, f, _ = system.evaluate()
    return float(np.linalg.norm(system.gradient(f, system.arms())))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("method", ["newton", "lbfgs", "trust-exact"])
def test_a_saddle_a_gradient_stop_accepts_is_left_along_negative_curvature(dim, method):
    atoms = balanced_pair(dim)
    assert gradient_norm(atoms) < 1e-12  # ‖g‖ ≤ gtol: a gradient-only stop ends here
    e0 = atoms.get_potential_energy()
    res = minimise(atoms, gtol=1e-5, method=method)
    assert res.converged and res.verified and res.status == "converged", str(res)
    assert res.escapes >= 1
    assert res.min_eigenvalue >= -CURVATURE_TOL
    # the pair fell into contact: the well's energy, 11 eV below the balanced start
    assert res.energy == pytest.approx(WELL[1], abs=1e-6)
    assert res.energy < e0 - 10.0
    assert res.min_gap == pytest.approx(WELL[0] - 2 * R, abs=1e-4)


def test_a_plateau_below_gtol_is_not_an_equilibrium():
    atoms = balanced_pair(2, offset=30.0)
    g = gradient_norm(atoms)
    assert 0 < g < 1e-4  # "converged" at 1e-4 by the gradient alone
    res = minimise(atoms, gtol=1e-4)
    assert res.converged and res.energy == pytest.approx(WELL[1], abs=1e-6)


def test_a_verified_minimum_is_reported_as_one_and_its_curvature_checks_out():
    from conftest import scene  # random aggregates with a pull
    atoms = scene(2, seed=3)
    res = minimise(atoms, gtol=1e-7)
    assert res.converged and res.verified and "verified minimum" in res.message
    assert np.isfinite(res.min_eigenvalue) and res.min_eigenvalue >= -CURVATURE_TOL
    # independent check: the Hessian by central differences of the reduced gradient (the
    # kernels' gradient, itself checked against energy differences in test_minimise.py)
    system = RigidSystem(atoms)

    def grad(q):
        system.centres, system.rotations = system.moved(q)
        _, f, _ = system.evaluate()
        g = system.gradient(f, system.arms())
        system.centres, system.rotations = base
        return g

    base = (system.centres.copy(), system.rotations.copy())
    n, h = system.ndof, 1e-4  # Å: larger steps see the wall's higher derivatives
    fd = np.array([(grad(h * e) - grad(-h * e)) / (2 * h) for e in np.eye(n)])
    fd = 0.5 * (fd + fd.T)
    lam = np.linalg.eigvalsh(equilibrium.lifted(fd, system.zero_modes()))
    assert lam[0] == pytest.approx(res.min_eigenvalue, rel=2e-3, abs=1e-10)
    assert lam[0] > 0


def test_ase_optimizer_also_stops_only_at_a_minimum():
    atoms = balanced_pair(2)
    with RigidNewton(atoms, logfile=None) as opt:
        assert opt.run(fmax=1e-5, steps=500)
    assert opt.min_eigenvalue >= -CURVATURE_TOL
    assert atoms.get_potential_energy() == pytest.approx(WELL[1], abs=1e-6)


def spectrum(n, lowest, seed=0):
    """A symmetric matrix with eigenvalues (lowest, 1e-9 ... 1e3) and one exact zero mode."""
    rng = np.random.default_rng(seed)
    vecs = np.linalg.qr(rng.normal(size=(n, n)))[0]
    lam = np.concatenate([[0.0, lowest], np.geomspace(1e-9, 1e3, n - 2)])
    return (vecs * lam) @ vecs.T, vecs[:, :1], lam


@pytest.mark.parametrize("lowest", [-3e-3, -2e-9, 5e-11, 4e-7])
def test_sparse_test_agrees_with_the_dense_one(lowest):
    h, zero, lam = spectrum(40, lowest)
    dense = lowest_mode(h, zero)
    sparse = lowest_mode(scipy.sparse.csr_matrix(h), zero)
    assert dense[0] == pytest.approx(min(lam[1:]), rel=1e-6, abs=1e-12)
    assert (sparse[0] < -CURVATURE_TOL) == (lowest < -CURVATURE_TOL)
    v = sparse[1]
    a = equilibrium.lifted(h, zero)
    assert v @ a @ v == pytest.approx(sparse[0], rel=1e-6, abs=1e-12)  # its own curvature
    assert sparse[0] >= dense[0] * (1 + 1e-6) - 1e-12
    if lowest > 0:  # none below −tol: the smallest eigenpair itself
        assert sparse[0] == pytest.approx(dense[0], rel=1e-6, abs=1e-12)
        assert abs(abs(dense[1] @ v) - 1) < 1e-6


@pytest.mark.parametrize("minimised", [False, True])
def test_pinned_sparse_test_of_a_periodic_scene_agrees_with_the_dense_one(minimised):
    # 3D periodic scene of small aggregates: the sparse test without the dense κ Z Zᵀ (the
    # translation of aggregate 0 pinned) finds the same sign of the lowest curvature
    from ase_vdwcomposite.build import composite
    atoms = composite([(6, 4)], radius=R, fraction=0.04, dim=3, seed=3)
    atoms.calc = CompositeCalculator(cutoff=4000.0)
    if minimised:
        assert minimise(atoms, gtol=1e-6).converged
    system = RigidSystem(atoms)
    _, f, hess = system.evaluate(hessian=True)
    arms = system.arms()
    zero, keep = system.zero_modes(), system.pinned()
    assert keep is not None and (~keep).sum() == 3
    dense = lowest_mode(system.hessian(hess, f, arms), zero)
    h = system.hessian(hess, f, arms, dense=False)
    lam, v = lowest_mode(h, zero, keep=keep)
    assert (lam < -CURVATURE_TOL) == (dense[0] < -CURVATURE_TOL) == (not minimised)
    assert np.linalg.norm(zero.T @ v) < 1e-12 and np.linalg.norm(v) == pytest.approx(1.0)
    if minimised:  # no negative curvature: λ of the pinned matrix, a lower bound
        assert lam <= dense[0] * (1 + 1e-9) + 1e-15 and lam <= v @ (h @ v)
    else:  # a direction of negative curvature: its own, never below the lowest
        assert v @ (h @ v) == pytest.approx(lam, rel=1e-9)
        assert lam >= dense[0] * (1 + 1e-6) - 1e-12


def test_beyond_the_dense_limit_the_gradient_method_uses_the_sparse_test():
    atoms = balanced_pair(3)
    # auto: lbfgs beyond the dense limit
    res = minimise(atoms, gtol=1e-5, options=NewtonOptions(dense_limit=2))
    assert "lbfgs" in res.method and res.converged and res.escapes >= 1
    assert "sparse test" in res.message
    assert res.energy == pytest.approx(WELL[1], abs=1e-6)


def test_bad_curvature_tolerance_is_an_error():
    with pytest.raises(ValueError, match="curvature_tol"):
        NewtonOptions(curvature_tol=-1.0)


def test_a_negative_curvature_polishing_cannot_resolve_is_followed(monkeypatch):
    """When Newton steps cannot shrink the Hessian's uncertainty below |λ_min| (a gradient at
    its rounding floor), the curvature is followed after ``polish_limit`` steps rather than
    polished until the iteration limit."""
    monkeypatch.setattr(NewtonTrustRegion, "uncertainty", lambda self: 1e3)
    step = NewtonTrustRegion.step

    def stalled(self, direction=None):  # a polishing Newton step gets nowhere
        if direction is None and self.gradient_norm <= 1e-5:
            self.rejections += 1
            return False
        return step(self, direction)

    monkeypatch.setattr(NewtonTrustRegion, "step", stalled)
    atoms = balanced_pair(2)
    res = minimise(atoms, gtol=1e-5, method="newton", maxiter=5000)
    assert res.converged and res.escapes >= 1 and res.nit < 20 * NewtonOptions().polish_limit, \
        str(res)
    assert res.energy == pytest.approx(WELL[1], abs=1e-6)
