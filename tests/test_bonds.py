"""Viscoelastic bonds: creation, the term's derivatives (FD, 2D and 3D, also in rigid-body
coordinates), the calculator's handling of the state, wrapping, storage, a strain cycle."""
from dataclasses import replace

import numpy as np
import pytest
from ase import Atoms
from ase.io import Trajectory, read

from ase_vdwcomposite import CompositeCalculator, RigidAggregates, units
from ase_vdwcomposite.build import random_composite
from ase_vdwcomposite.calculators.bonds import (DEFAULT_BOND_AREA, BondState, BondTerm,
                                                advance, bond_strains, create_bonds)
from ase_vdwcomposite.geometry import Scene
from ase_vdwcomposite.testing import numerical_forces, numerical_hessian, numerical_stress
from ase_vdwcomposite.potentials.everaers import Everaers
from ase_vdwcomposite.potentials.prony import Prony
from ase_vdwcomposite.rigid.system import RigidSystem

KW = dict(cutoff=2500.0)
TWO = Prony.from_mpa(g_inf=1.0, g=(10.0, 3.0), tau=(1.0, 30.0))


def strained(dim, seed=0, history=True, move=10.0):
    """Aggregates with bonds created where they stand, then moved rigidly by up to ``move`` Å,
    with a non-trivial history (ε_n, h_k) and an open step of 0.7 s."""
    atoms = random_composite([4, 4, 3, 3, 2, 1], area_fraction=0.3 if dim == 2 else 0.15,
                             dim=dim, seed=seed, min_gap=3 * move)
    state = create_bonds(atoms, horizon=2500.0, prony=TWO)
    assert state.nbonds > 10
    rng = np.random.default_rng(seed)
    if history:
        b = state.nbonds
        state = replace(state, eps_b=rng.normal(0, 0.01, b),
                        h_bk=rng.normal(0, 0.05, (b, 2)) * units.MPa, dt=0.7)
    shift = rng.uniform(-move, move, (atoms.get_tags().max() + 1, 3))
    if dim == 2:
        shift[:, 2] = 0
    atoms.positions += shift[atoms.get_tags()]
    atoms.calc = CompositeCalculator(bonds=state, **KW)
    return atoms, state


def test_bonds_join_different_aggregates_within_the_horizon():
    atoms = random_composite([4, 4, 3, 3, 2, 1], area_fraction=0.3, seed=3, min_gap=5.0)
    state = create_bonds(atoms, horizon=2500.0)
    tags = atoms.get_tags()
    assert state.nbonds > 0 and state.dim == 2 and state.natoms == len(atoms)
    D = atoms.positions[state.j_b, :2] - atoms.positions[state.i_b, :2] \
        + state.S_b @ atoms.cell.array[:2, :2]
    r = np.linalg.norm(D, axis=1)
    assert np.allclose(r, state.r0_b, rtol=1e-14)
    assert r.max() < 2500.0
    # different aggregates, or an aggregate and a periodic image of itself
    same = tags[state.i_b] == tags[state.j_b]
    assert not np.any(same & ~state.S_b.any(axis=1))
    # every inter-aggregate pair within the horizon, found by brute force over images
    want = set()
    for i in range(len(atoms)):
        for j in range(i, len(atoms)):
            for sx in (-1, 0, 1):
                for sy in (-1, 0, 1):
                    if i == j and (sx, sy) <= (0, 0):
                        continue
                    if tags[i] == tags[j] and (sx, sy) == (0, 0):
                        continue
                    d = atoms.positions[j, :2] - atoms.positions[i, :2] \
                        + np.array([sx, sy]) @ atoms.cell.array[:2, :2]
                    if np.linalg.norm(d) < 2500.0:
                        want.add((i, j, sx, sy))
    got = {(int(i), int(j), int(s[0]), int(s[1])) if i <= j else
           (int(j), int(i), -int(s[0]), -int(s[1]))
           for i, j, s in zip(state.i_b, state.j_b, state.S_b)}
    assert got == want
    # a new state is unstrained, exactly
    assert not bond_strains(state, atoms).any()
    atoms.calc = CompositeCalculator(bonds=state, **KW)
    assert atoms.calc.get_energy_terms(atoms)["bonds"] == 0.0
    assert atoms.calc.get_bond_results()["stress_sum"] == 0.0


def test_default_cross_section_matches_the_largest_vdw_attraction():
    pot = Everaers(units.PAPER_RADIUS, units.PAPER_SIGMA, units.PAPER_HAMAKER)
    r = np.linspace(pot.minimum()[0], pot.minimum()[0] + 3.0, 30001)
    f_max = pot.first_derivative(r).max()
    assert f_max == pytest.approx(3.264, abs=1e-3)
    # a relaxed bond (G∞ = 1 MPa) at unit strain pulls with the largest vdW force
    assert DEFAULT_BOND_AREA * Prony.paper().g_inf == pytest.approx(f_max, rel=1e-3)


