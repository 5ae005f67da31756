"""Necks that yield: the load a neck carries (against hand sums and an independent graph
computation), splitting an aggregate at a neck, opening the broken neck, the runner's yield at a
step's minimum (frames, resume), and the jam of the paper study it resolves."""
import re
from pathlib import Path
from types import SimpleNamespace

import networkx as nx
import numpy as np
import pytest
from ase import Atoms
from ase.neighborlist import neighbor_list

from ase_vdwcomposite import CompositeCalculator, RigidAggregates
from ase_vdwcomposite.build import random_composite
from ase_vdwcomposite.frames import read_frame
from ase_vdwcomposite.geometry import Scene
from ase_vdwcomposite.neighbours import NeighbourList
from ase_vdwcomposite.protocols import runner
from ase_vdwcomposite.protocols.deformation import SLACK, JammedError, open_pair
from ase_vdwcomposite.protocols import Protocol, hold, ramp, resume_strain, run_strain
from ase_vdwcomposite.protocols.yielding import settle, yield_neck
from ase_vdwcomposite.rigid.necks import NECK_STRENGTH, neck_loads, split_at

R = 500.0
JAM = Path(__file__).parent / "data" / "jam_f038_seed07_step19.traj"


def rod(points, cell=(20000.0, 20000.0), tags=None):
    """A 2D scene of particles at ``points`` × 2R (one aggregate unless ``tags``)."""
    pos = np.zeros((len(points), 3))
    pos[:, :2] = 2 * R * np.asarray(points, dtype=float)
    atoms = Atoms("C%d" % len(points), positions=pos, cell=[cell[0], cell[1], 2 * R],
                  pbc=(True, True, False))
    atoms.set_tags(np.zeros(len(points), int) if tags is None else tags)
    atoms.info["radius"] = R
    return atoms


def loads_by_pair(loads):
    return {(int(i), int(j)): f for i, j, f in zip(loads.i_k, loads.j_k, loads.force_kc)}


def side(atoms, i, j):
    """The particles on j's side of the contact (i, j) of a rod, by networkx."""
    g = nx.path_graph(len(atoms))
    g.remove_edge(i, j)
    return sorted(nx.node_connected_component(g, j))


def test_a_rods_necks_carry_the_forces_beyond_them():
    atoms = rod([(0, 0), (1, 0), (2, 0)])
    f = np.array([[-3.0, 1.0, 0.0], [0.5, -2.0, 0.0], [2.5, 1.0, 0.0]])  # balanced
    loads = neck_loads(atoms, f, R)
    got = loads_by_pair(loads)
    assert {frozenset(k) for k in got} == {frozenset((0, 1)), frozenset((1, 2))}
    for (i, j), force in got.items():  # the force on j's side, whichever way round
        assert np.allclose(force, f[side(atoms, i, j), :2].sum(axis=0)), (i, j)
    assert loads.max_load == pytest.approx(max(np.hypot(*f[2, :2]), np.hypot(*f[0, :2])))


def test_a_neck_across_the_periodic_boundary_is_found_by_its_minimum_image():
    atoms = rod([(0, 0), (1, 0), (2, 0)], cell=(10000.0, 10000.0))
    f = np.array([[-3.0, 1.0, 0.0], [0.5, -2.0, 0.0], [2.5, 1.0, 0.0]])
    inside = loads_by_pair(neck_loads(atoms, f, R))
    atoms.positions[:, 0] -= 1500.0  # particles 0 and 1 now on the other side of x = 0
    atoms.wrap()
    assert atoms.positions[0, 0] > 5000.0 > atoms.positions[2, 0]
    across = loads_by_pair(neck_loads(atoms, f, R))
    assert across.keys() == inside.keys()
    for k in inside:
        assert np.allclose(across[k], inside[k])


def test_a_loop_of_contacts_has_no_neck_and_its_tail_has_one():
    # a square of four particles (a loop: the load is shared) with a tail particle
    atoms = rod([(0, 0), (1, 0), (1, 1), (0, 1), (2, 0)])
    f = np.zeros((5, 3))
    f[4, 0] = 7.0
    f[0, 0] = -7.0
    loads = neck_loads(atoms, f, R)
    assert set(map(frozenset, zip(loads.i_k.tolist(), loads.j_k.tolist()))) == {frozenset((1, 4))}
    assert loads.max_load == pytest.approx(7.0)


