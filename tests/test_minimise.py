"""Rigid-body minimisation: derivatives in rigid-body coordinates, convergence, safety."""
import sys

import numpy as np
import pytest
from ase import Atoms
from ase.io import read

from ase_vdwcomposite import (
    CompositeCalculator,
    OverlapError,
    RigidAggregates,
    RigidNewton,
    minimise,
)
from ase_vdwcomposite.build.simple import random_composite
from ase_vdwcomposite.rigid.minimise import (METHODS, trust_region_step,
                                             trust_region_step_cholesky)
from ase_vdwcomposite.rigid.contacts import Contacts
from ase_vdwcomposite.rigid.system import RigidSystem

R = 500.0
SIGMA = 3.4


def scene(dim, seed=1, sizes=(5, 3, 1, 4, 2), gap=3.0, fraction=None, pull=0.05):
    """Random aggregates (a single particle among them), wrapped into the cell; the first
    seed from ``seed`` on whose start has ‖g‖ > ``pull`` eV/Å (something to minimise)."""
    for s in range(seed, seed + 50):
        atoms = random_composite(list(sizes), radius=R,
                                 area_fraction=fraction or (0.35 if dim == 2 else 0.2),
                                 dim=dim, seed=s, min_gap=gap)
        atoms.wrap()
        RigidAggregates.attach(atoms)
        atoms.calc = CompositeCalculator(cutoff=3000.0)
        if reduced_gradient_norm(atoms) > pull:
            return atoms
    raise RuntimeError("no scene with a pull")


def reduced_gradient_norm(atoms, length=R):
    """‖g‖ from the calculator's atomic forces, independently of the minimiser's kernels."""
    con = next((c for c in atoms.constraints if isinstance(c, RigidAggregates)), None)
    con = RigidAggregates(atoms) if con is None else con
    d = con.dim
    f = atoms.get_forces(apply_constraint=False)[:, :d]
    force, torque = con.bodies.generalised_forces(f, con.arms(atoms))
    single = con.bodies.rotational_dof() == 0
    torque = np.where(single if d == 2 else single[:, None], 0.0, torque)
    return float(np.sqrt((force**2).sum() + (torque**2).sum() / length**2))


@pytest.mark.parametrize("dim", [2, 3])
def test_reduced_gradient_and_hessian_by_finite_differences(dim):
    atoms = scene(dim)
    system = RigidSystem(atoms)
    _, f, hess = system.evaluate(hessian=True)
    arms = system.arms()
    g = system.gradient(f, arms)
    h = system.hessian(hess, f, arms)
    hs = system.hessian(hess, f, arms, dense=False).toarray()
    assert np.allclose(h, hs, rtol=1e-12, atol=1e-12 * np.abs(h).max())
    assert np.allclose(h, h.T, atol=1e-10 * np.abs(h).max())

    def energy(q):
        return system.evaluate(*system.moved(q))[0]

    step = 1e-3
    n = system.ndof
    fd_g = np.array([(energy(step * e) - energy(-step * e)) / (2 * step) for e in np.eye(n)])
    assert np.allclose(g, fd_g, rtol=1e-6, atol=1e-7 * np.abs(g).max())
    rng = np.random.default_rng(0)
    for _ in range(6):  # directional second derivatives vᵀHw
        v, w = rng.normal(size=n), rng.normal(size=n)
        hh = 4e-3  # rotations of 8e-6 rad: larger steps see the wall's fourth derivative
        fd = (energy(hh * (v + w)) - energy(hh * (v - w)) - energy(hh * (w - v))
              + energy(-hh * (v + w))) / (4 * hh * hh)
        assert fd == pytest.approx(v @ h @ w, rel=1e-4, abs=1e-6 * np.abs(h).max())


def test_reduced_hessian_from_pairs_with_own_images_in_3d():
    # the pair kernels (dense, and COO for the sparse Hessian) sum per particle and per run of
    # partners in one aggregate: a rod
    # that sees its own periodic image (pairs within one aggregate's images), a bent body
    # and a single particle, against the reduction of the particle Hessian
    rod = [[x, 0.0, 0.0] for x in (0.0, 1000.0, 2000.0, 3000.0)]
    bent = [[1000.0, 1002.5, 0.0], [1000.0, 1002.5, 1000.0], [2000.0, 1002.5, 1000.0]]
    single = [[3000.0, -1002.2, 0.0]]  # contacts in the well: U'' ~ 20 eV/Å²
    atoms = Atoms("C8", positions=np.array(rod + bent + single) + 3000.0,
                  cell=[4500.0, 9000.0, 9000.0], pbc=True, tags=[0] * 4 + [1] * 3 + [2])
    atoms.info["radius"] = R
    atoms.calc = CompositeCalculator(cutoff=3000.0)
    system = RigidSystem(atoms)
    rng = np.random.default_rng(5)
    _, f, hess = system.evaluate(hessian=True)
    arms = system.arms()
    system.pivots = rng.normal(size=system.pivots.shape) * 300.0
    dense = system.hessian(hess, f, arms)
    sparse = system.hessian(hess, f, arms, dense=False).toarray()
    # the independent route: the particle Hessian (BSR), reduced block by block
    from ase_vdwcomposite.rigid.jacobian import rigid_hessian_coo
    (pair,) = hess
    bsr = pair.matrix(system.positions())
    levers = arms - system.pivots[system.bodies.agg_n]
    rows, cols, vals = rigid_hessian_coo(bsr.indptr, bsr.indices, bsr.data, arms,
                                         system.bodies.agg_n, system.dof_ak, system.length, f,
                                         True, levers)
    ref = np.zeros_like(dense)
    np.add.at(ref, (rows, cols), vals)
    assert np.abs(dense).max() > 1.0
    assert np.allclose(dense, ref, rtol=1e-12, atol=1e-12 * np.abs(dense).max())
    assert np.allclose(sparse, ref, rtol=1e-12, atol=1e-12 * np.abs(dense).max())


def test_trust_region_subproblem_is_exact_including_the_hard_case():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 6))
    h = a + a.T
    lam, vecs = np.linalg.eigh(h)
    g = rng.normal(size=6)
    for radius in (0.1, 1.0, 10.0):
        p, pred, _ = trust_region_step(lam, vecs, g, radius)
        assert np.linalg.norm(p) <= radius * (1 + 1e-6)
        assert pred == pytest.approx(g @ p + 0.5 * p @ h @ p)
        for _ in range(300):  # no point in the ball does better
            x = rng.normal(size=6)
            x *= radius * rng.uniform() ** (1 / 6) / np.linalg.norm(x)
            assert g @ x + 0.5 * x @ h @ x >= pred - 1e-9
    g_hard = vecs[:, 1:] @ rng.normal(size=5)  # orthogonal to the lowest eigenvector
    p, pred, on = trust_region_step(lam, vecs, g_hard, 10.0)
    assert on and np.linalg.norm(p) == pytest.approx(10.0, rel=1e-6)
    assert pred < g_hard @ (-g_hard) * 1e-3