def term_energy(term, atoms):
    return term.compute(Scene.from_atoms(atoms))["energy"]


@pytest.mark.parametrize("dim", [2, 3])
def test_bond_term_forces_virial_hessian_by_finite_differences(dim):
    atoms, state = strained(dim)
    term = BondTerm(state)
    scene = Scene.from_atoms(atoms)
    out = term.compute(scene, forces=True, virial=True, hessian=True)
    assert out["energy"] > 0
    f = out["forces"]
    # forces are −∇E (central differences of the term alone)
    h = 1e-3
    fd = np.zeros_like(f)
    for i in range(len(atoms)):
        for k in range(dim):
            a = atoms.copy()
            a.positions[i, k] += h
            ep = term_energy(term, a)
            a.positions[i, k] -= 2 * h
            fd[i, k] = -(ep - term_energy(term, a)) / (2 * h)
    assert np.abs(fd - f).max() < 1e-7 * np.abs(f).max()
    # virial = Σ D ⊗ ∂E/∂D: derivative of E under an affine strain
    eps = 1e-7
    for a_, b_ in [(0, 0), (0, 1), (1, 1)] + ([(2, 2), (0, 2)] if dim == 3 else []):
        e = np.zeros((3, 3))
        e[a_, b_] += 0.5 * eps
        e[b_, a_] += 0.5 * eps
        vals = []
        for sign in (1, -1):
            a = atoms.copy()
            a.set_cell(atoms.cell.array @ (np.eye(3) + sign * e), scale_atoms=False)
            a.positions = atoms.positions @ (np.eye(3) + sign * e)
            vals.append(term_energy(term, a))
        assert (vals[0] - vals[1]) / (2 * eps) == pytest.approx(
            out["virial"][a_, b_], rel=1e-6, abs=1e-9 * np.abs(out["virial"]).max())
    # Hessian columns by differences of the forces
    H = out["hessian"].toarray()
    assert np.allclose(H, H.T, atol=1e-14 * np.abs(H).max())
    for i in range(0, len(atoms), 2):
        for k in range(dim):
            fs = []
            for sign in (1, -1):
                a = atoms.copy()
                a.positions[i, k] += sign * h
                fs.append(Scene.from_atoms(a).embed(
                    term.compute(Scene.from_atoms(a), forces=True)["forces"]).ravel())
            col = -(fs[0] - fs[1]) / (2 * h)
            assert np.abs(col - H[:, 3 * i + k]).max() < 1e-7 * np.abs(H).max()
    if dim == 2:  # no z coupling in a 2D scene
        assert not H[2::3].any() and not H[:, 2::3].any()


@pytest.mark.parametrize("dim", [2, 3])
def test_calculator_with_bonds_by_finite_differences(dim):
    atoms, state = strained(dim, seed=1)
    calc = atoms.calc
    terms = calc.get_energy_terms(atoms)
    assert set(terms) == {"vdw", "bonds"} and terms["bonds"] > 0
    assert atoms.get_potential_energy() == pytest.approx(terms["vdw"] + terms["bonds"],
                                                         rel=1e-14)
    f = atoms.get_forces()
    idx = list(range(0, len(atoms), 3))
    fd = numerical_forces(atoms, calc, idx, d=1e-3, dims=dim)
    assert np.abs(fd - f[idx]).max() < 1e-6 * np.abs(f).max()
    s = atoms.get_stress()
    comps = [0, 1, 5] if dim == 2 else range(6)
    fs = numerical_stress(atoms, calc, d=1e-7, components=comps)
    assert np.abs(fs[list(comps)] - s[list(comps)]).max() < 1e-5 * np.abs(s).max()
    H = calc.get_property("hessian", atoms).toarray()
    if dim == 3:
        cols = numerical_hessian(atoms, calc, indices=[0, 5, 9], d=1e-3)
        want = H[:, [3 * i + k for i in (0, 5, 9) for k in range(3)]]
    else:  # in-plane columns only: a z displacement would make the scene 3D
        cols, want = [], []
        for i in (0, 5, 9):
            for k in range(2):
                fs = []
                for sign in (1, -1):
                    a = atoms.copy()
                    a.positions[i, k] += sign * 1e-3
                    a.calc = calc
                    fs.append(a.get_forces().ravel())
                cols.append(-(fs[0] - fs[1]) / 2e-3)
                want.append(H[:, 3 * i + k])
        cols, want = np.array(cols), np.array(want)
    assert np.abs(cols - want).max() < 1e-6 * np.abs(H).max()


