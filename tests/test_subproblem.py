"""The trust-region subproblem (rigid/newton/subproblem.py): the eigenbasis solver against
brute force, the dense (Cholesky, double and single precision) and sparse Moré–Sorensen solvers
against it, and the pieces they share (the warm start, the secular iteration)."""
import sys

import numpy as np
import pytest
import scipy.sparse

from ase_vdwcomposite.rigid.newton import subproblem
from ase_vdwcomposite.rigid.newton.subproblem import (MU_LADDER, Solution, _Record,
                                                      _secular_newton, _warm_start,
                                                      trust_region_step,
                                                      trust_region_step_cholesky,
                                                      trust_region_step_sparse)


def test_trust_region_subproblem_is_exact_including_the_hard_case():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 6))
    h = a + a.T
    lam, vecs = np.linalg.eigh(h)
    g = rng.normal(size=6)
    for radius in (0.1, 1.0, 10.0):
        sol = trust_region_step(lam, vecs, g, radius)
        assert isinstance(sol, Solution)
        p, pred = sol.p, sol.predicted
        assert np.linalg.norm(p) <= radius * (1 + 1e-6)
        assert pred == pytest.approx(g @ p + 0.5 * p @ h @ p)
        for _ in range(300):  # no point in the ball does better
            x = rng.normal(size=6)
            x *= radius * rng.uniform() ** (1 / 6) / np.linalg.norm(x)
            assert g @ x + 0.5 * x @ h @ x >= pred - 1e-9
    g_hard = vecs[:, 1:] @ rng.normal(size=5)  # orthogonal to the lowest eigenvector
    sol = trust_region_step(lam, vecs, g_hard, 10.0)
    assert sol.boundary and np.linalg.norm(sol.p) == pytest.approx(10.0, rel=1e-6)
    assert sol.predicted < g_hard @ (-g_hard) * 1e-3


@pytest.mark.parametrize("kind", ["definite", "indefinite", "hard", "near-hard"])
def test_sparse_subproblem_matches_the_eigendecomposition(kind):
    """The sparse Moré–Sorensen solver (SuperLU factorisations) gives the eigenbasis solver's
    step on a sparse matrix (a banded random one, shifted to be indefinite where asked)."""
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
        ref = trust_region_step(lam, vecs, g, radius)
        sol = trust_region_step_sparse(hs, g, radius, rtol=1e-6, mu0=mu0)
        p, pred = sol.p, sol.predicted
        assert pred == pytest.approx(g @ p + 0.5 * p @ h @ p, rel=1e-12)
        # (no eigenvalue brackets μ here: near the hard case ‖p(μ)‖ to 1e-6 leaves ~1e-6 in
        # the model value)
        assert pred == pytest.approx(ref.predicted, rel=1e-5), (kind, radius)
        assert np.linalg.norm(p) <= radius * (1 + 1e-6)
        assert sol.boundary == ref.boundary, (kind, radius)
        if kind in ("definite", "indefinite"):  # (the hard case's μ is −λ₁'s bracket)
            # the solve handed out is that of H + μI with the solution's μ
            b = rng.normal(size=n)
            assert np.allclose((h + sol.mu * np.eye(n)) @ sol.solve(b), b, rtol=0,
                               atol=1e-8 * np.linalg.norm(b))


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
        ref = trust_region_step(lam, vecs, g, radius)
        sol = trust_region_step_cholesky(h, g, radius, mu0=mu0, single=single)
        p, pred = sol.p, sol.predicted
        assert pred == pytest.approx(g @ p + 0.5 * p @ h @ p, rel=1e-12)
        assert pred <= ref.predicted + 1e-6 * abs(ref.predicted), (kind, radius)
        assert pred == pytest.approx(ref.predicted, rel=1e-6), (kind, radius)
        assert np.linalg.norm(p) <= radius * (1 + 1e-6)
        assert sol.boundary == ref.boundary, (kind, radius)
        if sol.boundary:
            assert np.linalg.norm(p) == pytest.approx(radius, rel=1e-6)
        if kind == "definite" and mu0 is None:
            assert sol.indefinite is False
        elif kind != "definite" and mu0 is None:
            assert sol.indefinite is True