@pytest.mark.parametrize("kind", ["definite", "indefinite", "hard", "near-hard"])
def test_sparse_subproblem_matches_the_eigendecomposition(kind):
    """The sparse Moré–Sorensen solver (SuperLU factorisations) gives the eigenbasis solver's
    step on a sparse matrix (a banded random one, shifted to be indefinite where asked)."""
    import scipy.sparse

    from ase_vdwcomposite.rigid.minimise import trust_region_step_sparse
    rng = np.random.default_rng(8)
    n = 60
    band = scipy.sparse.diags([rng.normal(size=n - k) for k in (1, 2, 7)], [1, 2, 7])
    h = (band + band.T).toarray() + np.diag(rng.uniform(4.0, 40.0, n))
    lam, vecs = np.linalg.eigh(h)
    if kind != "definite":
        h -= (lam[1] + 0.5 * (lam[2] - lam[1])) * np.eye(n)  # two negative eigenvalues
        lam, vecs = np.linalg.eigh(h)
        assert lam[1] < 0 < lam[2]
    g = rng.normal(size=n)
    if kind in ("hard", "near-hard"):
        g -= vecs[:, 0] * (vecs[:, 0] @ g) * (1.0 if kind == "hard" else 1 - 1e-7)
    hs = scipy.sparse.csc_matrix(h)
    for radius, mu0 in [(r, m) for r in (1e-3, 0.05, 0.5, 5.0, 500.0) for m in (None, 7.0)]:
        ref_p, ref_pred, ref_on = trust_region_step(lam, vecs, g, radius)
        p, pred, on = trust_region_step_sparse(hs, g, radius, rtol=1e-6, mu0=mu0)
        assert pred == pytest.approx(g @ p + 0.5 * p @ h @ p, rel=1e-12)
        # (no eigenvalue brackets μ here: near the hard case ‖p(μ)‖ to 1e-6 leaves ~1e-6 in
        # the model value)
        assert pred == pytest.approx(ref_pred, rel=1e-5), (kind, radius)
        assert np.linalg.norm(p) <= radius * (1 + 1e-6)
        assert on == ref_on, (kind, radius)


@pytest.mark.parametrize("single", [False, True])
@pytest.mark.parametrize("kind", ["definite", "indefinite", "hard", "near-hard"])
def test_cholesky_subproblem_matches_the_eigendecomposition(kind, single):
    """The Moré–Sorensen solver gives the exact step of the eigenbasis solver: same model
    value to 1e-6 relative, ‖p‖ on the boundary, in every case the Newton minimiser meets —
    with single-precision factorisations too (each step refined once in double)."""
    rng = np.random.default_rng(7)
    n = 40
    vecs = np.linalg.qr(rng.normal(size=(n, n)))[0]
    lam = np.sort(rng.uniform(0.1, 100.0, n))
    if kind != "definite":
        lam[:3] = [-5.0, -1.0, 0.3]
    h = (vecs * lam) @ vecs.T
    g = rng.normal(size=n)
    if kind in ("hard", "near-hard"):
        g -= vecs[:, 0] * (vecs[:, 0] @ g) * (1.0 if kind == "hard" else 1 - 1e-7)
    for radius, mu0 in [(r, m) for r in (1e-3, 0.05, 0.5, 5.0, 500.0)
                        for m in (None, 7.0, 0.5, 1e3, 1e-3)]:  # warm starts: definite or
        # not, and one whose ladder stays below −λ₁ (the climb on)
        ref_p, ref_pred, ref_on = trust_region_step(lam, vecs, g, radius)
        p, pred, on = trust_region_step_cholesky(h, g, radius, mu0=mu0, single=single)
        assert pred == pytest.approx(g @ p + 0.5 * p @ h @ p, rel=1e-12)
        assert pred <= ref_pred + 1e-6 * abs(ref_pred), (kind, radius)
        assert pred == pytest.approx(ref_pred, rel=1e-6), (kind, radius)
        assert np.linalg.norm(p) <= radius * (1 + 1e-6)
        assert on == ref_on, (kind, radius)
        if on:
            assert np.linalg.norm(p) == pytest.approx(radius, rel=1e-6)


def _recording_solve(h, g):
    """solve(μ) → (factor or None, p(μ)) of H + μI, recording every μ it is asked for."""
    asked = []

    def solve(mu):
        asked.append(mu)
        if np.linalg.eigvalsh(h + mu * np.eye(len(h)))[0] <= 0:
            return None, None
        return ("factor", mu), -np.linalg.solve(h + mu * np.eye(len(h)), g)
    return solve, asked


def _indefinite_model(hard=False):
    """(H, g, λ, V) with λ₁ = −5 (n = 40); ``hard``: g ⟂ the lowest eigenvector."""
    rng = np.random.default_rng(7)
    n = 40
    vecs = np.linalg.qr(rng.normal(size=(n, n)))[0]
    lam = np.sort(rng.uniform(0.1, 100.0, n))
    lam[:3] = [-5.0, -1.0, 0.3]
    g = rng.normal(size=n)
    if hard:
        g -= vecs[:, 0] * (vecs[:, 0] @ g)
    return (vecs * lam) @ vecs.T, g, lam, vecs


def test_a_warm_start_far_below_the_lowest_eigenvalue_climbs_instead_of_an_eigenpair(monkeypatch):
    """μ₀ = 1e-3 with −λ₁ = 5: the ladder (≤ 16 μ₀) stays below −λ₁, and the subproblem climbs
    on by 4× to a definite factor instead of computing the lowest eigenpair (~0.1 s at
    n = 1 200); its step is the eigenbasis solver's.  A cold start still asks for it."""
    import importlib
    m = importlib.import_module("ase_vdwcomposite.rigid.minimise")
    h, g, lam, vecs = _indefinite_model()
    calls = []
    eigenpair = m._lowest_eigenpair
    monkeypatch.setattr(m, "_lowest_eigenpair", lambda a: calls.append(1) or eigenpair(a))
    for mu0 in (1e-3, None):
        calls.clear()
        p, pred, on = m.trust_region_step_cholesky(h, g, 0.05, mu0=mu0)
        ref_p, ref_pred, _ = trust_region_step(lam, vecs, g, 0.05)
        assert pred == pytest.approx(ref_pred, rel=1e-6) and on
        assert len(calls) == (0 if mu0 else 1)


def test_the_hard_case_met_from_a_warm_start_restarts_in_single_precision(monkeypatch):
    """The hard case (g ⟂ the lowest eigenvector) met from a warm start restarts cold; in
    single precision that restart factorises in single too: double only for the Newton step's
    check at μ = 0 (it had fallen back to double for every factorisation)."""
    import importlib
    m = importlib.import_module("ase_vdwcomposite.rigid.minimise")
    h, g, lam, vecs = _indefinite_model(hard=True)
    doubles = []
    potrf = m._POTRF
    monkeypatch.setattr(m, "_POTRF", lambda *a, **k: doubles.append(
        sys._getframe(1).f_locals.get("mu")) or potrf(*a, **k))
    for mu0 in (7.0, 1e-3):
        doubles.clear()
        p, pred, on = m.trust_region_step_cholesky(h, g, 5.0, mu0=mu0, single=True)
        assert pred == pytest.approx(trust_region_step(lam, vecs, g, 5.0)[1], rel=1e-6) and on
        assert doubles == [0.0]