@pytest.mark.parametrize("dim", [2, 3])
def test_rigid_body_gradient_and_hessian_with_bonds(dim):
    atoms, state = strained(dim, seed=2)
    RigidAggregates.attach(atoms)
    system = RigidSystem(atoms)
    assert [t.name for t in system.terms] == ["vdw", "bonds"]
    e0, f, hess = system.evaluate(hessian=True)
    arms = system.arms()
    g = system.gradient(f, arms)
    h = system.hessian(hess, f, arms)
    # the sparse form (the bonds' particle blocks summed per pair of aggregates) is the same
    hs = system.hessian(hess, f, arms, dense=False).toarray()
    assert np.allclose(hs, h, rtol=1e-12, atol=1e-12 * np.abs(h).max())

    def energy(q):
        return system.evaluate(*system.moved(q))[0]

    n = system.ndof
    step = 1e-3
    fd_g = np.array([(energy(step * e) - energy(-step * e)) / (2 * step) for e in np.eye(n)])
    assert np.allclose(g, fd_g, rtol=1e-6, atol=1e-7 * np.abs(g).max())
    rng = np.random.default_rng(0)
    for _ in range(4):
        v, w = rng.normal(size=n), rng.normal(size=n)
        hh = 4e-3
        fd = (energy(hh * (v + w)) - energy(hh * (v - w)) - energy(hh * (w - v))
              + energy(-hh * (v + w))) / (4 * hh * hh)
        assert fd == pytest.approx(v @ h @ w, rel=1e-4, abs=1e-6 * np.abs(h).max())


def test_calculate_never_advances_and_set_bonds_invalidates():
    atoms, state = strained(2, seed=4)
    calc = atoms.calc
    before = state.todict()
    e1 = atoms.get_potential_energy()
    f1 = atoms.get_forces()
    calc.get_property("hessian", atoms)
    atoms.get_stress()
    e2 = CompositeCalculator(bonds=state, **KW).get_potential_energy(atoms.copy())
    assert e1 == e2 and atoms.get_potential_energy() == e1
    after = state.todict()
    for k, v in before.items():
        assert np.array_equal(np.asarray(v), np.asarray(after[k])) if not isinstance(v, dict) \
            else v == after[k]
    with pytest.raises(ValueError):
        state.eps_b[0] = 1.0  # read-only arrays: the state is a value
    # a new state changes the energy at the same positions: the cache is dropped
    calc.set_bonds(state.with_step(5.0))
    assert atoms.get_potential_energy() != e1
    calc.set_bonds(None)
    assert list(calc.get_energy_terms(atoms)) == ["vdw"]
    assert [t.name for t in calc.terms] == ["vdw"]
    calc.set_bonds(state)
    assert atoms.get_potential_energy() == e1
    assert np.array_equal(atoms.get_forces(), f1)
    calc.set(cutoff=2400.0)  # parameters rebuild the vdW term and keep the bonds
    assert [t.name for t in calc.terms] == ["vdw", "bonds"]
    with pytest.raises(TypeError, match="BondState"):
        calc.set_bonds({"i_b": []})


def test_no_bonds_costs_nothing():
    atoms = random_composite([3, 2, 1], area_fraction=0.05, seed=1, min_gap=5.0)
    empty = create_bonds(atoms, horizon=1000.5)  # nothing within 2R + 0.5 Å
    assert empty.nbonds == 0
    calc = CompositeCalculator(bonds=empty, **KW)
    assert [t.name for t in calc.terms] == ["vdw"]
    atoms.calc = calc
    ref = atoms.copy()
    ref.calc = CompositeCalculator(**KW)
    assert atoms.get_potential_energy() == ref.get_potential_energy()
    assert calc.get_bond_results()["stress_sum"] == 0.0
    assert advance(empty.with_step(1.0), atoms).time == 1.0


@pytest.mark.parametrize("dim", [2, 3])
def test_a_bond_stays_the_same_bond_when_atoms_wrap(dim):
    atoms, state = strained(dim, seed=5)
    e = atoms.calc.get_energy_terms(atoms)["bonds"]
    eps = bond_strains(state, atoms)
    wrapped = atoms.copy()
    wrapped.wrap()
    assert not np.allclose(wrapped.positions, atoms.positions)  # something did wrap
    wrapped.calc = CompositeCalculator(bonds=state, **KW)
    assert wrapped.calc.get_energy_terms(wrapped)["bonds"] == pytest.approx(e, rel=1e-10)
    assert np.allclose(bond_strains(state, wrapped), eps, rtol=0, atol=1e-12)
    # advancing at wrapped positions re-references the images; strains carry on
    nxt = advance(state, wrapped)
    assert np.allclose(nxt.eps_b, eps, atol=1e-12)
    assert np.allclose(bond_strains(nxt, wrapped), eps, atol=1e-12)
    assert np.allclose(bond_strains(nxt, atoms), eps, atol=1e-12)


