"""The Newton iteration (rigid/newton/: model.py, radius.py, trust_region.py): the large scene's
approach model against finite differences, the trust radius's memory, the warm start of the
next subproblem, and the sparse linear algebra against the dense one."""
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import R, scene, two_approaching

from ase_vdwcomposite import minimise
from ase_vdwcomposite.rigid import NewtonOptions
from ase_vdwcomposite.rigid.newton import NewtonTrustRegion, TrialStep
from ase_vdwcomposite.rigid.newton.radius import next_radius
from ase_vdwcomposite.rigid.system import RigidSystem


@pytest.mark.parametrize("kind", ["definite", "indefinite"])
def test_the_warm_multiplier_after_a_rejection_lands_in_the_subproblems_tolerance(kind):
    """After a rejected step only Δ changes: one secular Newton step from the last μ with the
    last factorisation puts ‖p(μ)‖ within ``subproblem_rtol`` of Δ for Δ/4 (a rejection) …
    2Δ (a growth) where μ dominates the small eigenvalues, so the subproblem needs one
    factorisation, not the ladder's several; elsewhere it is still closer than the last μ."""
    rtol = NewtonOptions().subproblem_rtol
    rng = np.random.default_rng(11)
    n = 50
    vecs = np.linalg.qr(rng.normal(size=(n, n)))[0]
    lam = np.geomspace(1e-3, 1e3, n)
    if kind == "indefinite":
        lam[:3] = [-0.2, -0.05, 0.01]
    h = (vecs * lam) @ vecs.T
    g = rng.normal(size=n)

    def step(mu):
        return np.linalg.solve(h + mu * np.eye(n), g)

    for mu_last in (0.3, 0.5, 5.0, 50.0):
        radius_last = np.linalg.norm(step(mu_last))
        for factor in (0.25, 0.5, 2.0, 4.0):
            state = SimpleNamespace(mu=mu_last, radius=factor * radius_last,
                                    _mu_solve=lambda b, m=mu_last: np.linalg.solve(
                                        h + m * np.eye(n), b))
            guess = NewtonTrustRegion._warm_mu(state, g)
            if guess <= -lam[0]:  # (a growth ×4 near the pole may overshoot: the ladder's)
                assert factor == 4.0 and mu_last < 1.0
                continue
            ratio = np.linalg.norm(step(guess)) / state.radius
            assert abs(np.log(ratio)) < abs(np.log(factor)), (kind, mu_last, factor)
            if factor <= 2.0 and (mu_last >= 5.0 or kind == "definite"):  # (μ dominates)
                assert 1.0 - rtol <= ratio <= 1.0 + rtol, (kind, mu_last, factor)
    state = SimpleNamespace(mu=None, radius=1.0, _mu_solve=None)
    assert NewtonTrustRegion._warm_mu(state, g) is None  # nothing to start from


def test_the_trust_radius_remembers_a_rejected_length():
    opt = NewtonOptions()
    memory, relax = opt.radius_memory, opt.radius_relax
    r, failed = next_radius(4.0, 4.0, 0.9, True, memory=memory, relax=relax)
    assert (r, failed) == (8.0, np.inf)  # plain doubling: nothing rejected yet
    r, failed = next_radius(16.0, 16.0, -2.0, True, failed, memory=memory, relax=relax)
    assert (r, failed) == (4.0, 16.0)  # rejected at 16 Å
    r, failed = next_radius(r, r, 1.0, True, failed, memory=memory, relax=relax)
    assert r == 8.0  # 2Δ is below the cap
    r, failed = next_radius(r, r, 1.0, True, failed, memory=memory, relax=relax)
    assert r == pytest.approx(memory * 16.0)  # capped short of the rejected length
    r2, failed2 = next_radius(r, r, 1.0, True, failed, memory=memory, relax=relax)
    assert failed2 == pytest.approx(16.0 * relax)  # held at the cap: the memory relaxes
    assert r2 == pytest.approx(memory * 16.0 * relax)
    assert next_radius(r, r, 1.0, True, failed) == (2 * r, failed)  # no memory: doubling
    assert next_radius(r, r, 0.5, True, failed, memory=memory) == (r, failed)  # neither way
    assert next_radius(r, r, 1.0, False, failed, memory=memory) == (r, failed)  # interior
    assert next_radius(r, 2.0, 0.1, True, failed, memory=memory) == (0.5, failed)  # poor
    assert next_radius(4.0, 4.0, 0.9, True, max_radius=5.0)[0] == 5.0