def reference_loads(atoms, forces):
    """Bridges of the contact graph of each aggregate by networkx, and the sum of the forces on
    one side (an independent computation of the same loads)."""
    s = Scene.from_atoms(atoms)
    ii, jj, dd = neighbor_list("ijd", atoms, 2 * R * (1 + 1e-4))
    keep = (ii < jj) & (s.tags[ii] == s.tags[jj]) & (dd > 2 * R * (1 - 1e-4))
    g = nx.Graph()
    g.add_nodes_from(range(len(atoms)))
    g.add_edges_from(zip(ii[keep].tolist(), jj[keep].tolist()))
    out = {}
    for a, b in nx.bridges(g):
        h = g.copy()
        h.remove_edge(a, b)
        out[frozenset((a, b))] = (b, forces[list(nx.node_connected_component(h, b))].sum(0))
    return out


@pytest.mark.parametrize("dim", [2, 3])
def test_neck_loads_match_an_independent_graph_computation(dim):
    atoms = random_composite([12, 9, 7, 5, 3, 1], area_fraction=0.2, dim=dim, seed=4)
    forces = np.random.default_rng(1).normal(size=(len(atoms), 3)) * 10
    if dim == 2:
        forces[:, 2] = 0.0
    loads = neck_loads(atoms, forces, R)
    ref = reference_loads(atoms, forces)
    assert len(ref) == len(loads.i_k) == len(atoms) - 6  # random walks are trees here
    for i, j, f in zip(loads.i_k, loads.j_k, loads.force_kc):
        b, fb = ref[frozenset((int(i), int(j)))]
        if b != j:  # the other side's sum: the aggregate's total minus b's side
            fb = forces[atoms.get_tags() == atoms.get_tags()[i]].sum(0) - fb
        assert np.allclose(f, fb[:dim], atol=1e-9)


def test_split_at_gives_j_side_a_new_tag_and_refuses_what_is_not_a_neck():
    atoms = rod([(0, 0), (1, 0), (2, 0), (3, 0), (5, 0)], tags=[0, 0, 0, 0, 1])
    assert split_at(atoms, 1, 2, R) == 2
    assert atoms.get_tags().tolist() == [0, 0, 2, 2, 1]
    with pytest.raises(ValueError, match=r"particles 0 and 4 are in different aggregates"):
        split_at(atoms, 0, 4, R)
    with pytest.raises(ValueError, match=r"particles 0 and 3 are in different aggregates"):
        split_at(atoms, 0, 3, R)
    square = rod([(0, 0), (1, 0), (1, 1), (0, 1)])
    with pytest.raises(ValueError, match="loop of contacts"):
        split_at(square, 0, 1, R)
    with pytest.raises(ValueError, match="not in contact"):
        split_at(square, 0, 2, R)


def test_an_overloaded_neck_yields_and_opens_to_a_finite_gap():
    atoms = rod([(0, 0), (1, 0), (2, 0), (3, 0)])
    RigidAggregates.attach(atoms)
    f = np.zeros((4, 3))
    f[0, 0], f[3, 0] = -2 * NECK_STRENGTH, 2 * NECK_STRENGTH  # tension through every neck
    f[1, 0], f[2, 0] = -0.5 * NECK_STRENGTH, 0.5 * NECK_STRENGTH  # the middle neck: 2.5×
    assert yield_neck(atoms, 3 * NECK_STRENGTH, 1.93, forces=f) is None  # every neck holds
    assert len(set(atoms.get_tags())) == 1
    done = yield_neck(atoms, NECK_STRENGTH, 1.93, forces=f)
    assert (done.i, done.j) in ((1, 2), (2, 1)) and done.load == pytest.approx(2.5 * NECK_STRENGTH)
    tags = atoms.get_tags()
    assert tags[0] == tags[1] != tags[2] == tags[3] == done.tag
    con = atoms.constraints[0]
    assert isinstance(con, RigidAggregates) and con.bodies.agg_n.max() == 1  # two bodies now
    gap = np.linalg.norm(atoms.positions[2] - atoms.positions[1]) - 2 * R
    assert gap >= SLACK * 1.93 - 1e-6  # the broken neck is a contact at a finite energy
    with pytest.raises(ValueError, match="particles 0 and 1 are in one aggregate"):
        open_pair(atoms, 0, 1, 1.0, 1.93)
    for k in (0, 2):  # each piece stays rigid
        assert np.linalg.norm(atoms.positions[k + 1] - atoms.positions[k]) == \
            pytest.approx(2 * R, rel=1e-12)


