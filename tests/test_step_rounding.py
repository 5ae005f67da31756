"""The fast paths of a strain step give the bits of their reference forms.

A strain run's frames depend on every rounding of its minimisations (a different last bit in
one trial step changes the path of the next ones), so the shortcuts taken for speed — LAPACK
called directly, compiled passes, BSR arrays instead of scipy matrices, values kept between
calls — must compute exactly what the plain numpy/scipy forms compute.  Each test compares the
two forms to the bit on the same machine.
"""
import numpy as np
import pytest
import scipy.linalg

from ase_vdwcomposite import CompositeCalculator, RigidAggregates
from ase_vdwcomposite.build import random_composite
from ase_vdwcomposite.calculators.bonds import BondTerm, create_bonds
from ase_vdwcomposite.calculators.hessian import BlockHessian
from ase_vdwcomposite.geometry import Scene
from ase_vdwcomposite.rigid.equilibrium import lifted, newton_step
from ase_vdwcomposite.rigid.newton.contacts import Contacts, _rows_normal
from ase_vdwcomposite.rigid.system import RigidSystem


def same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def bonded(seed=2, move=10.0):
    """A 2D scene of aggregates with bonds, moved rigidly off where the bonds were made."""
    atoms = random_composite([4, 4, 3, 3, 2, 1], area_fraction=0.3, seed=seed, min_gap=3 * move)
    state = create_bonds(atoms, horizon=2500.0)
    rng = np.random.default_rng(seed)
    shift = rng.uniform(-move, move, (atoms.get_tags().max() + 1, 3))
    shift[:, 2] = 0
    atoms.positions += shift[atoms.get_tags()]
    atoms.calc = CompositeCalculator(bonds=state, cutoff=2500.0)
    RigidAggregates.attach(atoms)
    return atoms, state


def test_the_bonds_block_hessian_reduces_to_the_bits_of_the_bsr_matrix():
    atoms, _ = bonded()
    system = RigidSystem(atoms)
    _, forces, hess = system.evaluate(hessian=True)
    assert any(isinstance(h, BlockHessian) for h in hess)
    as_bsr = [h.tobsr() if isinstance(h, BlockHessian) else h for h in hess]
    arms = system.arms()
    system.pivots = np.random.default_rng(0).normal(0, 50.0, system.pivots.shape)
    for dense in (True, False):
        a = system.hessian(hess, forces, arms, dense=dense)
        b = system.hessian(as_bsr, forces, arms, dense=dense)
        if not dense:
            a, b = a.toarray(), b.toarray()
        assert same(a, b)


def test_the_bond_term_keeps_its_results_across_calls_and_cells():
    atoms, state = bonded()
    term = BondTerm(state)
    scene = Scene.from_atoms(atoms)
    first = term.compute(scene, forces=True, hessian=True)
    again = term.compute(scene, forces=True, hessian=True)
    fresh = BondTerm(state).compute(scene, forces=True, hessian=True)
    for key in ("energy", "forces", "strain_b", "stress_b"):
        assert same(first[key], again[key]) and same(first[key], fresh[key])
    assert same(first["hessian"].toarray(), fresh["hessian"].toarray())
    # another cell: the inverse and the shifts kept for the first one are not reused
    cell = scene.cell * 1.01
    other = Scene(scene.dim, scene.positions, cell, scene.pbc, scene.tags, np.nan)
    kept = term.compute(other, forces=True)
    new = BondTerm(state).compute(other, forces=True)
    assert same(kept["forces"], new["forces"]) and not same(kept["forces"], first["forces"])


def test_the_newton_step_is_scipy_cho_factor_and_cho_solve():
    rng = np.random.default_rng(1)
    n = 60
    a = rng.normal(size=(n, n))
    h = a @ a.T + n * np.eye(n)
    g = rng.normal(size=n)
    z, _ = np.linalg.qr(rng.normal(size=(n, 2)))
    gz = g - z @ (z.T @ g)
    c = scipy.linalg.cho_factor(lifted(h, z), check_finite=False)
    assert same(newton_step(h, g, z), -scipy.linalg.cho_solve(c, gz, check_finite=False))
    assert same(lifted(h, z, z @ z.T), lifted(h, z))
    with pytest.raises(np.linalg.LinAlgError):
        newton_step(-h, g, z)