def test_only_a_large_scene_remembers_a_rejected_length():
    # a rejected trial, then accepted boundary steps: a large scene's radius regrows to
    # radius_memory × the rejected length at most, a small one's doubles past it
    radii = {}
    for large_scene in (0, NewtonOptions().large_scene):
        system = RigidSystem(two_approaching(2, (40.0, 45.0)))
        opt = NewtonTrustRegion(system, NewtonOptions(large_scene=large_scene, trust_radius=1.0))
        opt.radius, opt.failed = 1.0, 1.5  # (as after a rejection at 1.5 Å)
        assert opt.step() and opt.last_step.trust and opt.last_step.rho > 0.75
        radii[opt.large] = opt.radius
    assert radii[False] == pytest.approx(2.0)
    assert radii[True] == pytest.approx(NewtonOptions().radius_memory * 1.5)


@pytest.mark.parametrize("dim", [2, 3])
def test_sparse_newton_reaches_verified_minima_and_keeps_the_dense_ones(dim):
    # sparse linear algebra (pinned translations, SuperLU) for the model, the subproblem and
    # J Jᵀ of the contacts.  Its first trust-region step is the best in a smaller ball (the
    # pinned coordinates' norm bounds the step's norm outside the translations), so it
    # predicts at most the dense step's decrease, and nearly as much.  Both methods end in
    # verified minima (not always the same one: the paths differ); started at the dense
    # method's minimum, the sparse one stays there.
    out = {}
    for sparse in (False, True):
        system = RigidSystem(scene(dim))
        opt = NewtonTrustRegion(system, NewtonOptions(sparse=sparse, sparse_contacts=0))
        assert opt.sparse == sparse
        opt.step()
        assert isinstance(opt.last_step, TrialStep)
        out[sparse, "pred"] = opt.last_step.pred
        res = opt.run(1e-5, 3000)
        assert res.converged and res.verified and res.min_eigenvalue > -1e-10, str(res)
        out[sparse] = (system.centres.copy(), system.rotations.copy(), res.energy)
    assert out[False, "pred"] <= out[True, "pred"] * (1 - 1e-9) <= 0.5 * out[False, "pred"]
    system = RigidSystem(scene(dim))
    system.accept(*out[False][:2])
    res = NewtonTrustRegion(system, NewtonOptions(sparse=True, sparse_contacts=0)).run(1e-5, 50)
    assert res.converged and res.nit <= 5
    assert res.energy == pytest.approx(out[False][2], rel=1e-10)


def pair_models(dim, model):
    """Pair A at 40 Å, pair B in the well (:func:`two_approaching`): the system, its reduced
    Hessian, and the model's with the keywords ``model(system)`` of RigidSystem.hessian, whose
    dense and sparse forms must agree; and the state's (Hessian terms, forces, arms)."""
    system = RigidSystem(two_approaching(dim, (40.0, 2.0)))
    _, f, hess = system.evaluate(hessian=True)
    arms = system.arms()
    h = system.hessian(hess, f, arms)
    model = model(system)
    hm = system.hessian(hess, f, arms, **model)
    hms = system.hessian(hess, f, arms, dense=False, **model).toarray()
    assert np.allclose(hms, hm, rtol=1e-12, atol=1e-12 * np.abs(hm).max())
    return system, h, hm, (hess, f, arms)


def fd_curvature(system, coordinate, step=0.05):
    """The energy's second derivative along one reduced coordinate, eV/Å² (central
    differences)."""
    e = np.zeros(system.ndof)
    e[coordinate] = 1.0
    energy = [system.evaluate(*system.moved(t * e))[0] for t in (-step, 0.0, step)]
    return (energy[0] - 2 * energy[1] + energy[2]) / step**2


@pytest.mark.parametrize("dim", [2, 3])
def test_the_approach_model_drops_only_the_negative_radial_curvature_of_far_pairs(dim):
    # pair A at 40 Å attracts (U'' < 0 along the line of centres), pair B sits in the well
    # (2 Å, U'' > 0): the approach model (convex_gap) differs from the Hessian only by
    # −U''_A on A's radial coordinates, U''_A measured by finite differences of the energy
    system, h, hc, (hess, f, arms) = pair_models(dim, lambda s: dict(convex_gap=s.contact_gap))
    x0, x1 = system.dof_ak[0, 0], system.dof_ak[1, 0]  # along A's line of centres
    upp = fd_curvature(system, x1)
    assert upp < -1e-4  # attracting from afar (−7.5e-4 eV/Å² at 40 Å)
    expect = np.zeros_like(h)
    expect[np.ix_([x0, x1], [x0, x1])] = -upp * np.array([[1.0, -1.0], [-1.0, 1.0]])
    assert np.allclose(hc - h, expect, rtol=1e-4, atol=1e-9 * np.abs(h).max())
    assert np.linalg.eigvalsh(hc - h).min() > -1e-9 * np.abs(h).max()  # a PSD change
    # beyond every pair's gap: the Hessian itself
    assert np.array_equal(system.hessian(hess, f, arms, convex_gap=1e9), h)