def test_the_factorisation_a_solution_hands_out_adds_the_penalty_rows():
    """``factorise(μ, R, ρ)`` is a solve of H + μI + ρRᵀR (the landings' constrained
    problem), None where that is not definite."""
    rng = np.random.default_rng(4)
    n = 20
    vecs = np.linalg.qr(rng.normal(size=(n, n)))[0]
    lam = np.linspace(-1.0, 10.0, n)
    h = (vecs * lam) @ vecs.T
    g = rng.normal(size=n)
    rows = rng.normal(size=(2, n))
    b = rng.normal(size=n)
    for sol in (trust_region_step_cholesky(h, g, 0.5, shift=0.0),
                trust_region_step_sparse(scipy.sparse.csc_matrix(h), g, 0.5)):
        assert sol.mu > 1.0  # (H indefinite: μ > −λ₁)
        solve = sol.factorise(sol.mu, rows, 3.0)
        a = h + sol.mu * np.eye(n) + 3.0 * rows.T @ rows
        assert np.allclose(a @ solve(b), b, rtol=0, atol=1e-8 * np.linalg.norm(b))
        assert sol.factorise(0.0) is None  # H itself is not definite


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


def test_a_warm_start_far_below_the_lowest_eigenvalue_climbs_instead_of_an_eigenpair(
        monkeypatch):
    """μ₀ = 1e-3 with −λ₁ = 5: the ladder (≤ 16 μ₀) stays below −λ₁, and the subproblem climbs
    on by 4× to a definite factor instead of computing the lowest eigenpair (~0.1 s at
    n = 1 200); its step is the eigenbasis solver's.  A cold start still asks for it."""
    h, g, lam, vecs = _indefinite_model()
    calls = []
    eigenpair = subproblem._lowest_eigenpair
    monkeypatch.setattr(subproblem, "_lowest_eigenpair",
                        lambda a: calls.append(1) or eigenpair(a))
    for mu0 in (1e-3, None):
        calls.clear()
        sol = trust_region_step_cholesky(h, g, 0.05, mu0=mu0)
        ref = trust_region_step(lam, vecs, g, 0.05)
        assert sol.predicted == pytest.approx(ref.predicted, rel=1e-6) and sol.boundary
        assert len(calls) == (0 if mu0 else 1)


def test_the_hard_case_met_from_a_warm_start_restarts_in_single_precision(monkeypatch):
    """The hard case (g ⟂ the lowest eigenvector) met from a warm start restarts cold; in
    single precision that restart factorises in single too: double only for the Newton step's
    check at μ = 0."""
    h, g, lam, vecs = _indefinite_model(hard=True)
    doubles = []
    potrf = subproblem._POTRF
    monkeypatch.setattr(subproblem, "_POTRF", lambda *a, **k: doubles.append(
        sys._getframe(1).f_locals.get("mu")) or potrf(*a, **k))
    for mu0 in (7.0, 1e-3):
        doubles.clear()
        sol = trust_region_step_cholesky(h, g, 5.0, mu0=mu0, single=True)
        ref = trust_region_step(lam, vecs, g, 5.0)
        assert sol.predicted == pytest.approx(ref.predicted, rel=1e-6) and sol.boundary
        assert doubles == [0.0]