def test_pivots_are_the_numpy_mean_of_each_aggregates_distinct_arms():
    atoms, _ = bonded()
    system = RigidSystem(atoms)
    rng = np.random.default_rng(3)
    particles = rng.integers(0, len(atoms), 40)
    system.set_pivots(particles)
    unique = np.unique(particles)
    agg, arms = system.bodies.agg_n[unique], system.arms()[unique]
    count = np.bincount(agg, minlength=system.bodies.naggregates)
    expect = np.zeros_like(system.pivots)
    for c in range(system.dim):
        total = np.bincount(agg, arms[:, c], minlength=system.bodies.naggregates)
        expect[:, c] = np.where(count > 0, total / np.maximum(count, 1), 0.0)
    assert same(system.pivots, expect)
    system.set_pivots([])
    assert not system.pivots.any()


def test_the_contacts_normal_factor_is_scipy_cho_factor():
    atoms, _ = bonded()
    system = RigidSystem(atoms)
    system.evaluate()
    contacts = Contacts(system, system.centres, system.rotations, 2000.0)
    assert len(contacts) > 3
    _, cols, vals = contacts.rows(system.centres, system.rotations)
    c, lower = contacts._normal_factor(cols, vals)
    agg = system.bodies.agg_n
    # the row-form normal matrix, regularised as the factor's docstring says
    a = _rows_normal(cols, vals, np.stack([agg[contacts.j_c], agg[contacts.i_c]], axis=1),
                     system.bodies.naggregates)
    a[np.diag_indices_from(a)] += 1e-10 * max(np.trace(a) / max(len(a), 1), 1e-300)
    ref, ref_lower = scipy.linalg.cho_factor(a, check_finite=False)
    assert lower == ref_lower and same(c, ref)


def test_a_periodic_scene_pins_without_rotational_zero_modes():
    atoms, _ = bonded()
    system = RigidSystem(atoms)
    keep = system.pinned()
    assert system.zero_modes().shape[1] == system.dim
    assert keep is not None and (~keep).sum() == system.dim
    atoms.pbc = False  # (the rotation in the plane is a zero mode too)
    RigidAggregates.attach(atoms)
    open_system = RigidSystem(atoms)
    assert open_system.zero_modes().shape[1] == system.dim + 1
    assert open_system.pinned() is None


def test_the_deformations_target_gaps_match_rows_by_key_as_by_a_sort():
    from types import SimpleNamespace

    from ase_vdwcomposite.protocols import deformation

    rng = np.random.default_rng(4)
    rows0 = np.unique(np.column_stack([rng.integers(0, 60, (400, 2)),
                                       rng.integers(-2, 3, (400, 2))]), axis=0)
    pick = rng.permutation(len(rows0))[:250]
    rows = np.vstack([rows0[pick], np.column_stack([rng.integers(0, 60, (80, 2)),
                                                    rng.integers(-2, 3, (80, 2))])])
    g0 = rng.uniform(-1.0, 5.0, len(rows0))
    nl = SimpleNamespace(npairs=len(rows), i_p=rows[:, 0], j_p=rows[:, 1], S_p=rows[:, 2:])
    _, ids = np.unique(np.vstack([rows0, rows]), axis=0, return_inverse=True)
    ids = ids.reshape(-1)
    gap_of = np.full(ids.max() + 1, np.inf)
    gap_of[ids[:len(rows0)]] = g0
    expect = 0.5 * np.minimum(np.full(len(rows), 3.0), gap_of[ids[len(rows0):]])
    assert same(deformation._targets(nl, (rows0, g0), 3.0, 0.5), expect)


def test_lattice_geometry_gives_new_arrays_of_the_same_bits():
    from ase_vdwcomposite.neighbours import lattice_geometry

    cell = np.array([[3000.0, 10.0], [-20.0, 2500.0]])
    first = lattice_geometry(cell, np.array([True, False]))
    first[0][1] *= 7.0  # (a caller may change them)
    again = lattice_geometry(cell.copy(), [True, False])
    assert again[0][1, 0] != first[0][1, 0]
    lattice, perp = lattice_geometry(cell, [True, True])
    assert same(lattice, cell) and perp.shape == (2,)


def test_a_bond_pattern_is_shared_by_equal_pair_arrays_only():
    from ase_vdwcomposite.calculators.hessian import HessianPattern

    i_b, j_b = np.array([0, 1, 2, 0]), np.array([1, 2, 3, 3])
    first = HessianPattern.of(5, i_b, j_b)
    assert HessianPattern.of(5, i_b.copy(), j_b.copy()) is first
    assert HessianPattern.of(5, i_b, j_b[::-1].copy()) is not first
    assert HessianPattern.of(6, i_b, j_b) is not first
    plain = HessianPattern(5, i_b, j_b)
    for name in ("indptr", "indices", "slot_ij", "slot_ji", "slot_d"):
        assert same(getattr(first, name), getattr(plain, name))


