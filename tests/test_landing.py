"""Landings (rigid/newton/landing.py): a Newton step lands the approaching pairs it reaches on
the van der Waals well, settles or budgets the contacts that limit it, and — in a large scene —
lowers μ onto the trust radius once pairs have landed.  Two independent pairs of single
particles (:func:`conftest.two_approaching`) make every case exact."""
import numpy as np
import pytest
from conftest import R, two_approaching

from ase_vdwcomposite.rigid import NewtonOptions
from ase_vdwcomposite.rigid.newton import NewtonTrustRegion
from ase_vdwcomposite.rigid.newton.landing import LANDED_ROUNDING
from ase_vdwcomposite.rigid.system import RigidSystem


def pair_gaps(system):
    """The surface gaps (Å) of the two pairs of :func:`two_approaching`."""
    p = system.positions()
    return np.array([np.linalg.norm(p[1] - p[0]), np.linalg.norm(p[3] - p[2])]) - 2 * R


def plain_model(**settings):
    """Options whose model is the Hessian in the ball ‖p‖ ≤ Δ, also in a large scene: the
    landing tests need pair A's negative curvature to set μ (the approach model has none)."""
    return NewtonOptions(convex_approach=0.0, trust_radius=30.0, **settings)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("start", [(40.0, 45.0), (2.5, 2.7)])
def test_a_newton_step_lands_every_approaching_pair_it_reaches(dim, start):
    # without landings the step stops where the first pair reaches the well's minimum; a
    # landing step lands the second one in the same step (and both sit at the well's gap, not
    # beyond) — pairs approaching from afar, and contacts in the well's outer part (2.5, 2.7 Å)
    gaps = {}
    for landings in (0, 8):
        system = RigidSystem(two_approaching(dim, start))
        opt = NewtonTrustRegion(system, NewtonOptions(trust_radius=1000.0, landings=landings))
        assert opt.step()
        gaps[landings] = np.sort(pair_gaps(system))
        assert opt.last_step.landed == (2 if landings else 0)
    well = RigidSystem(two_approaching(dim, start)).well_gap
    assert gaps[0][0] == pytest.approx(well, abs=1e-6)
    assert gaps[0][1] > well + 0.2 * (min(start) - well)
    assert gaps[8] == pytest.approx([well, well], abs=1e-6)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_landed_step_lowers_mu_onto_the_trust_radius(dim):
    # pair A (40 Å) sets the subproblem's μ; once it lands, that μ leaves pair B (150 Å) a
    # step far inside the radius.  Lowering μ for the constrained problem (a large scene's,
    # with landing_resolves factorisations) fills the radius.
    out = {}
    small_scene = NewtonOptions().large_scene  # (8 or 12 coordinates: small)
    for resolves, large in ((0, 0), (4, 0), (4, small_scene)):
        system = RigidSystem(two_approaching(dim, (40.0, 150.0)))
        opt = NewtonTrustRegion(system, plain_model(landing_resolves=resolves,
                                                    large_scene=large))
        assert opt.large == (large == 0)
        assert opt.step()
        out[resolves, large > 0] = (opt.last_step, *pair_gaps(system), opt.radius)
    well = RigidSystem(two_approaching(dim)).well_gap
    for last, gap_a, gap_b, radius in out.values():
        assert last.landed == 1
        assert gap_a == pytest.approx(well, abs=1e-6)  # A lands in all
    plain, lowered, small = out[0, False], out[4, False], out[4, True]
    # a small scene does not lower μ (the large ones factorise in single precision: 1e-8
    # apart)
    assert small[0].norm == pytest.approx(plain[0].norm, rel=1e-6)
    assert small[2] == pytest.approx(plain[2], rel=1e-6)
    assert plain[0].norm < 0.95 * 30.0 and not plain[0].trust
    assert lowered[0].norm >= 0.9 * 30.0 and lowered[0].trust  # on the boundary
    assert lowered[0].landing_end == "on the radius"
    assert lowered[0].pred < plain[0].pred
    assert 150.0 - lowered[2] > 5 * (150.0 - plain[2])  # B moves several times farther
    assert lowered[3] > 30.0  # an accepted boundary step: the radius grows