def test_settle_minimises_again_after_every_yield():
    atoms = rod([(0, 0), (1, 0), (2, 0)])
    RigidAggregates.attach(atoms)
    calls = []

    class Pulled:  # a calculator whose forces pull the rod's ends apart
        def get_forces(self, a):
            f = np.zeros((len(a), 3))
            f[0, 0], f[-1, 0] = -5.0, 5.0
            return f

    atoms.calc = Pulled()
    done = SimpleNamespace(converged=True)

    def minimise(a):
        calls.append(len(set(a.get_tags())))
        return done

    results, yields = settle(atoms, minimise, strength=4.0, floor=1.93)
    assert len(yields) == 2 and results == [done] * 3 and calls == [1, 2, 3]
    assert len(set(atoms.get_tags())) == 3
    results, yields = settle(atoms, lambda a: done, strength=None, floor=1.93)
    assert yields == [] and results == [done]
    # loads balance only at an equilibrium: no neck yields after a minimisation that found none
    again = rod([(0, 0), (1, 0), (2, 0)])
    RigidAggregates.attach(again)
    again.calc = Pulled()
    failed = SimpleNamespace(converged=False)
    assert settle(again, lambda a: failed, strength=4.0, floor=1.93) == ([failed], [])


SMALL = Protocol((ramp(0.2, 2), hold(2)), dt=1.0)


@pytest.fixture(scope="module")
def weak(tmp_path_factory):
    """A small strain run whose necks are weak enough to yield under the bonds' load."""
    path = tmp_path_factory.mktemp("necks") / "weak.traj"
    atoms = random_composite([6, 5, 5, 4, 3], area_fraction=0.3, seed=2, min_gap=5.0)
    run_strain(atoms, path, SMALL, **WEAK)
    return atoms, path


WEAK = dict(calculator=dict(cutoff=4000.0), neck_strength=2.0, progress=False)


def test_a_run_with_weak_necks_yields_them_and_resumes_bit_for_bit(weak, tmp_path):
    atoms, weak = weak
    frames = [read_frame(weak, k) for k in range(SMALL.nsteps + 1)]
    yielded = [int(f.info["necks_yielded"]) for f in frames[1:]]
    aggregates = [len(set(f.get_tags())) for f in frames]
    assert sum(yielded) > 0 and aggregates[-1] == aggregates[0] + sum(yielded)
    assert all(f.info["converged"] for f in frames[1:])
    for f in frames:  # no overlap between the aggregates, the pieces included
        s = Scene.from_atoms(f)
        nl = NeighbourList(2 * R + 50.0, 0.0, 2 * R)
        nl.update(s.positions, s.cell, s.pbc, s.tags)
        d = s.positions[nl.j_p] - s.positions[nl.i_p] + nl.S_p @ s.cell
        assert (np.linalg.norm(d, axis=1) > 2 * R).all()
    # the step after a yield is a function of the frame alone
    k = next(i for i, y in enumerate(yielded, 1) if y)
    part = tmp_path / "part.traj"
    run_strain(atoms, part, SMALL, stop_after=k - 1, **WEAK)
    resume_strain(part, progress=False)
    for i in range(k, SMALL.nsteps + 1):
        a, b = read_frame(weak, i), read_frame(part, i)
        assert np.array_equal(a.positions, b.positions) and \
            np.array_equal(a.get_tags(), b.get_tags()), i