@pytest.mark.parametrize("definite", [False, True])
def test_a_warm_start_beyond_the_radius_skips_the_newton_factorisation(definite):
    """A warm start μ₀ whose step reaches beyond Δ puts μ* > μ₀ > 0, so the Newton step (μ = 0)
    is never factorised; one inside Δ still asks for it, and returns it where it is interior;
    a warm start that is not definite climbs the ladder and marks H indefinite."""
    from ase_vdwcomposite.rigid.minimise import MU_LADDER, _warm_start
    rng = np.random.default_rng(5)
    n = 30
    vecs = np.linalg.qr(rng.normal(size=(n, n)))[0]
    lam = np.geomspace(0.1, 50.0, n)
    if not definite:
        lam[:2] = [-2.0, -0.5]
    h = (vecs * lam) @ vecs.T
    g = rng.normal(size=n)

    def done(p, boundary, mu):
        return ("done", boundary, mu)

    def norm(mu):
        return np.linalg.norm(np.linalg.solve(h + mu * np.eye(n), g))

    mu0 = 3.0
    for radius, skips in ((0.5 * norm(mu0), True), (2.0 * norm(mu0), False)):
        solve, asked = _recording_solve(h, g)
        info, last = {}, [None]
        factor, p, mu, lo = _warm_start(solve, mu0, radius, MU_LADDER, last, done, info)
        assert (0.0 not in asked) == skips
        if skips:
            assert asked == [mu0] and factor == ("factor", mu0) and lo == 0.0
            assert info["indefinite"] is None  # (not tested)
        else:
            assert info["indefinite"] == (not definite)
            if definite and norm(0.0) <= radius:
                assert factor == ("done", False, 0.0) and p is None
            else:  # on from the warm start's factor, μ* in [0, μ₀]
                assert factor == ("factor", mu0) and mu == mu0 and lo == 0.0
    # a small scene's order (newton_first): μ = 0 always first, the warm start only after it
    # failed
    solve, asked = _recording_solve(h, g)
    info = {}
    _warm_start(solve, mu0, 0.5 * norm(mu0), MU_LADDER, [None], done, info, newton_first=True)
    assert asked == ([0.0] if definite else [0.0, mu0])
    assert info["indefinite"] == (not definite)
    if not definite:  # below −λ₁ = 2: the ladder climbs, and μ = 0 is never tried
        solve, asked = _recording_solve(h, g)
        info = {}
        factor, p, mu, lo = _warm_start(solve, 1.0, 1e-3, MU_LADDER, [None], done, info)
        assert asked == [1.0, 1.5, 2.25] and factor == ("factor", 2.25) and lo == 1.5
        assert info["indefinite"] is True


@pytest.mark.parametrize("kind", ["definite", "indefinite"])
def test_the_warm_multiplier_after_a_rejection_lands_in_the_subproblems_tolerance(kind):
    """After a rejected step only Δ changes: one secular Newton step from the last μ with the
    last factorisation puts ‖p(μ)‖ within SUBPROBLEM_RTOL of Δ for Δ/4 (a rejection) … 2Δ (a
    growth) where μ dominates the small eigenvalues, so the subproblem needs one
    factorisation, not the ladder's several; elsewhere it is still closer than the last μ."""
    from types import SimpleNamespace

    from ase_vdwcomposite.rigid.minimise import SUBPROBLEM_RTOL, NewtonTrustRegion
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

    for mu_old in (0.3, 0.5, 5.0, 50.0):
        radius_old = np.linalg.norm(step(mu_old))
        for factor in (0.25, 0.5, 2.0, 4.0):
            state = SimpleNamespace(mu=mu_old, radius=factor * radius_old,
                                    _mu_solve=lambda b, m=mu_old: np.linalg.solve(
                                        h + m * np.eye(n), b))
            guess = NewtonTrustRegion._warm_mu(state, g)
            if guess <= -lam[0]:  # (a growth ×4 near the pole may overshoot: the ladder's)
                assert factor == 4.0 and mu_old < 1.0
                continue
            ratio = np.linalg.norm(step(guess)) / state.radius
            assert abs(np.log(ratio)) < abs(np.log(factor)), (mu_old, factor)  # closer
            if factor <= 2.0 and (mu_old >= 5.0 or kind == "definite"):  # (μ dominates)
                assert 1.0 - SUBPROBLEM_RTOL <= ratio <= 1.0 + SUBPROBLEM_RTOL, (mu_old, factor)
    state = SimpleNamespace(mu=None, radius=1.0, _mu_solve=None)
    assert NewtonTrustRegion._warm_mu(state, g) is None  # nothing to start from

@pytest.mark.parametrize("kind", ["definite", "indefinite"])
def test_the_secular_iteration_falls_by_orders_of_magnitude_in_a_few_factorisations(kind):
    """From μ₀ = 10 down to μ* = 1e-2 … 1.2e-3 (eigenvalues 1e-4 … 1e2, or one of −1e-3: μ*
    just above −λ₁): Newton from above overshoots below the bracket, and the safeguard
    (``_inside``) falls geometrically: 1–3 factorisations, 1–9 with −λ₁ near μ*, where the
    midpoint took 8–16; the step ends on the radius either way."""
    from ase_vdwcomposite.rigid.minimise import _secular_newton
    rng = np.random.default_rng(2)
    n = 30
    vecs = np.linalg.qr(rng.normal(size=(n, n)))[0]
    lam = np.geomspace(1e-4, 1e2, n)
    if kind == "indefinite":
        lam[0] = -1e-3
    h = (vecs * lam) @ vecs.T
    g = rng.normal(size=n)
    for target, most in ((1e-2, 2), (3e-3, 4), (1.2e-3, 9)):
        radius = np.linalg.norm(np.linalg.solve(h + target * np.eye(n), g))
        solve, asked = _recording_solve(h, g)
        factor, p = solve(10.0)

        def qnorm(factor, p):
            return np.sqrt(p @ np.linalg.solve(h + factor[1] * np.eye(n), p))
        out = _secular_newton(solve, qnorm, factor, p, 10.0, 0.0, 10.0 + np.linalg.norm(g) / radius,
                              radius, 0.1, 50, 100.0, lambda p, b, mu: ("done", p, mu),
                              lambda p, mu: ("hard", p, mu))
        assert out[0] == "done" and abs(np.linalg.norm(out[1]) / radius - 1.0) <= 0.1
        assert len(asked) - 1 <= most, (target, asked)