@pytest.mark.parametrize("dim", [2, 3])
def test_a_landed_pair_a_hair_short_of_alpha_one_still_lowers_mu(dim):
    # in a real scene the landed pair's path is not linear: the step bound stops it at
    # α = 1 − 1e-9 instead of 1.  That is rounding (LANDED_ROUNDING), and μ is lowered onto
    # the radius all the same, as far as without lowering μ it would not get
    assert 1e-9 < LANDED_ROUNDING < 1e-3
    out = {}
    for resolves in (0, 4):
        system = RigidSystem(two_approaching(dim, (40.0, 150.0)))
        bound, cuts = system.step_bound, []

        def hair_short(q, *args, landed=None, _bound=bound, _system=system, _cuts=cuts, **kw):
            alpha, gmin = _bound(q, *args, landed=landed, **kw)
            if landed is not None and landed.any() and alpha >= 1.0:
                _system.bound_limit = int(np.flatnonzero(landed)[0])
                _cuts.append(alpha)
                return 1.0 - 1e-9, gmin
            return alpha, gmin

        system.step_bound = hair_short
        opt = NewtonTrustRegion(system, plain_model(large_scene=0, landing_resolves=resolves))
        assert opt.step()
        assert cuts  # the landed pair did limit the step
        out[resolves] = (opt.last_step, pair_gaps(system)[1])
    well = RigidSystem(two_approaching(dim)).well_gap
    (inside, gap_inside), (lowered, gap_lowered) = out[0], out[4]
    assert inside.landed == lowered.landed == 1
    assert inside.norm < 0.95 * 30.0 and not inside.trust
    assert lowered.norm >= 0.9 * 30.0 * (1.0 - 1e-9)
    assert lowered.trust  # a boundary step: the radius may grow
    assert lowered.landing_end == "on the radius"
    assert lowered.pred < inside.pred
    assert 150.0 - gap_lowered > 5 * (150.0 - gap_inside) and gap_lowered > well


@pytest.mark.parametrize("dim", [2, 3])
def test_a_lowered_mu_whose_step_a_landed_pair_cuts_backs_up(dim):
    # a landed pair whose path curves cuts long steps (here: beyond 26.95 Å, to α = 0.5; the
    # first landed step is 26.92 Å, lowering μ lengthens it towards the 30 Å radius): the
    # lowered μ backs up (bisection) to the longest step it does not cut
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
    opt = NewtonTrustRegion(system, plain_model(large_scene=0))
    assert opt.step()
    assert opt.last_step.alpha == 1.0 and opt.last_step.landed == 1
    assert len(uncut) >= 3 and cut  # lowered, cut, backed up
    assert opt.last_step.norm == pytest.approx(max(uncut), rel=1e-12)
    assert max(uncut) > uncut[0]
    assert min(cut) > max(uncut)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("sparse", [False, True])
def test_a_contact_that_limits_a_step_closes_by_its_budget_and_the_rest_goes_on(dim, sparse):
    # two contacts in the well's inner part (2.0, 2.1 Å; its minimum 1.93 Å, outer part from
    # 2.14 Å) under loads that press each pair together, one twice as hard: without landings
    # the whole step is cut where the first reaches its budget (fraction × gap), so the other
    # closes less; a landing step closes each by its own budget in the same step, uncut
    # (dense and sparse subproblems: the landing's rows and solves differ)
    from dataclasses import replace
    start = np.array([2.0, 2.1])
    out = {}
    for landings in (0, NewtonOptions().landings):
        system = RigidSystem(two_approaching(dim, tuple(start)))
        opt = NewtonTrustRegion(system, NewtonOptions(trust_radius=2.0, sparse=sparse,
                                                      landings=landings))
        assert opt.sparse == sparse
        push = np.zeros((4, dim))
        push[:, 0] = [200.0, -200.0, 100.0, -100.0]  # eV/Å: each pair pressed together
        # (the load's energy gradient, added to the state's)
        opt.state = replace(opt.state, g=opt.g + system.gradient(push, system.arms()))
        seen = []
        evaluate = system.evaluate

        def watch(centres=None, rotations=None, hessian=False, _seen=seen, _evaluate=evaluate):
            _seen.append(system.positions(centres, rotations))
            return _evaluate(centres, rotations, hessian)
        system.evaluate = watch
        opt.step()
        p = seen[-1]
        gaps = np.array([np.linalg.norm(p[1] - p[0]), np.linalg.norm(p[3] - p[2])]) - 2 * R
        out[landings > 0] = (opt.last_step, start - gaps)
    budgets = opt.fraction * start
    (cut, closed0), (landed, closed1) = out[False], out[True]
    assert cut.alpha < 1.0 and cut.landed == 0
    assert (closed0 / budgets).max() == pytest.approx(1.0, abs=1e-6)
    assert (closed0 / budgets).min() < 0.99  # the other pair was cut short (0.53; sparse 0.96)
    assert landed.alpha == pytest.approx(1.0, abs=1e-6) and landed.landed == 2
    assert closed1 == pytest.approx(budgets, rel=1e-5)  # each by its own budget
    assert landed.pred < cut.pred


def test_landings_must_be_a_count():
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="landings"):
            NewtonOptions(landings=bad)
    opt = NewtonTrustRegion(RigidSystem(two_approaching(2)), NewtonOptions(landings=3))
    assert opt.landings == 3
