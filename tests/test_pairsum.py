"""The bulk pair loop (calculators/pairsum.py) against the single-pair kernel, pair class by
pair class: near contact, the well, NEAR (2R < r < 4R, batched), MID, FAR and the switch."""
import numpy as np
import pytest
from ase import Atoms

from ase_vdwcomposite import CompositeCalculator, Everaers, OverlapError, units
from ase_vdwcomposite.potentials.cutoff import apply_cutoff

R = units.PAPER_RADIUS


def isolated_pairs(r, spacing):
    """Two-particle aggregates at centre distances ``r`` (Å), each pair ``spacing`` Å from the
    next (beyond the cutoff), in a 2D non-periodic cell; atoms 2k and 2k+1 form pair k."""
    m = len(r)
    side = int(np.ceil(np.sqrt(m)))
    k = np.arange(m)
    base = np.stack([(k % side) * spacing, (k // side) * spacing, 0 * k], 1).astype(float)
    ang = np.random.default_rng(0).uniform(0, 2 * np.pi, m)
    other = base + np.stack([r * np.cos(ang), r * np.sin(ang), 0 * r], 1)
    pos = np.empty((2 * m, 3))
    pos[0::2], pos[1::2] = base, other
    atoms = Atoms("C" * 2 * m, positions=pos, cell=[side * spacing, side * spacing, 2 * R],
                  pbc=False)
    atoms.set_tags(np.arange(2 * m))
    atoms.info["radius"] = R
    return atoms


@pytest.mark.parametrize("cutoff, mode", [(4000.0, "smooth"), (1900.0, "smooth"),
                                          (3000.0, "truncate")])
def test_every_pair_class_equals_the_single_pair_kernel(cutoff, mode):
    rng = np.random.default_rng(3)
    r = np.concatenate([
        2 * R * (1 + np.geomspace(1e-6, 1e-2, 300)),  # near contact
        2 * R + units.PAPER_SIGMA * rng.uniform(0.3, 6.0, 300),  # the well
        rng.uniform(2 * R, 4 * R, 900),  # NEAR, more than one chunk of 512
        rng.uniform(4 * R, cutoff + 200.0, 700)])  # MID, FAR, the switch, beyond the cutoff
    atoms = isolated_pairs(rng.permutation(r), 2 * r.max() + cutoff + 1000.0)
    calc = CompositeCalculator(cutoff=cutoff, cutoff_mode=mode)
    atoms.calc = calc
    energy = atoms.get_potential_energy()
    f = atoms.get_forces()
    c = calc.terms[0].cutoff.vector(calc.terms[0].potential)
    pot = Everaers(R, units.PAPER_SIGMA, units.PAPER_HAMAKER)
    d = atoms.positions[1::2] - atoms.positions[0::2]
    rr = np.linalg.norm(d, axis=1)
    u, du = np.zeros(len(rr)), np.zeros(len(rr))
    for k, x in enumerate(rr):
        a, b, e = pot.single(x)
        u[k], g, _ = apply_cutoff(x * x, x, a, b / x, e, c)
        du[k] = g * x
    # near contact a rounding of r is amplified by r/h (≤ 1e6 here): rtol 1e-9
    assert energy == pytest.approx(u.sum(), rel=1e-9)
    scale = np.abs(du).max()
    # force on the second particle of each pair: −U'(r) r̂
    np.testing.assert_allclose(f[1::2, :2], -(du / rr)[:, None] * d[:, :2], rtol=1e-9,
                               atol=1e-12 * scale)
    np.testing.assert_allclose(f[0::2], -f[1::2], rtol=0, atol=1e-15 * scale)


def test_an_overlap_among_batched_near_pairs_is_named():
    r = np.full(700, 3.0 * R)  # NEAR pairs
    r[600] = 2 * R - 0.25  # pair 600, atoms 1200 and 1201, behind two chunks of NEAR pairs
    atoms = isolated_pairs(r, 5000.0)
    atoms.calc = CompositeCalculator(cutoff=4000.0)
    with pytest.raises(OverlapError, match=r"atoms 1200 and 1201.*-0\.25"):
        atoms.get_potential_energy()


def test_the_class_order_is_a_permutation_and_survives_an_outside_rebuild():
    """The pair sum visits pairs grouped by class (class_order, once per list build); the sums
    are those of list order to rounding, and a rebuild of the list by someone else (the
    list is public: RigidSystem bounds steps with it) is noticed, by the order and by the
    Hessian pattern."""
    from ase_vdwcomposite.build import random_composite
    from ase_vdwcomposite.calculators.pairsum import (EMPTY_HDATA, EMPTY_SLOTS, class_order,
                                                      everaers_sum)
    from ase_vdwcomposite.geometry import Scene
    atoms = random_composite([6, 4, 3, 2, 1] * 6, area_fraction=0.3, seed=5, min_gap=1.0)
    calc = CompositeCalculator(cutoff=4000.0)
    atoms.calc = calc
    e0 = atoms.get_potential_energy()
    calc.get_property("hessian", atoms)  # the pattern of this list
    term = calc.terms[0]
    nl, scene = term.neighbours, Scene.from_atoms(atoms)
    pos = scene.positions - nl.wrap_nc
    params, vector = term.potential.params, term.cutoff.vector(term.potential)
    walk = class_order(pos, nl.i_p, nl.j_p, nl.sid_p, nl.shift_sc, params, vector)
    order = walk[0]
    assert sorted(order) == list(range(nl.npairs))
    for got, want in zip(walk[1:], (nl.i_p, nl.j_p, nl.sid_p)):
        np.testing.assert_array_equal(got, want[order])
    d = pos[nl.j_p] + nl.shift_sc[nl.sid_p] - pos[nl.i_p]
    r = np.linalg.norm(d, axis=1)[order]
    rep = term.potential.r_rep
    code = np.where(r >= 4000.0, 3, np.where(r >= max(4 * R, rep), 0,
                                             np.where((r >= 4 * R) & (r < rep), 1, 2)))
    assert set(code) == {0, 1, 2, 3} and (np.diff(code) >= 0).all()  # FAR, MID, OTHERS, beyond
    args = (nl.shift_sc, params, vector, 1, False, 0, EMPTY_SLOTS, EMPTY_SLOTS, EMPTY_HDATA,
            EMPTY_HDATA)
    a = everaers_sum[2](pos, *walk, *args)
    b = everaers_sum[2](pos, np.arange(nl.npairs), nl.i_p.astype(np.int32), nl.j_p, nl.sid_p,
                        *args)
    assert a[0] == pytest.approx(e0, rel=1e-13) and b[0] == pytest.approx(e0, rel=1e-13)
    np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-13 * np.abs(b[1]).max())
    # someone else rebuilds the term's list for moved atoms: the next energy is still right
    moved = atoms.copy()
    moved.positions[:, 0] += np.where(moved.get_tags() == 4, 1000.0, 0.0)
    npairs = nl.npairs
    assert nl.update(Scene.from_atoms(moved).positions, scene.cell, scene.pbc, scene.tags)
    assert nl.npairs != npairs  # another list: the old order would miss or repeat pairs
    fresh = moved.copy()
    fresh.calc = CompositeCalculator(cutoff=4000.0)
    assert calc.get_potential_energy(moved) == pytest.approx(fresh.get_potential_energy(),
                                                             rel=1e-13)
    # and so is the Hessian pattern (made once per list, like the order)
    h, h0 = calc.get_property("hessian", moved), fresh.calc.get_property("hessian", fresh)
    np.testing.assert_allclose(h.toarray(), h0.toarray(), rtol=0,
                               atol=1e-12 * abs(h0).max())