def test_single_precision_newton_steps_stay_accurate_when_ill_conditioned():
    # eigenvalues 1e-2 or 1e-6 … 1e4 eV/Å² (a floppy mode beside stiff contacts): the second
    # is beyond what a single-precision factorisation resolves (it may even fail on a definite
    # H), so the step is redone in double — the interior Newton step either way
    rng = np.random.default_rng(3)
    n = 120
    vecs = np.linalg.qr(rng.normal(size=(n, n)))[0]
    for low in (1e-2, 1e-6):
        h = (vecs * np.geomspace(low, 1e4, n)) @ vecs.T
        g = rng.normal(size=n)
        out = {}
        for single in (False, True):
            info = {}
            p, _, on = trust_region_step_cholesky(h, g, 1e12, single=single, info=info)
            out[single] = p
            assert not on and not info["indefinite"] and info["mu"] == 0.0
        assert np.linalg.norm(out[True] - out[False]) <= 1e-4 * np.linalg.norm(out[False])
        if low > 1e-6:
            assert np.linalg.norm(g + h @ out[True]) <= 1e-4 * np.linalg.norm(g)
            y = info["solve"](g)  # the landings' unrefined single-precision solve: close
            assert np.linalg.norm(h @ y - g) <= 0.05 * np.linalg.norm(g)


@pytest.mark.parametrize("method", [pytest.param(m, marks=pytest.mark.slow)
                                    if m == "trust-exact" else m for m in METHODS])
@pytest.mark.parametrize("dim", [2, 3])
def test_methods_converge_and_report_true_gradient_norm(method, dim):
    atoms = scene(dim)
    res = minimise(atoms, gtol=1e-3, method=method, maxiter=3000)
    assert res.converged and res.status == "converged", str(res)
    assert res.gradient_norm <= 1e-3
    assert reduced_gradient_norm(atoms) == pytest.approx(res.gradient_norm, rel=1e-6, abs=1e-9)
    assert res.energy == pytest.approx(atoms.get_potential_energy(), rel=1e-12)
    # (a trial whose curved end point is not provably safe is rejected unevaluated)
    assert res.min_gap > 0 and res.nfev > len(res.history) > 0 and res.nit > 0
    # the atoms stay rigid aggregates: the constraint still fits exactly
    con = atoms.constraints[0]
    assert con.bodies.fit(con._unwrapped(atoms))[2].max() < 1e-8


@pytest.mark.parametrize("dim", [2, 3])
def test_sparse_newton_reaches_verified_minima_and_keeps_the_dense_ones(dim, monkeypatch):
    # sparse linear algebra (pinned translations, SuperLU) for the model, the subproblem and
    # J Jᵀ of the contacts.  Its first trust-region step is the best in a smaller ball (the
    # pinned coordinates' norm bounds the step's norm outside the translations), so it
    # predicts at most the dense step's decrease, and nearly as much.  Both methods end in
    # verified minima (not always the same one: the paths differ); started at the dense
    # method's minimum, the sparse one stays there.
    from ase_vdwcomposite.rigid import contacts as contacts_module
    from ase_vdwcomposite.rigid.minimise import NewtonTrustRegion
    monkeypatch.setattr(contacts_module, "SPARSE_CONTACTS", 0)
    out = {}
    for sparse in (False, True):
        system = RigidSystem(scene(dim))
        opt = NewtonTrustRegion(system, sparse=sparse)
        assert opt.sparse == sparse
        opt.step()
        out[sparse, "pred"] = opt.last_step["pred"]
        res = opt.run(1e-5, 3000)
        assert res.converged and res.verified and res.min_eigenvalue > -1e-10, str(res)
        out[sparse] = (system.centres.copy(), system.rotations.copy(), res.energy)
    assert out[False, "pred"] <= out[True, "pred"] * (1 - 1e-9) <= 0.5 * out[False, "pred"]
    system = RigidSystem(scene(dim))
    system.accept(*out[False][:2])
    res = NewtonTrustRegion(system, sparse=True).run(1e-5, 50)
    assert res.converged and res.nit <= 5
    assert res.energy == pytest.approx(out[False][2], rel=1e-10)


def test_sparse_contact_factor_equals_the_dense_one(monkeypatch):
    from ase_vdwcomposite.rigid import contacts as contacts_module
    from test_contacts import redundant_rows, touching
    for system in (RigidSystem(touching(3)), redundant_rows()):
        _, f, _ = system.evaluate()
        g = system.gradient(f, system.arms())
        out = {}
        monkeypatch.setattr(contacts_module, "PROJECT_KRYLOV", 0.0)  # (the factors compared)
        for limit in (10**9, 0):
            monkeypatch.setattr(contacts_module, "SPARSE_CONTACTS", limit)
            contacts = Contacts(system, system.centres, system.rotations, system.contact_gap)
            w = contacts.forces(g)
            p = np.random.default_rng(2).normal(size=system.ndof)
            pose = contacts.project((system.centres, system.rotations), p, system.moved(p))
            out[limit] = (w, pose[0], pose[2])
        assert len(contacts) >= 2
        # (redundant contacts: J Jᵀ + εI amplifies rounding along its null space to ~1e-6)
        assert np.allclose(out[0][0], out[10**9][0], rtol=0, atol=1e-5 * np.abs(w).max())
        assert np.allclose(out[0][1], out[10**9][1], rtol=0, atol=1e-7)


def _counted_projection(monkeypatch, scale, **settings):
    """Project a random step of ``scale`` on the 3-aggregate contact scene with a sparse J Jᵀ
    and the ``contacts`` module ``settings``: (factorisations, largest residual Å, positions)."""
    from ase_vdwcomposite.rigid import contacts as contacts_module
    from test_contacts import touching
    monkeypatch.setattr(contacts_module, "SPARSE_CONTACTS", 0)
    for name, value in settings.items():
        monkeypatch.setattr(contacts_module, name, value)
    system = RigidSystem(touching(3))
    contacts = Contacts(system, system.centres, system.rotations, system.contact_gap)
    assert len(contacts) > 10
    calls = []
    factor = contacts._normal_factor
    monkeypatch.setattr(contacts, "_normal_factor", lambda *a: calls.append(1) or factor(*a))
    p = scale * np.random.default_rng(2).normal(size=system.ndof)
    centres, rotations, worst = contacts.project((system.centres, system.rotations), p,
                                                 system.moved(p))
    return len(calls), worst, system.positions(centres, rotations)


def test_sparse_projection_keeps_its_factor_while_the_chord_iteration_converges(monkeypatch):
    # a sparse J Jᵀ costs ~50 solves to factorise: the projection refactorises only when a
    # chord step shrinks the residual by less than CHORD_RATE, and reaches the same tolerance
    from ase_vdwcomposite.rigid import contacts as contacts_module
    rate = contacts_module.CHORD_RATE
    for scale in (0.3, 3.0):
        plain, plain_res, _ = _counted_projection(monkeypatch, scale, PROJECT_KRYLOV=0.0,
                                                  CHORD_RATE=0.0)
        chord, chord_res, _ = _counted_projection(monkeypatch, scale, PROJECT_KRYLOV=0.0,
                                                  CHORD_RATE=rate)
        assert chord < plain
        assert chord_res <= contacts_module.PROJECT_TOLERANCE and plain_res <= 1e-8