@pytest.mark.parametrize("definite", [False, True])
def test_a_warm_start_beyond_the_radius_skips_the_newton_factorisation(definite):
    """A warm start μ₀ whose step reaches beyond Δ puts μ* > μ₀ > 0, so the Newton step (μ = 0)
    is never factorised; one inside Δ still asks for it, and returns it where it is interior;
    a warm start that is not definite climbs the ladder and marks H indefinite."""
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
        rec, last = _Record(), [None]
        factor, p, mu, lo = _warm_start(solve, mu0, radius, MU_LADDER, last, done, rec)
        assert (0.0 not in asked) == skips
        if skips:
            assert asked == [mu0] and factor == ("factor", mu0) and lo == 0.0
            assert rec.indefinite is None  # (not tested)
        else:
            assert rec.indefinite == (not definite)
            if definite and norm(0.0) <= radius:
                assert factor == ("done", False, 0.0) and p is None
            else:  # on from the warm start's factor, μ* in [0, μ₀]
                assert factor == ("factor", mu0) and mu == mu0 and lo == 0.0
    # a small scene's order (newton_first): μ = 0 always first, the warm start only after it
    # failed
    solve, asked = _recording_solve(h, g)
    rec = _Record()
    _warm_start(solve, mu0, 0.5 * norm(mu0), MU_LADDER, [None], done, rec, newton_first=True)
    assert asked == ([0.0] if definite else [0.0, mu0])
    assert rec.indefinite == (not definite)
    if not definite:  # below −λ₁ = 2: the ladder climbs, and μ = 0 is never tried
        solve, asked = _recording_solve(h, g)
        rec = _Record()
        factor, p, mu, lo = _warm_start(solve, 1.0, 1e-3, MU_LADDER, [None], done, rec)
        assert asked == [1.0, 1.5, 2.25] and factor == ("factor", 2.25) and lo == 1.5
        assert rec.indefinite is True


@pytest.mark.parametrize("kind", ["definite", "indefinite"])
def test_the_secular_iteration_falls_by_orders_of_magnitude_in_a_few_factorisations(kind):
    """From μ₀ = 10 down to μ* = 1e-2 … 1.2e-3 (eigenvalues 1e-4 … 1e2, or one of −1e-3: μ*
    just above −λ₁): Newton from above overshoots below the bracket, and the safeguard
    (``_inside``) falls geometrically: 1–3 factorisations, 1–9 with −λ₁ near μ* (bisection
    to the midpoint would take 8–16); the step ends on the radius either way."""
    rng = np.random.default_rng(2)
    n = 30
    vecs = np.linalg.qr(rng.normal(size=(n, n)))[0]
    lam = np.geomspace(1e-4, 1e2, n)
    if kind == "indefinite":
        lam[0] = -1e-3
    h = (vecs * lam) @ vecs.T
    g = rng.normal(size=n)

    def qnorm(factor, p):
        return np.sqrt(p @ np.linalg.solve(h + factor[1] * np.eye(n), p))

    for target, most in ((1e-2, 2), (3e-3, 4), (1.2e-3, 9)):
        radius = np.linalg.norm(np.linalg.solve(h + target * np.eye(n), g))
        counts = {}
        for geometric in (True, False):
            solve, asked = _recording_solve(h, g)
            factor, p = solve(10.0)
            out = _secular_newton(solve, qnorm, factor, p, 10.0, 0.0,
                                  10.0 + np.linalg.norm(g) / radius, radius, 0.1, 50, 100.0,
                                  lambda p, b, mu: ("done", p, mu),
                                  lambda p, mu: ("hard", p, mu), geometric=geometric)
            assert out[0] == "done" and abs(np.linalg.norm(out[1]) / radius - 1.0) <= 0.1
            counts[geometric] = len(asked) - 1
        assert counts[True] <= most, (target, counts)
        assert counts[True] < counts[False], (target, counts)  # fewer than the midpoint's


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
            sol = trust_region_step_cholesky(h, g, 1e12, single=single)
            out[single] = sol
            assert not sol.boundary and not sol.indefinite and sol.mu == 0.0
        p_single, p_double = out[True].p, out[False].p
        assert np.linalg.norm(p_single - p_double) <= 1e-4 * np.linalg.norm(p_double)
        if low > 1e-6:
            assert np.linalg.norm(g + h @ p_single) <= 1e-4 * np.linalg.norm(g)
            y = out[True].solve(g)  # the landings' unrefined single-precision solve: close
            assert np.linalg.norm(h @ y - g) <= 0.05 * np.linalg.norm(g)