@pytest.mark.slow
def test_the_crushed_chain_of_the_paper_study_yields_and_the_step_ends_at_a_minimum():
    """Member f0.38 seed 7 of the paper's strain study, step 20 (the end of the ramp): a chain
    of doubly joined aggregates spans the cell and the lateral compression crushes it."""
    frame = read_frame(JAM, state=True)
    out = runner.step_frame(frame)
    assert out.info["converged"] and out.info["necks_yielded"] >= 1
    assert len(set(out.get_tags())) == len(set(frame.get_tags())) + out.info["necks_yielded"]
    s = Scene.from_atoms(out)
    nl = NeighbourList(2 * R + 50.0, 0.0, 2 * R)
    nl.update(s.positions, s.cell, s.pbc, s.tags)
    d = s.positions[nl.j_p] - s.positions[nl.i_p] + nl.S_p @ s.cell
    assert (np.linalg.norm(d, axis=1) - 2 * R).min() > 0.5  # no contact left crushed


@pytest.mark.slow
def test_the_crushed_chain_jams_when_necks_never_yield_and_the_error_says_what_it_needs():
    frame = read_frame(JAM, state=True)
    settings = runner.RunSettings.fromdict(frame.info["strain_run"])
    strong = runner.RunSettings(**{**settings.__dict__, "neck_strength": None})
    frame.info["strain_run"] = strong.todict()
    with pytest.raises(JammedError, match=r"the most loaded neck carries \S+ eV/Å"):
        runner.step_frame(frame)


STALL = Path(__file__).parent / "data" / "stall_f022_seed17_step1.traj"


@pytest.mark.slow
def test_a_step_whose_predicted_start_stalls_is_taken_again_from_the_affine_start():
    """Member f0.22 seed 17 of the paper's strain study, step 2: from the predicted start the
    separation sweeps push an aggregate 5 000 Å and the minimiser stalls at E = 2e9 eV; the
    step ends at a verified minimum from the affine start."""
    frame = read_frame(STALL, state=True)
    out = runner.step_frame(frame)
    assert out.info["converged"] and out.info["step"] == 2
    assert out.get_potential_energy() < 1e4  # eV; the stalled state had 2e9


def test_a_step_without_a_minimum_from_any_start_raises_naming_the_step(tmp_path):
    atoms = random_composite([4, 3, 3, 2], area_fraction=0.3, seed=3, min_gap=5.0)
    path = tmp_path / "short.traj"
    with pytest.raises(runner.StepError) as info:
        run_strain(atoms, path, SMALL, calculator=dict(cutoff=4000.0), maxiter=1,
                   progress=False)
    text = str(info.value) + "".join(getattr(info.value, "__notes__", []))
    assert "no verified minimum from either start" in text
    assert re.search(r"the closest pair, particles \d+ and \d+ \(aggregates \d+ and \d+\), at "
                     r"a gap of \S+ Å; the step needs more than maxiter 1 iterations", text)
    assert "at step 1 of 4" in text and read_frame(path, 0).info["step"] == 0  # frame 0 kept


@pytest.mark.parametrize("dim", [2, 3])
def test_the_load_bound_lies_above_every_neck_and_yield_decides_as_the_loads_do(dim):
    """load_bound (what lets yield_neck skip the necks' loads) bounds the largest load from
    above, and yield_neck yields exactly when the largest load exceeds the strength: at
    strengths above the bound, between the largest load and the bound, and below it."""
    from ase_vdwcomposite.protocols.yielding import load_bound

    base = random_composite([12, 9, 7, 5, 3, 1], area_fraction=0.2, dim=dim, seed=4)
    rng = np.random.default_rng(2)
    for scale in (1.0, 1e3, 1e5):
        forces = rng.normal(size=(len(base), 3)) * scale
        if dim == 2:
            forces[:, 2] = 0.0
        top = neck_loads(base, forces, R).max_load
        bound = load_bound(base, forces)
        assert top <= bound
        for strength in (2 * bound, bound, 0.5 * (top + bound), top * (1 + 1e-12),
                         top * (1 - 1e-12), 0.5 * top):
            atoms = base.copy()
            RigidAggregates.attach(atoms)
            done = yield_neck(atoms, strength, 1.93, forces=forces)
            assert (done is not None) == (top > strength), (scale, strength)
            if done is not None:
                assert done.load == top
    nan = np.full((len(base), 3), np.nan)
    assert np.isnan(load_bound(base, nan)) and yield_neck(base.copy(), 1.0, 1.93, nan) is None