def _plain_rebuild(nl, positions, cell, pbc, tags):
    """The neighbour list's build in its plain numpy form: the arrays it stores."""
    from ase_vdwcomposite import neighbours as nb

    n, d = positions.shape
    rl = nl.cutoff + nl.skin
    lattice, perp = nb.lattice_geometry(cell, pbc)
    frac = positions @ np.linalg.inv(lattice)
    wrap = np.zeros((n, d), dtype=np.int64)
    wrap[:, pbc] = np.floor(frac[:, pbc]).astype(np.int64)
    frac = frac - wrap
    for k in np.flatnonzero(~pbc):
        lo, hi = frac[:, k].min(initial=0.0), frac[:, k].max(initial=0.0)
        span = hi - lo + 1.0
        lattice[k] *= span
        perp[k] *= span
        frac[:, k] = (frac[:, k] - lo) / span
    nbins = np.floor(np.clip(perp / rl, 1, max(8 * n, 64))).astype(np.int64)
    while np.prod(nbins) > max(8 * n, 64):
        nbins = np.maximum(1, nbins // 2)
    reach = np.ceil(rl * nbins / perp).astype(np.int64)
    reach[~pbc] = np.minimum(reach[~pbc], nbins[~pbc])
    body = nb.aggregate_images(positions, cell, pbc, tags, nl.contact, nl.contact_tolerance)
    smax = np.where(pbc, reach // nbins + 1, 0).astype(np.int64)
    i_p, j_p, sid_p, count = nb._build(frac, lattice, pbc, nbins, reach, smax, tags,
                                       wrap + body, rl * rl, 10**6)
    indptr, i_p, j_p, sid_p = nb._sort_by_first(n, i_p[:count], j_p[:count], sid_p[:count])
    grids = np.meshgrid(*[np.arange(-m, m + 1) for m in smax], indexing="ij")
    shift_s = np.stack([g.ravel() for g in grids], axis=1)
    return dict(indptr_n=indptr, i_p=i_p, j_p=j_p, sid_p=sid_p, shift_s=shift_s,
                shift_sc=shift_s @ cell, wrap_n=wrap, wrap_nc=wrap @ cell, images_n=body)


@pytest.mark.parametrize("pbc", [(True, True), (True, False), (False, False)])
def test_the_neighbour_list_build_gives_the_arrays_of_its_numpy_form(pbc):
    from ase_vdwcomposite.neighbours import NeighbourList

    atoms = random_composite([4, 4, 3, 3, 2, 1], area_fraction=0.3, seed=3)
    rng = np.random.default_rng(0)
    pbc = np.array(pbc)
    tags = atoms.get_tags().astype(np.int64)
    cell = atoms.cell.array[:2, :2].copy()
    cell[0, 1] = 0.1 * cell[1, 1]  # (triclinic)
    radius = atoms.info["radius"]
    pairs = []
    for cutoff, shift in ((6.0 * radius, 0.0), (0.9 * cell[0, 0], 0.37), (3.0 * radius, -1.3)):
        # (rigidly moved out of the cell: wrapped images on the periodic axes)
        pos = atoms.positions[:, :2] + shift * cell[0] + rng.normal(0, 1e-9, 2)
        nl = NeighbourList(cutoff, 0.1 * radius, 2.0 * radius)
        nl.update(pos, cell, pbc, tags)
        expect = _plain_rebuild(nl, pos, cell, pbc, tags)
        pairs.append(nl.npairs)
        for name, value in expect.items():
            assert same(getattr(nl, name), value), name
    assert min(pairs) > 0 and max(pairs) > 2 * len(pos)  # (and several images in one)


def test_the_contact_vectors_are_numpys_fancy_indexed_differences():
    atoms, _ = bonded()
    system = RigidSystem(atoms)
    system.evaluate()
    contacts = Contacts(system, system.centres, system.rotations, 2000.0)
    assert len(contacts) > 3
    moved = system.moved(np.random.default_rng(1).normal(0, 30.0, system.ndof))
    pos = system.positions(*moved)
    x = contacts._vectors(*moved)
    assert same(x, pos[contacts.j_c] - pos[contacts.i_c] + contacts.offset_cd)
    # (and the joined contacts' offsets, concatenated)
    both = contacts.joined(Contacts(system, *moved, 0.0, sel=np.array([0, 2])))
    assert same(both._vectors(*moved), pos[both.j_c] - pos[both.i_c] + both.offset_cd)


def test_the_step_bounds_near_pairs_are_the_searchsorted_subset():
    from ase_vdwcomposite.rigid.system import _close_pairs, _subset_csr

    atoms, _ = bonded()
    system = RigidSystem(atoms)
    system.evaluate()
    nl = system._vdw.pair_list()
    w = system.positions() - nl.wrap_nc
    sizes = []
    r = np.linalg.norm(system.pair_vectors()[2], axis=1)
    for reach in (*np.quantile(r, [0.2, 0.6]), 1e9):
        sel = _close_pairs(w, nl.indptr_n, nl.j_p, nl.sid_p, nl.shift_sc, reach)
        sizes.append(len(sel))
        indptr, j_s, sid_s = _subset_csr(len(w), nl.i_p, nl.j_p, nl.sid_p, sel)
        assert same(indptr, np.searchsorted(nl.i_p[sel], np.arange(len(w) + 1)).astype(np.int64))
        assert same(j_s, nl.j_p[sel]) and same(sid_s, nl.sid_p[sel])
    assert 0 < sizes[0] < sizes[1] < sizes[2] == nl.npairs  # (subsets, then all)


def test_the_lowest_mode_is_scipy_eigh_of_the_lifted_hessian():
    from ase_vdwcomposite.rigid.equilibrium import lowest_mode

    atoms, _ = bonded()
    system = RigidSystem(atoms)
    _, forces, hess = system.evaluate(hessian=True)
    h = system.hessian(hess, forces, system.arms())
    zero = system.zero_modes()
    lam, vec = lowest_mode(h, zero)
    ref_lam, ref_vec = scipy.linalg.eigh(lifted(h, zero), subset_by_index=[0, 0],
                                         check_finite=False)
    assert same(np.float64(lam), np.float64(ref_lam[0])) and same(vec, ref_vec[:, 0])
    # (and on matrices of other sizes, indefinite ones too)
    for n in (1, 2, 7, 40):
        a = np.random.default_rng(n).normal(size=(n, n))
        a = a + a.T
        lam, vec = lowest_mode(a, np.zeros((n, 0)))
        ref_lam, ref_vec = scipy.linalg.eigh(a, subset_by_index=[0, 0], check_finite=False)
        assert same(np.float64(lam), np.float64(ref_lam[0])) and same(vec, ref_vec[:, 0])


def test_selected_pair_vectors_and_contact_offsets_are_their_numpy_forms():
    atoms, _ = bonded()
    system = RigidSystem(atoms)
    system.evaluate()
    nl = system._vdw.pair_list()
    pose = system.moved(np.random.default_rng(2).normal(0, 30.0, system.ndof))
    pos = system.positions(*pose)
    w = pos - nl.wrap_nc
    for sel in (np.array([3, 0, 7, 7]), np.arange(nl.npairs), np.zeros(0, dtype=np.int64)):
        i_p, j_p, x = system.pair_vectors(*pose, sel=sel)
        ri, rj, rs = nl.i_p[sel], nl.j_p[sel], nl.sid_p[sel]
        assert same(i_p, ri) and same(j_p, rj)
        assert same(x, w[rj] + nl.shift_sc[rs] - w[ri])
    mask = np.zeros(nl.npairs, bool)
    mask[[1, 4]] = True  # (a mask picks the same pairs)
    assert same(system.pair_vectors(*pose, sel=mask)[2], system.pair_vectors(*pose, [1, 4])[2])
    contacts = Contacts(system, *pose, 2000.0)
    assert len(contacts) > 3
    _, _, x = system.pair_vectors(*pose, sel=system.close_pairs(2000.0, *pose))
    assert same(contacts.offset_cd, x - (pos[contacts.j_c] - pos[contacts.i_c]))


def test_the_systems_positions_are_the_bodies_positions_from_its_shared_arms():
    atoms, _ = bonded()
    system = RigidSystem(atoms)
    for seed in range(3):
        pose = system.moved(np.random.default_rng(seed).normal(0, 30.0, system.ndof))
        arms = system.arms(pose[1])  # (arms first: positions then reuse them)
        pos = system.positions(*pose)
        assert same(pos, system.bodies.positions(*pose) - system.images_nc)
        assert system.arms(pose[1]) is arms
    pose = system.moved(np.ones(system.ndof))
    assert same(system.positions(*pose), system.bodies.positions(*pose) - system.images_nc)
    assert same(system.arms(pose[1]), system.bodies.arms(pose[1]))


def test_a_step_about_the_pivots_is_the_plain_rigid_motion_formula():
    from ase_vdwcomposite.rigid.bodies import rotation_matrices

    atoms, _ = bonded()
    system = RigidSystem(atoms)
    system.set_pivots(np.arange(0, len(atoms), 3))
    assert system.pivots.any()
    q = np.random.default_rng(4).normal(0, 30.0, system.ndof)
    for pivots in (True, False, 0.5 * system.pivots):
        centres, rotations = system.moved(q, pivots=pivots)
        dc, rot = system.split(q)
        rmat = rotation_matrices(rot, 2)
        o = system.pivots if pivots is True else pivots
        shift = 0.0 if o is False else \
            o + rot[:, None] * np.stack([-o[:, 1], o[:, 0]], -1) - np.einsum("aij,aj->ai", rmat, o)
        assert same(centres, system.centres + dc + shift)
        assert same(rotations, rotation_matrices(rot, 2) @ system.rotations)


def test_a_frame_records_the_results_of_its_own_atoms_not_of_an_earlier_state():
    from ase_vdwcomposite.protocols import Protocol
    from ase_vdwcomposite.protocols.runner import _record, _settings

    atoms, state = bonded()
    calc = atoms.calc
    settings = _settings(atoms, Protocol.paper(), dict(cutoff=2500.0), 1e-3, "newton", 100)
    before = (calc.get_potential_energy(atoms), calc.get_forces(atoms), calc.get_stress(atoms))
    tags = atoms.get_tags()
    atoms.positions[tags == tags[0]] += [3.0, -2.0, 0.0]  # one aggregate moved rigidly
    frame = _record(atoms, calc, state, 1, settings, None, None)
    energy, forces, stress = (calc.get_potential_energy(atoms), calc.get_forces(atoms),
                              calc.get_stress(atoms))
    assert energy != before[0] and not same(forces, before[1]) and not same(stress, before[2])
    assert frame.get_potential_energy() == energy and same(frame.get_stress(), stress)
    assert same(frame.info["particle_forces"], forces)
    terms = calc.get_energy_terms(atoms)
    assert frame.info["energy_vdw"] == terms["vdw"] and frame.info["energy_bonds"] == terms["bonds"]
    assert frame.info["bond_stress_sum"] == calc.get_bond_results(atoms)["stress_sum"]


def test_bodies_from_positions_are_the_bodies_of_the_plain_two_step_form():
    from ase_vdwcomposite.rigid.bodies import RigidBodies, group

    line = [[0, 0], [1000, 0], [2000, 0]]
    tri = [[5000, 0], [6000, 0], [5500, 866.0254037844386]]
    pos = np.array(line + tri + [[9000, 9000]], dtype=float) + 0.1234567
    tags = [3, 3, 3, 1, 1, 1, 7]
    masses = np.array([1.0, 2.0, 3.0, 12.0, 12.0, 1.5, 4.0])
    bodies, centres = RigidBodies.from_positions(pos, tags, masses)
    agg, _ = group(tags)
    plain_centres = RigidBodies(agg, np.zeros_like(pos), masses).centres(pos)
    plain = RigidBodies(agg, pos - plain_centres[agg], masses)
    assert same(centres, plain_centres)
    for name in ("agg_n", "body_n", "masses_n", "mass_a", "count_a", "rank_a"):
        assert same(getattr(bodies, name), getattr(plain, name)), name
    assert bodies.rank_a.tolist() == [2, 1, 0] and bodies.rotational_dof().tolist() == [1, 1, 0]
    for a, b in zip(bodies.fit(pos), plain.fit(pos)):
        assert same(a, b)


def test_a_systems_terms_use_the_cutoff_read_from_the_atoms_themselves():
    # RigidSystem hands the constraint's scene to terms_for; the "auto" cutoff must be the
    # one a fresh calculator derives from the atoms alone (a 2D cell: the density is the area's)
    atoms = random_composite([4, 4, 3, 3, 2, 1], area_fraction=0.3, seed=4)
    atoms.calc = CompositeCalculator()
    RigidAggregates.attach(atoms)
    system = RigidSystem(atoms)
    alone = CompositeCalculator().terms_for(atoms)
    cut = [t.cutoff.cutoff for t in system.terms if hasattr(t, "cutoff")]
    assert cut and same(cut, [t.cutoff.cutoff for t in alone if hasattr(t, "cutoff")])
    assert same(cut[0], CompositeCalculator().cutoff_at(
        len(atoms) / abs(np.linalg.det(atoms.cell.array[:2, :2])), 2))