@pytest.mark.parametrize("dim", [2, 3])
def test_the_model_leaves_out_only_the_pairs_below_its_curvature_floor(dim):
    # pair A at 40 Å (|U'/r|, |U''| < 1e-3 eV/Å²) and pair B in the well (U'' ≈ 22 eV/Å²):
    # with drop = 1e-3 the model loses exactly A's block K_A = U'' n⊗n + U'/r (I − n⊗n),
    # U'' and U'/r measured by finite differences of the energy; B stays
    system, h, hd, (hess, f, arms) = pair_models(dim, lambda s: dict(drop=1e-3))
    # along A's line of centres (x), across it (y)
    upp = fd_curvature(system, system.dof_ak[1, 0])
    upr = fd_curvature(system, system.dof_ak[1, 1])
    assert -1e-3 < upp < -1e-4 and 0 < upr < 1e-3
    d = system.dim
    k_a = np.diag([upp, upr, upr][:d])
    expect = np.zeros_like(h)
    a, b = system.dof_ak[0, :d], system.dof_ak[1, :d]
    for r, c, sign in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
        expect[np.ix_(r, c)] = sign * k_a
    assert np.allclose(h - hd, expect, rtol=2e-3, atol=1e-9 * np.abs(h).max())
    assert np.array_equal(system.hessian(hess, f, arms, drop=1e-30), h)  # nothing that small


@pytest.mark.parametrize("dim", [2, 3])
def test_an_approach_step_lands_with_a_majorising_model(dim):
    # two attracting pairs far from the well: the approach model (a large scene's, while ‖g‖
    # > convex_approach) drops their negative radial curvature, so it overestimates the
    # energy along the step (the attraction is concave there): the actual change is below the
    # predicted one, ρ ≥ 1.  With the Hessian, μ must exceed pair A's negative curvature.
    out = {}
    for approach in (0.0, 1e-3):  # (‖g‖ = 0.02 eV/Å here)
        options = NewtonOptions(large_scene=0, convex_approach=approach, trust_radius=10.0)
        opt = NewtonTrustRegion(RigidSystem(two_approaching(dim, (40.0, 150.0))), options)
        assert opt.gradient_norm > 1e-3
        lam = np.linalg.eigvalsh(opt.model)
        assert opt.step()
        out[approach] = (lam, opt.last_step, opt.mu)
    (lam_h, _, mu_h), (lam_a, approach, mu_a) = out[0.0], out[1e-3]
    assert lam_h.min() < -1e-4 and lam_a.min() > -1e-12  # the radial curvature, dropped
    assert mu_h > -lam_h.min() and mu_a < mu_h
    assert approach.rho >= 1.0 and approach.accepted
    assert approach.pred < 0 and approach.actual <= approach.pred


@pytest.mark.parametrize("dim", [2, 3])
def test_the_approach_model_without_the_far_field_reaches_the_same_verified_minimum(dim):
    # model_curvature (a large scene's approach model leaves out the pairs with |U'/r|, |U''|
    # at most it): while ‖g‖ > convex_approach the model is the Hessian with the convex clip
    # and without those pairs; the end game's model is the whole Hessian again, and the
    # minimisation ends in the same verified minimum (both pairs in the well) as without it
    def options(floor):
        # (‖g‖ = 0.02 eV/Å at the start; pair A's curvatures ~1e-4, 1e-5 eV/Å²)
        return NewtonOptions(large_scene=0, convex_approach=1e-3, model_curvature=floor)

    system = RigidSystem(two_approaching(dim, (40.0, 150.0)))
    opt = NewtonTrustRegion(system, options(1e-3))
    _, f, hess = system.evaluate(hessian=True)
    arms = system.arms()
    expect = system.hessian(hess, f, arms, convex_gap=system.contact_gap, drop=1e-3)
    assert np.array_equal(opt.state.h, expect)
    assert np.abs(expect).max() == 0.0  # both pairs are far: no curvature left in the model
    energies = {}
    for floor in (1e-3, 0.0):
        atoms = two_approaching(dim, (40.0, 150.0))
        res = minimise(atoms, gtol=1e-6, options=options(floor))
        assert res.converged
        p = atoms.get_positions()
        gaps = [np.linalg.norm(p[1] - p[0]) - 2 * R, np.linalg.norm(p[3] - p[2]) - 2 * R]
        assert np.allclose(gaps, system.well_gap, atol=1e-4)
        energies[floor] = res.energy
    assert energies[1e-3] == pytest.approx(energies[0.0], rel=1e-10)
    # the end game's model: the whole Hessian (here at the minimum)
    end = RigidSystem(atoms)
    opt = NewtonTrustRegion(end, options(1e-3))
    assert opt.gradient_norm < 1e-3
    _, f, hess = end.evaluate(hessian=True)
    assert np.array_equal(opt.state.h, end.hessian(hess, f, end.arms()))