def test_state_round_trips_through_a_trajectory(tmp_path):
    atoms, state = strained(3, seed=6)
    frame = atoms.copy()
    frame.info["bonds"] = state.todict()
    with Trajectory(tmp_path / "s.traj", "w") as t:
        t.write(frame)
    back = BondState.fromdict(read(tmp_path / "s.traj").info["bonds"])
    for k, v in state.todict().items():
        w = back.todict()[k]
        if isinstance(v, np.ndarray):
            assert v.dtype == w.dtype and np.array_equal(v, w), k
        else:
            assert v == w, k
    assert back.prony == state.prony
    e = CompositeCalculator(bonds=back, **KW).get_potential_energy(atoms.copy())
    assert e == atoms.get_potential_energy()


def test_bad_states_name_the_problem():
    atoms, state = strained(2, seed=7, history=False)
    with pytest.raises(ValueError, match="rest length"):
        replace(state, r0_b=np.where(np.arange(state.nbonds) == 3, 0.0, state.r0_b))
    with pytest.raises(ValueError, match="indices"):
        replace(state, j_b=state.j_b + len(atoms))
    with pytest.raises(ValueError, match="dt"):
        state.with_step(-1.0)
    with pytest.raises(ValueError, match="horizon"):
        create_bonds(atoms, horizon=-1.0)
    small = atoms[:10]
    small.calc = CompositeCalculator(bonds=state, **KW)
    with pytest.raises(ValueError, match="atoms"):
        small.get_potential_energy()


def test_single_bond_strain_cycle_against_the_closed_form():
    """Two particles pulled apart and back along x (the paper's cycle, scaled): the bond force
    and the reported stress follow the hereditary integral; the energies are as documented."""
    r0 = 3000.0  # beyond the vdW cutoff, so that only the bond acts
    atoms = Atoms("C2", positions=[[0, 0, 0], [r0, 0, 0]], cell=[40000, 40000, 1000],
                  pbc=(True, True, False), tags=[0, 1])
    atoms.info["radius"] = 500.0
    state = create_bonds(atoms, horizon=r0 + 1, prony=TWO)
    assert state.nbonds == 1
    calc = CompositeCalculator(cutoff=2500.0)
    atoms.calc = calc
    knots_t, knots_e = [0.0, 20.0, 140.0, 160.0, 280.0], [0.0, 0.5, 0.5, 0.0, 0.0]
    times = np.arange(1.0, 281.0)
    strains = np.interp(times, knots_t, knots_e)
    sig, force, elastic, energy, w_ref = [], [], [], [], []
    for t, e in zip(times, strains):
        state = state.with_step(1.0)
        calc.set_bonds(state)
        atoms.positions[1, 0] = r0 * (1 + e)
        f = atoms.get_forces()
        res = calc.get_bond_results()
        sig.append(res["stress"][0])
        force.append(f[1, 0])
        elastic.append(res["elastic_energy"])
        energy.append(calc.get_energy_terms()["bonds"])
        w_ref.append(TWO.step_potential(e, state.eps_b[0], state.h_bk, 1.0)[0][0])
        assert f[0, 0] == -f[1, 0]
        state = advance(state, atoms)
        assert state.stress()[0] == pytest.approx(sig[-1], rel=1e-13, abs=1e-18)
    sig = np.array(sig)
    exact = TWO.piecewise_linear_stress(times, knots_t, knots_e)
    assert np.max(np.abs(sig - exact)) < 1e-12 * np.abs(exact).max()
    assert np.allclose(force, -DEFAULT_BOND_AREA * sig, rtol=1e-13, atol=1e-25)
    assert np.allclose(elastic, 0.5 * sig * strains * r0 * DEFAULT_BOND_AREA, rtol=1e-13,
                       atol=1e-25)
    assert np.allclose(energy, np.array(w_ref) * r0 * DEFAULT_BOND_AREA, rtol=1e-12,
                       atol=1e-20)
    assert state.time == 280.0


def test_a_new_step_is_the_state_replace_makes_with_only_dt_changed():
    atoms, state = strained(2, seed=7)
    state = advance(state.with_step(1.0), atoms)
    new = state.with_step(0.25)
    plain = replace(state, dt=0.25)
    assert new.dt == plain.dt == 0.25 and state.dt == 1.0 and type(new.dt) is float
    for name in ("i_b", "j_b", "S_b", "r0_b", "eps_b", "h_bk", "frac_n"):
        a, b = getattr(new, name), getattr(plain, name)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
        assert not a.flags.writeable and a.flags.c_contiguous
    for name in ("time", "area", "horizon", "prony"):
        assert getattr(new, name) == getattr(plain, name)
    assert new.todict().keys() == plain.todict().keys()
    for bad in (np.nan, np.inf, -1e-9):
        with pytest.raises(ValueError, match="dt must be a finite time step"):
            state.with_step(bad)