def test_the_krylov_projection_reaches_the_refactorised_gauss_newton_pose(monkeypatch):
    # a sparse projection's corrections by conjugate gradients, preconditioned by the start's
    # factor: the same end point as Gauss–Newton with a factorisation at every iterate, to the
    # projection's tolerance, and no factorisation but the start's
    from ase_vdwcomposite.rigid import contacts as contacts_module
    krylov = contacts_module.PROJECT_KRYLOV
    for scale in (0.3, 3.0):
        n_gn, res_gn, pos_gn = _counted_projection(monkeypatch, scale, PROJECT_KRYLOV=0.0,
                                                   CHORD_RATE=0.0)
        n_cg, res_cg, pos_cg = _counted_projection(monkeypatch, scale, PROJECT_KRYLOV=krylov,
                                                   CHORD_RATE=0.0)
        assert n_cg == 1 < n_gn  # (the start's factor only)
        assert res_cg <= contacts_module.PROJECT_TOLERANCE and res_gn <= 1e-8
        # (the same end point: up to ~1e-5 Å where conjugate gradients stop short along
        # nearly redundant contacts, a thirty-thousandth of the well's width)
        assert np.abs(pos_cg - pos_gn).max() <= 1e-4


def test_no_accepted_step_overlaps_or_passes_through():
    # a particle pulled toward a 5-particle aggregate from far: long steps are tempting
    pos = np.array([[0, 0, 0], [1000, 0, 0], [2000, 0, 0], [1000, 1000, 0], [1000, -1000, 0],
                    [1000, 2100, 0]], float)
    atoms = Atoms("C6", positions=pos, cell=[20000, 20000, 1000], pbc=(1, 1, 0),
                  tags=[0, 0, 0, 0, 0, 1])
    atoms.info["radius"] = R
    atoms.calc = CompositeCalculator(cutoff=6000.0)
    seen = []

    def watch(system, res):
        p = system.positions()
        seen.append((p[5, 1] - p[3, 1], np.linalg.norm(p[:5] - p[5], axis=1).min()))

    for method in ("newton", "trust-exact"):
        seen.clear()
        start = atoms.copy()
        start.calc = CompositeCalculator(cutoff=6000.0)
        res = minimise(start, gtol=1e-5,
                       method=method, callback=watch, max_trust_radius=5000.0)
        assert res.converged, str(res)
        dy = np.array(seen)
        assert (dy[:, 0] > 0).all()  # stayed on its side of the aggregate
        assert (dy[:, 1] > 2 * R).all()  # never overlapped
        assert dy[-1, 1] - 2 * R == pytest.approx(1.9304, abs=0.05)  # in the well


def two_approaching(dim, gaps=(40.0, 45.0)):
    """Two pairs of single particles at surface gaps ``gaps`` (Å), each pulled together,
    8 000 Å apart (beyond the 6 000 Å cutoff: independent)."""
    pos = np.array([[0, 0, 0], [2 * R + gaps[0], 0, 0], [0, 8000, 0], [2 * R + gaps[1], 8000, 0]],
                   float) + 500.0
    atoms = Atoms("C4", positions=pos, cell=[20000, 20000, 20000 if dim == 3 else 1000],
                  pbc=(1, 1, dim == 3), tags=[0, 1, 2, 3])
    atoms.info["radius"] = R
    atoms.calc = CompositeCalculator(cutoff=6000.0)
    return atoms


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("start", [(40.0, 45.0), (2.5, 2.7)])
def test_a_newton_step_lands_every_approaching_pair_it_reaches(dim, start):
    # the plain step stops where the first pair reaches the well's minimum; a landing step
    # lands the second one in the same step (and both sit at the well's gap, not beyond) —
    # pairs approaching from afar, and contacts in the well's outer part (2.5, 2.7 Å)
    from ase_vdwcomposite.rigid.minimise import NewtonTrustRegion
    gaps = {}
    for landings in (0, 8):
        system = RigidSystem(two_approaching(dim, start))
        opt = NewtonTrustRegion(system, radius=1000.0, landings=landings)
        assert opt.step()
        p = system.positions()
        gaps[landings] = np.sort([np.linalg.norm(p[1] - p[0]) - 2 * R,
                                  np.linalg.norm(p[3] - p[2]) - 2 * R])
        assert opt.last_step["landed"] == (2 if landings else 0)
    well = RigidSystem(two_approaching(dim, start)).well_gap
    assert gaps[0][0] == pytest.approx(well, abs=1e-6)
    assert gaps[0][1] > well + 0.2 * (min(start) - well)
    assert gaps[8] == pytest.approx([well, well], abs=1e-6)


