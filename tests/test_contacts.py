"""Curved Newton steps (rigid/newton/contacts.py, system.py): pivots, the contact projection
(dense and sparse) and its model term, and the step bound's landing rule — each against finite
differences or exact geometry, in 2D and 3D."""
import numpy as np
import pytest
import scipy.sparse.linalg
from ase import Atoms

from conftest import R, redundant_rows, touching

from ase_vdwcomposite import CompositeCalculator
from ase_vdwcomposite.rigid import NewtonOptions
from ase_vdwcomposite.rigid.newton.contacts import Contacts
from ase_vdwcomposite.rigid.system import RigidSystem

@pytest.mark.parametrize("dim", [2, 3])
def test_pivots_change_the_path_but_not_its_first_order(dim):
    system = RigidSystem(touching(dim))
    rng = np.random.default_rng(0)
    q = rng.normal(size=system.ndof)
    t = 1e-6
    plain = system.positions(*system.moved(t * q, pivots=False))
    system.pivots = rng.normal(size=system.pivots.shape) * 400.0
    pivoted = system.positions(*system.moved(t * q))
    assert np.abs(pivoted - plain).max() < 1e-9 * np.abs(plain - system.positions()).max()
    # exact rigid motion about the pivot: the pivot point moves by the first-order velocity
    c, r = system.moved(q)
    back = system.step_between(system.centres, system.rotations, c, r)
    assert np.allclose(back, q, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("dim", [2, 3])
def test_hessian_with_pivots_matches_the_energy_along_pivoted_paths(dim):
    system = RigidSystem(touching(dim))
    rng = np.random.default_rng(1)
    system.pivots = rng.normal(size=system.pivots.shape) * 400.0
    _, f, hess = system.evaluate(hessian=True)
    h = system.hessian(hess, f, system.arms())

    def energy(q):
        return system.evaluate(*system.moved(q))[0]

    hh = 1e-4
    for _ in range(4):
        v, w = rng.normal(size=system.ndof), rng.normal(size=system.ndof)
        fd = (energy(hh * (v + w)) - energy(hh * (v - w)) - energy(hh * (w - v))
              + energy(-hh * (v + w))) / (4 * hh * hh)
        assert fd == pytest.approx(v @ h @ w, rel=1e-3, abs=1e-7 * np.abs(h).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_contact_curvature_is_the_second_derivative_of_the_weighted_distances(dim):
    system = RigidSystem(touching(dim))
    rng = np.random.default_rng(2)
    system.pivots = rng.normal(size=system.pivots.shape) * 300.0
    contacts = Contacts(system, system.centres, system.rotations, system.contact_gap)
    assert len(contacts) >= 2
    w = rng.normal(size=len(contacts))
    c = contacts.curvature(w).toarray()
    dense = contacts.curvature(w, out=np.zeros((system.ndof, system.ndof)))
    assert np.allclose(c, dense, rtol=1e-12, atol=1e-14)

    def weighted(q):
        return w @ contacts.jacobian(*system.moved(q))[0]

    def second(v, u, h):
        return (weighted(h * (v + u)) - weighted(h * (v - u)) - weighted(h * (u - v))
                + weighted(-h * (v + u))) / (4 * h * h)

    # h = 1e-2 Å: the distances are smooth, and the sum w·r (~1e4 Å) rounds to ~1e-12, i.e.
    # ~1e-8 in the second difference
    for _ in range(4):
        v, u = rng.normal(size=system.ndof), rng.normal(size=system.ndof)
        assert second(v, u, 1e-2) == pytest.approx(v @ c @ u, rel=1e-5, abs=3e-8)


@pytest.mark.parametrize("dim", [2, 3])
def test_projection_puts_every_contact_on_its_linear_prediction(dim):
    system = RigidSystem(touching(dim))
    contacts = Contacts(system, system.centres, system.rotations, system.contact_gap)
    r0, jac = contacts.jacobian(system.centres, system.rotations)
    rng = np.random.default_rng(3)
    p = rng.normal(size=system.ndof) * 30.0  # tens of Å: contacts open by ~1 Å when straight
    straight = system.moved(p)
    r_straight = contacts.jacobian(*straight)[0]
    target = r0 + jac @ p
    assert np.abs(r_straight - target).max() > 0.05
    centres, rotations, worst = contacts.project((system.centres, system.rotations), p,
                                                 straight)
    assert worst <= 1e-8
    assert np.allclose(contacts.jacobian(centres, rotations)[0], target, rtol=0, atol=1e-8)
    # the correction is of second order: halving the step quarters it
    dq = system.step_between(*straight, centres, rotations, pivots=False)
    half = contacts.project((system.centres, system.rotations), p / 2, system.moved(p / 2))
    dq2 = system.step_between(*system.moved(p / 2), *half[:2], pivots=False)
    assert np.linalg.norm(dq2) / np.linalg.norm(dq) == pytest.approx(0.25, abs=0.08)


def test_contact_forces_explain_the_gradient_of_loaded_contacts():
    # one contact, compressed by hand: its force is U' and the gradient is U' ∇r exactly
    pos = np.array([[0, 0, 0], [1001.8, 0, 0]])
    atoms = Atoms("C2", positions=pos, cell=[30000, 30000, 1000], pbc=(1, 1, 0), tags=[0, 1])
    atoms.info["radius"] = R
    atoms.calc = CompositeCalculator(cutoff=3000.0)
    system = RigidSystem(atoms)
    _, f, _ = system.evaluate()
    g = system.gradient(f, system.arms())
    contacts = Contacts(system, system.centres, system.rotations, system.contact_gap)
    assert len(contacts) == 1
    du = system.terms[0].potential.first_derivative(1001.8)
    assert contacts.forces(g)[0] == pytest.approx(du, rel=1e-9)


def approach(dim):
    """A particle 300 Å from an aggregate, pulled toward it."""
    pos = np.array([[0, 0, 0], [1000, 0, 0], [2000, 0, 0], [1000, 1300, 0]], float)
    atoms = Atoms("C4", positions=pos, cell=[20000, 20000, 20000 if dim == 3 else 1000],
                  pbc=(1, 1, dim == 3), tags=[0, 0, 0, 1])
    if dim == 3:
        atoms.positions[:, 2] = 100.0
    atoms.info["radius"] = R
    atoms.calc = CompositeCalculator(cutoff=6000.0)
    return atoms


@pytest.mark.parametrize("dim", [2, 3])
def test_an_approaching_pair_may_close_onto_the_well_but_not_beyond(dim):
    system = RigidSystem(approach(dim))
    system.evaluate()
    gap0 = system.smallest_gap()
    assert gap0 == pytest.approx(300.0)
    q = np.zeros(system.ndof)
    q[system.dof_ak[1, 1]] = -1000.0  # straight into the aggregate
    landing = system.well_gap
    alpha_plain, _ = system.step_bound(q, 0.5)
    alpha, _ = system.step_bound(q, 0.1, landing)
    assert alpha_plain * 1000 == pytest.approx(150.0)  # the plain rule: half the gap
    assert gap0 - alpha * 1000 == pytest.approx(landing, abs=1e-6)  # onto the well
    system.accept(*system.moved(alpha * q))
    assert system.smallest_gap() == pytest.approx(landing, abs=1e-6)
    # from the well, only a fraction of the gap more
    alpha, _ = system.step_bound(q, 0.1, landing)
    assert alpha * 1000 == pytest.approx(0.1 * landing, rel=1e-6)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_landing_pair_closes_onto_the_well_and_its_path_keeps_half_of_it(dim):
    # a pair flagged as landing (its end point is projected onto the well): the linear closing
    # may reach the well, and along the exact path — here with a turn of the aggregate, whose
    # remainder closes the pair further — the gap never falls below half the well's
    system = RigidSystem(approach(dim))
    system.evaluate()
    landing = system.well_gap
    i_p, j_p, _ = system.pair_vectors()
    mask = np.zeros(system.pair_count(), dtype=np.bool_)
    mask[np.flatnonzero((i_p == 1) & (j_p == 3) | (i_p == 3) & (j_p == 1))] = True
    q = np.zeros(system.ndof)
    q[system.dof_ak[1, 1]] = -1000.0
    alpha, _ = system.step_bound(q, 0.1, landing, landed=mask)
    assert 300.0 - alpha * 1000 == pytest.approx(landing, abs=1e-6)  # the linear closing
    spin = system.dof_ak[0, 2] if dim == 2 else system.dof_ak[0, 5]
    q[spin] = 40.0  # turns the aggregate: its particle 1 swings toward the approaching one
    plain, _ = system.step_bound(q, 0.1, landing)
    alpha, _ = system.step_bound(q, 0.1, landing, landed=mask)
    assert plain <= alpha < 1.0
    start = (system.centres, system.rotations)
    gaps = []
    for t in np.linspace(0.0, alpha, 201):
        system.accept(*system.moved(t * q, *start))
        gaps.append(system.smallest_gap())
    assert min(gaps) >= 0.5 * landing - 1e-9


def test_joined_contacts_keep_their_pairs_across_a_neighbour_list_rebuild():
    # a landing step joins the state's contacts (found in the list of that state) with pairs
    # of the current list; a rejected trial may have rebuilt the list in between, so the
    # join goes by pairs and offsets, not by list indices (which would give an IndexError, or
    # the wrong pairs)
    system = RigidSystem(touching(2))
    system.evaluate()
    pose = (system.centres, system.rotations)
    found = Contacts(system, *pose, system.contact_gap)
    assert len(found) > 2
    r_found = found.rows(*pose)[0]
    builds = system.terms[0].neighbours.builds
    q = np.zeros(system.ndof)
    q[system.dof_ak[:, 0]] = 400.0  # a trial (here all moved alike) that rebuilds the list
    system.evaluate(*system.moved(q))
    assert system.terms[0].neighbours.builds > builds
    again = Contacts(system, *pose, system.contact_gap)  # the same pairs, in the new list
    assert sorted(zip(again.i_c, again.j_c)) == sorted(zip(found.i_c, found.j_c))
    both = found.joined(again)
    assert len(both) == 2 * len(found)
    r = both.rows(*pose)[0]
    assert np.allclose(r[:len(found)], r_found, rtol=0, atol=1e-9)
    assert np.allclose(r[len(found):], again.rows(*pose)[0], rtol=0, atol=1e-9)
    assert (r - 2 * R < system.contact_gap).all()


def test_contact_weights_are_the_least_squares_multipliers_with_redundant_contacts():
    # w = (J Jᵀ)⁺ J g: Jᵀw is g's part that contact forces can carry, and w has no part along
    # the self-stresses (null space of Jᵀ), which no motion relieves — unlike U', whose
    # self-stress part the last assertion shows.
    system = redundant_rows()
    _, f, _ = system.evaluate()
    g = system.gradient(f, system.arms())
    contacts = Contacts(system, system.centres, system.rotations, system.contact_gap)
    assert len(contacts) == 4
    w = contacts.forces(g)
    jac = contacts.jacobian(system.centres, system.rotations)[1].toarray()
    u, sv, vt = np.linalg.svd(jac)
    rank = int((sv > 1e-8 * sv[0]).sum())
    assert rank == 2  # four contacts, two independent: a two-dimensional self-stress
    self_stress = u[:, rank:]
    # (rounding of J g along the null space, amplified by the 1e-10 regularisation: ~1e-6)
    assert np.abs(self_stress.T @ w).max() < 1e-4 * np.abs(w).max()
    lstsq = np.linalg.lstsq(jac.T, g, rcond=1e-10)[0]
    assert np.allclose(w, lstsq, rtol=0, atol=1e-4 * np.abs(w).max())
    du = system.contact_derivative(contacts.jacobian(system.centres, system.rotations)[0])
    assert np.abs(self_stress.T @ du).max() > 0.1  # the contact forces do carry one


def test_the_path_model_is_exact_to_second_order_with_redundant_contacts():
    # The model gᵀp + ½ pᵀ(H − Σ w ∇²r)p must match the energy along the projected path to
    # second order, also where contacts are redundant: sliding the upper row sideways opens
    # every contact at second order and the projection closes them again; the model's error
    # is of third order (×8 per halving; a second-order error would fall ×4).
    system = redundant_rows()
    energy0, f, hess = system.evaluate(hessian=True)
    contacts = Contacts(system, system.centres, system.rotations, system.contact_gap)
    system.set_pivots(np.concatenate([contacts.i_c, contacts.j_c]))
    arms = system.arms()
    g = system.gradient(f, arms)
    model = contacts.curvature(-contacts.forces(g), out=system.hessian(hess, f, arms))
    start = (system.centres, system.rotations)
    slide = np.zeros(system.ndof)
    slide[system.dof_ak[1, 0]] = 1.0  # the upper row along x, Å
    err, change = [], []
    for t in (5.0, 2.5):
        q = t * slide
        pose = contacts.project(start, q, system.moved(q))
        assert pose[2] < 1e-8
        e = system.evaluate(*pose[:2])[0] - energy0
        change.append(e)
        err.append(abs(e - (g @ q + 0.5 * q @ model @ q)))
    assert abs(change[1]) > 1e-6  # (straight, the same slide costs 2e-2 eV)
    assert err[1] < 1e-3 * abs(change[1]), (err, change)
    assert err[0] / err[1] > 6.0, err


@pytest.mark.parametrize("dim", [2, 3])
def test_the_step_bound_over_the_pairs_within_reach_is_the_bound_over_all_pairs(dim):
    # step_bound keeps the pairs within reach of a pose's steps (RigidSystem._near_pairs) for
    # the next steps from the same pose: α, the smallest gap and the limiting pair must be
    # those of the loop over every listed pair — for short and long steps (which outgrow the
    # kept reach), landing masks, and after a move to another pose
    system = RigidSystem(touching(dim))
    system.evaluate()
    rng = np.random.default_rng(1)
    i_p, _, _ = system.pair_vectors()
    mask = np.zeros(system.pair_count(), dtype=np.bool_)
    mask[rng.choice(len(mask), size=5, replace=False)] = True
    full = RigidSystem(system.atoms)
    full._near_pairs = lambda *a: None  # (every pair, every call)
    cases = 0
    for pose in range(2):
        full.accept(system.centres, system.rotations)
        full.pivots = system.pivots
        for scale in (0.5, 5.0, 50.0, 2.0, 500.0):
            q = scale * rng.normal(size=system.ndof)
            for args in ((0.5,), (0.1, system.well_gap, system.contact_gap)):
                for landed in (None, mask):
                    got = system.step_bound(q, *args, landed=landed)
                    want = full.step_bound(q, *args, landed=landed)
                    assert got == want and system.bound_limit == full.bound_limit
                    cases += system.bound_limit >= 0
        system.accept(*system.moved(system.step_bound(q, 0.5)[0] * q))
    assert cases > 10  # pairs did limit the steps


@pytest.mark.parametrize("dim", [2, 3])
def test_the_step_bounds_particle_motion_is_the_rigid_motion_of_the_step(dim):
    # particle_motion (one numba pass) against numpy: v = δc + θ × arm, the lever (arm from
    # the pivot) split about the rotation axis, |θ| and the remainder bound (θ²/2 + θ³/6)|lever|
    from ase_vdwcomposite.rigid.path_bound import particle_motion
    system = RigidSystem(touching(dim))
    rng = np.random.default_rng(2)
    system.pivots = rng.normal(size=system.pivots.shape) * 300.0
    q = rng.normal(size=system.ndof) * 20.0
    dc, rot = system.split(q)
    arms = system.arms()
    agg = system.bodies.agg_n
    lev = arms - system.pivots[agg]
    if dim == 2:
        ang = np.abs(rot)
        v = dc[agg] + rot[agg][:, None] * np.stack([-arms[:, 1], arms[:, 0]], -1)
        perp, tang = lev, np.stack([-lev[:, 1], lev[:, 0]], -1)
    else:
        ang = np.linalg.norm(rot, axis=1)
        v = dc[agg] + np.cross(rot[agg], arms)
        k = (rot / np.where(ang > 0, ang, 1.0)[:, None])[agg]
        perp = lev - k * np.einsum("nc,nc->n", k, lev)[:, None]
        tang = np.cross(k, lev)
    th = ang[agg]
    c = (0.5 * th**2 + th**3 / 6.0) * np.linalg.norm(lev, axis=1)
    got = particle_motion(dc, rot.reshape(len(dc), -1), arms, system.pivots, agg)
    for a, b in zip(got, (v, perp, tang, th, c)):
        assert np.allclose(a, b, rtol=1e-13, atol=1e-13 * np.abs(b).max())
    assert got[5] == pytest.approx((np.linalg.norm(v, axis=1) + c).max(), rel=1e-13)
    # the motion it bounds: a particle's first-order displacement is v
    t = 1e-6
    moved = system.positions(*system.moved(t * q)) - system.positions()
    assert np.allclose(moved / t, got[0], rtol=1e-5, atol=1e-5 * np.abs(got[0]).max())


def test_sparse_contact_factor_equals_the_dense_one():
    # beyond sparse_contacts contacts J Jᵀ + εI is factorised as a sparse matrix: the same
    # weights, and the same corrections Jᵀ(J Jᵀ + εI)⁻¹r of the projection, as the dense
    # factor's — also for redundant contacts (a singular J Jᵀ)
    sparse = NewtonOptions(sparse_contacts=0)
    dense = NewtonOptions(sparse_contacts=10**9)
    # (redundant contacts: J Jᵀ + εI amplifies rounding along its null space to ~1e-6
    # relative; independent ones agree to ~1e-12)
    for system, tol in ((RigidSystem(touching(3)), 1e-9), (redundant_rows(), 1e-5)):
        _, f, _ = system.evaluate()
        g = system.gradient(f, system.arms())
        pose = (system.centres, system.rotations)
        out = {}
        for name, options in (("sparse", sparse), ("dense", dense)):
            contacts = Contacts(system, *pose, system.contact_gap, options=options)
            r, jac = contacts.jacobian(*pose)
            _, cols, vals = contacts.rows(*pose)
            factor = contacts._normal_factor(cols, vals)
            assert isinstance(factor, scipy.sparse.linalg.SuperLU) == (name == "sparse")
            res = np.random.default_rng(2).normal(size=len(r)) * 1e-2
            out[name] = (contacts.forces(g), jac.T @ contacts._solve(factor, res))
        assert len(contacts) >= 2
        w, dq = out["dense"]
        assert np.abs(dq).max() > 1e-3  # (a correction to compare)
        assert np.allclose(out["sparse"][0], w, rtol=0, atol=tol * np.abs(w).max())
        assert np.allclose(out["sparse"][1], dq, rtol=0, atol=tol * np.abs(dq).max())


def counted_projection(scale, options):
    """Project a random step of ``scale`` on the 3-aggregate contact scene with ``options``:
    (factorisations of J Jᵀ, largest residual Å, positions)."""
    system = RigidSystem(touching(3))
    contacts = Contacts(system, system.centres, system.rotations, system.contact_gap,
                        options=options)
    assert len(contacts) > 10
    calls = []
    factor = contacts._normal_factor
    contacts._normal_factor = lambda *a: calls.append(1) or factor(*a)
    p = scale * np.random.default_rng(2).normal(size=system.ndof)
    centres, rotations, worst = contacts.project((system.centres, system.rotations), p,
                                                 system.moved(p))
    return len(calls), worst, system.positions(centres, rotations)


def test_the_krylov_projection_reaches_the_refactorised_gauss_newton_pose():
    # a sparse projection's corrections by conjugate gradients, preconditioned by the start's
    # factor: the same end point as the dense Gauss–Newton with a factorisation at every
    # iterate, to the projection's tolerance, and no factorisation but the start's
    sparse = NewtonOptions(sparse_contacts=0)
    dense = NewtonOptions(sparse_contacts=10**9)
    for scale in (0.3, 3.0):
        n_gn, res_gn, pos_gn = counted_projection(scale, dense)
        n_cg, res_cg, pos_cg = counted_projection(scale, sparse)
        assert n_cg == 1 < n_gn  # (the start's factor only)
        assert res_cg <= sparse.project_tolerance and res_gn <= 1e-8
        # (the same end point: up to ~1e-5 Å where conjugate gradients stop short along
        # nearly redundant contacts, a thirty-thousandth of the well's width)
        assert np.abs(pos_cg - pos_gn).max() <= 1e-4