def plain_model(monkeypatch, mod):
    """The subproblem of the Hessian in the ball ‖p‖ ≤ Δ, also in a large scene: the landing
    tests need pair A's negative curvature to set μ (the approach model has none)."""
    monkeypatch.setattr(mod, "CONVEX_APPROACH", 0.0)
    monkeypatch.setattr(mod, "SCALED_TRUST", 0.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_landed_step_lowers_mu_onto_the_trust_radius(dim, monkeypatch):
    # pair A (40 Å) sets the subproblem's μ; once it lands, that μ leaves pair B (150 Å) a
    # step far inside the radius.  Lowering μ for the constrained problem fills the radius.
    import importlib
    from ase_vdwcomposite.rigid.minimise import NewtonTrustRegion
    mod = importlib.import_module("ase_vdwcomposite.rigid.minimise")
    plain_model(monkeypatch, mod)
    out = {}
    for resolves, large in ((0, 0), (4, 0), (4, mod.LARGE_SCENE)):
        monkeypatch.setattr(mod, "LANDING_RESOLVES", resolves)
        monkeypatch.setattr(mod, "LARGE_SCENE", large)  # (8 or 12 coordinates: small)
        system = RigidSystem(two_approaching(dim, (40.0, 150.0)))
        opt = NewtonTrustRegion(system, radius=30.0)
        assert opt.step()
        p = system.positions()
        out[resolves, large > 0] = (opt.last_step, np.linalg.norm(p[1] - p[0]) - 2 * R,
                                    np.linalg.norm(p[3] - p[2]) - 2 * R, opt.radius)
    well = RigidSystem(two_approaching(dim)).well_gap
    for last, gap_a, gap_b, radius in out.values():
        assert last["landed"] == 1
        assert gap_a == pytest.approx(well, abs=1e-6)  # A lands in all
    plain, lowered, small = out[0, False], out[4, False], out[4, True]
    # a small scene: off (the large ones factorise in single precision: 1e-8 apart)
    assert small[0]["norm"] == pytest.approx(plain[0]["norm"], rel=1e-6)
    assert small[2] == pytest.approx(plain[2], rel=1e-6)
    assert plain[0]["norm"] < 0.95 * 30.0 and not plain[0]["trust"]
    assert lowered[0]["norm"] >= 0.9 * 30.0 and lowered[0]["trust"]  # on the boundary
    assert lowered[0]["pred"] < plain[0]["pred"]
    assert 150.0 - lowered[2] > 5 * (150.0 - plain[2])  # B moves several times farther
    assert lowered[3] > 30.0  # an accepted boundary step: the radius grows


@pytest.mark.parametrize("dim", [2, 3])
def test_a_landed_pair_a_hair_short_of_alpha_one_still_lowers_mu(dim, monkeypatch):
    # in a real scene the landed pair's path is not linear: the step bound stops it at
    # α = 1 − 1e-9 instead of 1.  That is rounding, and μ is lowered all the same (with
    # LANDED_ROUNDING = 0, stop 23's rule, it ended the landing inside the radius)
    import importlib
    from ase_vdwcomposite.rigid.minimise import NewtonTrustRegion
    mod = importlib.import_module("ase_vdwcomposite.rigid.minimise")
    monkeypatch.setattr(mod, "LARGE_SCENE", 0)
    plain_model(monkeypatch, mod)
    out = {}
    for rounding in (0.0, mod.LANDED_ROUNDING):
        monkeypatch.setattr(mod, "LANDED_ROUNDING", rounding)
        system = RigidSystem(two_approaching(dim, (40.0, 150.0)))
        bound, cuts = system.step_bound, []

        def hair_short(q, *args, landed=None, _bound=bound, _system=system, **kw):
            alpha, gmin = _bound(q, *args, landed=landed, **kw)
            if landed is not None and landed.any() and alpha >= 1.0:
                _system.bound_limit = int(np.flatnonzero(landed)[0])
                cuts.append(alpha)
                return 1.0 - 1e-9, gmin
            return alpha, gmin

        system.step_bound = hair_short
        opt = NewtonTrustRegion(system, radius=30.0)
        assert opt.step()
        assert cuts  # the landed pair did limit the step
        p = system.positions()
        out[rounding] = (opt.last_step, np.linalg.norm(p[3] - p[2]) - 2 * R)
    well = RigidSystem(two_approaching(dim)).well_gap
    (old, gap_old), (new, gap_new) = out[0.0], out[mod.LANDED_ROUNDING]
    assert old["landed"] == new["landed"] == 1
    assert old["norm"] < 0.95 * 30.0
    assert new["norm"] >= 0.9 * 30.0 * (1.0 - 1e-9)
    assert new["trust"] and not old["trust"]  # a boundary step: the radius may grow
    assert old["landing_end"] == "landed pair" and new["landing_end"] == "on the radius"
    assert new["pred"] < old["pred"]
    assert 150.0 - gap_new > 5 * (150.0 - gap_old) and gap_new > well  # B moves farther


@pytest.mark.parametrize("dim", [2, 3])
def test_a_lowered_mu_whose_step_a_landed_pair_cuts_backs_up(dim, monkeypatch):
    # a landed pair whose path curves cuts long steps (here: beyond 26.95 Å, to α = 0.5; the
    # first landed step is 26.92 Å, lowering μ lengthens it towards the 30 Å radius): the
    # lowered μ backs up (bisection) to the longest step it does not cut
    import importlib
    from ase_vdwcomposite.rigid.minimise import NewtonTrustRegion
    mod = importlib.import_module("ase_vdwcomposite.rigid.minimise")
    monkeypatch.setattr(mod, "LARGE_SCENE", 0)
    plain_model(monkeypatch, mod)
    system = RigidSystem(two_approaching(dim, (40.0, 150.0)))
    bound, cut, uncut = system.step_bound, [], []

    def curving(q, *args, landed=None, **kw):
        alpha, gmin = bound(q, *args, landed=landed, **kw)
        if landed is not None and landed.any() and alpha >= 1.0:
            if np.linalg.norm(q) <= 26.95:
                uncut.append(np.linalg.norm(q))
            else:
                system.bound_limit = int(np.flatnonzero(landed)[0])
                cut.append(np.linalg.norm(q))
                return 0.5, gmin
        return alpha, gmin

    system.step_bound = curving
    opt = NewtonTrustRegion(system, radius=30.0)
    assert opt.step()
    assert opt.last_step["alpha"] == 1.0 and opt.last_step["landed"] == 1
    assert len(uncut) >= 3 and cut  # lowered, cut, backed up
    assert opt.last_step["norm"] == pytest.approx(max(uncut), rel=1e-12)
    assert max(uncut) > uncut[0]
    assert min(cut) > max(uncut)


def test_the_trust_radius_remembers_a_rejected_length():
    from ase_vdwcomposite.rigid.minimise import RADIUS_MEMORY, RADIUS_RELAX, next_radius
    r, failed = next_radius(4.0, 4.0, 0.9, True)
    assert (r, failed) == (8.0, np.inf)  # plain doubling
    r, failed = next_radius(16.0, 16.0, -2.0, True, failed)  # rejected at 16 Å
    assert (r, failed) == (4.0, 16.0)
    r, failed = next_radius(r, r, 1.0, True, failed)
    assert r == 8.0  # 2Δ is below the cap
    r, failed = next_radius(r, r, 1.0, True, failed)
    assert r == pytest.approx(RADIUS_MEMORY * 16.0)  # capped short of the rejected length
    r2, failed2 = next_radius(r, r, 1.0, True, failed)  # held at the cap: the memory relaxes
    assert failed2 == pytest.approx(16.0 * RADIUS_RELAX)
    assert r2 == pytest.approx(RADIUS_MEMORY * 16.0 * RADIUS_RELAX)
    assert next_radius(r, r, 0.5, True, failed) == (r, failed)  # neither grows nor shrinks
    assert next_radius(r, r, 1.0, False, failed) == (r, failed)  # interior: unchanged
    assert next_radius(r, 2.0, 0.1, True, failed) == (0.5, failed)  # poor but accepted
    assert next_radius(4.0, 4.0, 0.9, True, max_radius=5.0)[0] == 5.0


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("sparse", [False, True])
def test_a_contact_that_limits_a_step_closes_by_its_budget_and_the_rest_goes_on(dim, sparse,
                                                                               monkeypatch):
    # two contacts in the well's inner part (2.0, 2.1 Å; its minimum 1.93 Å, outer part from
    # 2.14 Å) under loads that press each pair together, one twice as hard: the plain rule
    # cuts the whole step where the first reaches its budget (fraction × gap), so the other
    # closes less; with BUDGET_CONTACTS each closes by its own budget in the same step, uncut
    # (dense and sparse subproblems: the landing's rows and solves differ)
    import importlib
    from ase_vdwcomposite.rigid.minimise import NewtonTrustRegion
    mod = importlib.import_module("ase_vdwcomposite.rigid.minimise")
    start = np.array([2.0, 2.1])
    out = {}
    for budget in (False, True):
        monkeypatch.setattr(mod, "BUDGET_CONTACTS", budget)
        system = RigidSystem(two_approaching(dim, tuple(start)))
        opt = NewtonTrustRegion(system, radius=2.0, sparse=sparse)
        push = np.zeros((4, dim))
        push[:, 0] = [200.0, -200.0, 100.0, -100.0]  # eV/Å: each pair pressed together
        opt.g = opt.g + system.gradient(push, system.arms())  # (the load's energy gradient)
        seen = []
        evaluate = system.evaluate

        def watch(centres=None, rotations=None, hessian=False):
            seen.append(system.positions(centres, rotations))
            return evaluate(centres, rotations, hessian)
        system.evaluate = watch
        opt.step()
        p = seen[-1]
        gaps = np.array([np.linalg.norm(p[1] - p[0]), np.linalg.norm(p[3] - p[2])]) - 2 * R
        out[budget] = (opt.last_step, start - gaps)
    budgets = opt.fraction * start
    (plain, closed0), (new, closed1) = out[False], out[True]
    assert plain["alpha"] < 1.0 and plain["landing_end"] == "contact"
    assert (closed0 / budgets).max() == pytest.approx(1.0, abs=1e-6)
    assert (closed0 / budgets).min() < 0.99  # the other pair was cut short (0.53; sparse 0.96)
    assert new["alpha"] == pytest.approx(1.0, abs=1e-6) and new["landed"] == 2
    assert closed1 == pytest.approx(budgets, rel=1e-5)  # each by its own budget
    assert new["pred"] < plain["pred"]


def test_landings_must_be_a_count():
    from ase_vdwcomposite.rigid.minimise import NewtonTrustRegion
    for bad in (-1, 2.5):
        with pytest.raises(ValueError, match="landings"):
            NewtonTrustRegion(RigidSystem(two_approaching(2)), landings=bad)


def test_overlapping_start_is_an_error_before_any_work():
    pos = np.array([[0, 0, 0], [999.0, 0, 0]])
    atoms = Atoms("C2", positions=pos, cell=[9000, 9000, 1000], pbc=(1, 1, 0), tags=[0, 1])
    atoms.info["radius"] = R
    atoms.calc = CompositeCalculator(cutoff=3000.0)
    with pytest.raises(OverlapError, match="atoms 0 and 1"):
        minimise(atoms)


@pytest.mark.parametrize("case", ["near contact", "far apart", "straddling", "thin cell"])
def test_hard_starts_converge(case):
    if case == "near contact":
        atoms = scene(2, gap=1e-3 * SIGMA, seed=4)
    elif case == "far apart":
        atoms = scene(2, gap=1000.0, seed=5, fraction=0.1, pull=1e-6)
    elif case == "straddling":
        atoms = scene(2, seed=6)
        atoms.positions += atoms.cell[0] * 0.5
        atoms.wrap()
        RigidAggregates.attach(atoms)
    else:
        cut = 3000.0
        atoms = random_composite([3, 1, 2], radius=R, lengths=[1.05 * cut, 1.05 * cut],
                                 seed=2, min_gap=5.0)
        RigidAggregates.attach(atoms)
        atoms.calc = CompositeCalculator(cutoff=cut)
    gtol = min(1e-3, 1e-3 * reduced_gradient_norm(atoms))  # far apart: only a weak tail
    res = minimise(atoms, gtol=gtol, maxiter=3000)
    assert res.converged, str(res)
    assert reduced_gradient_norm(atoms) <= gtol * (1 + 1e-9)


def test_stops_say_why_and_never_claim_convergence():
    atoms = scene(2, seed=7)
    res = minimise(atoms, gtol=1e-6, maxiter=2)
    assert not res.converged and res.status == "step limit" and "2 iterations" in res.message
    assert reduced_gradient_norm(atoms) > 1e-6
    with pytest.raises(ValueError, match="method"):
        minimise(atoms, method="bfgs")
    with pytest.raises(ValueError, match="gtol"):
        minimise(atoms, gtol=-1)


def test_tags_without_constraint_and_rotation_unit():
    atoms = scene(2, seed=8)
    atoms.set_constraint()
    res = minimise(atoms, gtol=1e-2)
    assert res.converged
    # the same state measured with another rotation length gives another norm
    assert reduced_gradient_norm(atoms, length=50.0) != pytest.approx(res.gradient_norm)


def test_ase_style_optimizer_with_trajectory_and_observers(tmp_path):
    atoms = scene(2, seed=9)
    calls = []
    with RigidNewton(atoms, trajectory=str(tmp_path / "relax.traj"),
                     logfile=str(tmp_path / "relax.log")) as opt:
        opt.attach(lambda: calls.append(opt.gradient_norm))
        assert opt.run(fmax=1e-2, steps=3000)
    assert opt.gradient_norm <= 1e-2
    frames = read(tmp_path / "relax.traj", index=":")
    assert len(frames) == opt.nsteps + 1 and len(calls) == opt.nsteps + 1
    assert frames[-1].get_potential_energy() < frames[0].get_potential_energy()
    assert "|g| (eV/Å)" in (tmp_path / "relax.log").read_text()
    assert reduced_gradient_norm(atoms) <= 1e-2 * (1 + 1e-9)


def test_pair_hessian_outlives_a_neighbour_list_rebuild():
    """The minimiser keeps a state's Hessian (pair values of the vdW term) while trial steps
    rebuild the neighbour list: the reduction must use the list the values belong to."""
    atoms = scene(2, seed=11)
    system = RigidSystem(atoms)
    _, f, hess = system.evaluate(hessian=True)
    before = system.hessian(hess, f, system.arms())
    builds = system.terms[0].neighbours.builds
    q = np.zeros(system.ndof)
    q[system.dof_ak[0, 0]] = 400.0  # far enough to rebuild the list (skin 150 Å)
    system.evaluate(*system.moved(q))
    assert system.terms[0].neighbours.builds > builds
    assert np.array_equal(system.hessian(hess, f, system.arms()), before)
    sparse = system.hessian(hess, f, system.arms(), dense=False).toarray()
    assert np.allclose(sparse, before, rtol=1e-12, atol=1e-12 * np.abs(before).max())


def test_any_ase_calculator_with_forces_and_a_hessian_minimises():
    """Through the calculator's public properties only (an ASE SumCalculator around ours):
    a verified minimum by the Newton method, checked with the calculator itself; one without
    a Hessian is told what to use instead."""
    from ase.calculators.lj import LennardJones
    from ase.calculators.mixing import SumCalculator

    from ase_vdwcomposite.rigid import RigidBodyFilter

    atoms = random_composite([4] * 4, radius=500.0, area_fraction=0.3, dim=2, seed=3)
    work = atoms.copy()
    work.calc = SumCalculator([CompositeCalculator(cutoff=4000.0)])
    res = minimise(work, gtol=1e-5)
    assert res.converged and res.verified and res.min_eigenvalue >= -1e-10
    check = work.copy()
    check.calc = CompositeCalculator(cutoff=4000.0)
    assert np.linalg.norm(RigidBodyFilter(check).get_forces()) <= 1e-5
    assert check.get_potential_energy() == pytest.approx(res.energy, rel=1e-12)
    plain = atoms.copy()
    plain.calc = LennardJones(sigma=900.0, epsilon=1e-3, rc=3000.0)
    with pytest.raises(TypeError, match="gives no Hessian.*RigidBodyFilter"):
        minimise(plain, method="newton")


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
    upp, upr = fd_curvature(system, system.dof_ak[1, 0]), fd_curvature(system, system.dof_ak[1, 1])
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
def test_an_approach_step_lands_with_a_majorising_model(dim, monkeypatch):
    # two attracting pairs far from the well: the approach model (a large scene's, while ‖g‖
    # > CONVEX_APPROACH) drops their negative radial curvature, so it overestimates the energy
    # along the step (the attraction is concave there): the actual change is below the
    # predicted one, ρ ≥ 1.  With the Hessian, μ must exceed pair A's negative curvature.
    import importlib
    from ase_vdwcomposite.rigid.minimise import NewtonTrustRegion
    mod = importlib.import_module("ase_vdwcomposite.rigid.minimise")
    monkeypatch.setattr(mod, "LARGE_SCENE", 0)
    monkeypatch.setattr(mod, "SCALED_TRUST", 0.0)
    out = {}
    for approach in (0.0, 1e-3):  # (‖g‖ = 0.02 eV/Å here)
        monkeypatch.setattr(mod, "CONVEX_APPROACH", approach)
        opt = NewtonTrustRegion(RigidSystem(two_approaching(dim, (40.0, 150.0))), radius=10.0)
        assert opt.gradient_norm > 1e-3
        lam = np.linalg.eigvalsh(opt.model)
        assert opt.step()
        out[approach] = (lam, opt.last_step, opt.mu)
    (lam_h, _, mu_h), (lam_a, approach, mu_a) = out[0.0], out[1e-3]
    assert lam_h.min() < -1e-4 and lam_a.min() > -1e-12  # the radial curvature, dropped
    assert mu_h > -lam_h.min() and mu_a < mu_h
    assert approach["rho"] >= 1.0 and approach["accepted"]
    assert approach["pred"] < 0 and approach["actual"] <= approach["pred"]


@pytest.mark.parametrize("dim", [2, 3])
def test_the_approach_model_without_the_far_field_reaches_the_same_verified_minimum(
        dim, monkeypatch):
    # MODEL_CURVATURE (a large scene's approach model leaves out the pairs with |U'/r|, |U''|
    # at most it): while ‖g‖ > CONVEX_APPROACH the model is the Hessian with the convex clip
    # and without those pairs; the end game's model is the whole Hessian again, and the
    # minimisation ends in the same verified minimum (both pairs in the well) as without it
    import importlib
    from ase_vdwcomposite.rigid.minimise import NewtonTrustRegion
    mod = importlib.import_module("ase_vdwcomposite.rigid.minimise")
    monkeypatch.setattr(mod, "LARGE_SCENE", 0)
    monkeypatch.setattr(mod, "SCALED_TRUST", 0.0)
    monkeypatch.setattr(mod, "CONVEX_APPROACH", 1e-3)  # (‖g‖ = 0.02 eV/Å at the start)
    monkeypatch.setattr(mod, "MODEL_CURVATURE", 1e-3)  # pair A's (~1e-4, 1e-5 eV/Å²)
    system = RigidSystem(two_approaching(dim, (40.0, 150.0)))
    opt = NewtonTrustRegion(system, radius=10.0)
    _, f, hess = system.evaluate(hessian=True)
    arms = system.arms()
    expect = system.hessian(hess, f, arms, convex_gap=system.contact_gap, drop=1e-3)
    assert np.array_equal(opt.h, expect)
    assert np.abs(expect).max() == 0.0  # both pairs are far: no curvature left in the model
    energies = {}
    for floor in (1e-3, 0.0):
        monkeypatch.setattr(mod, "MODEL_CURVATURE", floor)
        atoms = two_approaching(dim, (40.0, 150.0))
        res = minimise(atoms, gtol=1e-6)
        assert res.converged
        p = atoms.get_positions()
        gaps = [np.linalg.norm(p[1] - p[0]) - 2 * R, np.linalg.norm(p[3] - p[2]) - 2 * R]
        assert np.allclose(gaps, system.well_gap, atol=1e-4)
        energies[floor] = res.energy
    assert energies[1e-3] == pytest.approx(energies[0.0], rel=1e-10)
    # the end game's model: the whole Hessian (here at the minimum)
    end = RigidSystem(atoms)
    opt = NewtonTrustRegion(end, radius=10.0)
    assert opt.gradient_norm < 1e-3
    _, f, hess = end.evaluate(hessian=True)
    assert np.array_equal(opt.h, end.hessian(hess, f, end.arms()))


@pytest.mark.parametrize("dim", [2, 3])
def test_a_large_scene_steps_in_a_trust_region_scaled_per_aggregate(dim, monkeypatch):
    # SCALED_TRUST (an option, off by default): the step minimises the model in ‖D p‖ ≤ Δ, D
    # per aggregate from the model's diagonal: p = −(M + μD²)⁻¹g with M + μD² definite, ‖D p‖
    # within the subproblem's tolerance of Δ; the radius follows ‖D p‖
    import importlib
    from ase_vdwcomposite.rigid.minimise import NewtonTrustRegion
    from ase_vdwcomposite.rigid.equilibrium import lifted
    mod = importlib.import_module("ase_vdwcomposite.rigid.minimise")
    monkeypatch.setattr(mod, "LARGE_SCENE", 0)
    monkeypatch.setattr(mod, "SCALED_TRUST", 10.0)
    atoms = scene(dim)
    system = RigidSystem(atoms)
    opt = NewtonTrustRegion(system, radius=0.5, curved=False)
    g, m = opt.g.copy(), lifted(opt.model, opt.zero)
    gz = g - opt.zero @ (opt.zero.T @ g)
    agg = system.dof_aggregate
    assert len(np.unique(agg)) == len(set(atoms.get_tags()))
    per = np.array([np.abs(np.diag(opt.model))[agg == a].mean() for a in np.unique(agg)])
    c = mod.SCALED_TRUST**2
    d = np.sqrt(np.clip(per / np.median(per), 1 / c, c))[agg]
    assert d.max() / d.min() > 2.0  # a scaling that matters
    steps = []
    moved = system.moved
    system.moved = lambda q, *a, **k: (steps.append(q.copy()), moved(q, *a, **k))[1]
    radius = opt.radius
    opt.step()
    p, mu = steps[0], opt.mu
    assert opt.last_step["alpha"] == 1.0 and opt.last_step["trust"] and mu > 0
    assert np.linalg.norm(d * p) == pytest.approx(radius, rel=mod.SUBPROBLEM_RTOL)
    k = m + mu * np.diag(d**2)
    assert np.linalg.eigvalsh(k).min() > 0
    assert np.allclose(k @ p, -gz, rtol=0, atol=1e-3 * np.linalg.norm(gz))
    assert np.linalg.norm(p) != pytest.approx(radius, rel=0.02)  # not the ball's step
    expect = mod.next_radius(radius, float(np.linalg.norm(d * p)), opt.last_step["rho"], True,
                             memory=mod.RADIUS_MEMORY)[0]
    assert opt.radius == pytest.approx(expect, rel=1e-12)
