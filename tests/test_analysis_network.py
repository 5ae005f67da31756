"""Networks and measures of hand-made frames with known answers; invariances; errors."""
import mpmath as mp
import networkx as nx
import numpy as np
import pytest
from ase import Atoms
from ase_vdwcomposite.testing import mp_resistances

from ase_vdwcomposite.analysis import (GapError, Simmons, Threshold, electrical_graph,
                                       electrical_network, interaction_graph, network_measures,
                                       particle_graph)
from ase_vdwcomposite.build import random_composite
from ase_vdwcomposite.errors import OverlapError

R = 500.0          # particle radius, Å
GAP = 10.0         # surface gap of the hand-made contacts, Å
STEP = 2 * R + GAP  # centre distance of a contact


def frame(xy, tags, lengths=(20000.0, 20000.0), pbc=(True, True), radius=R):
    """2D frame: particles at ``xy`` (Å) with aggregate ``tags``; cell ``lengths``."""
    xy = np.asarray(xy, dtype=float)
    atoms = Atoms(f"C{len(xy)}", positions=np.column_stack([xy, np.zeros(len(xy))]),
                  cell=[lengths[0], lengths[1], 1000.0], pbc=list(pbc) + [False])
    atoms.set_tags(tags)
    atoms.info["radius"] = radius
    return atoms


def rod(x0, y0, n, direction=(1.0, 0.0)):
    """n touching particles from (x0, y0) along ``direction``."""
    d = np.asarray(direction) / np.linalg.norm(direction)
    return [np.array([x0, y0]) + 2 * R * k * d for k in range(n)]


def test_two_aggregates_three_contacts():
    """Two parallel rods of three particles, 10 Å apart: three contacts, g = 3."""
    xy = rod(1000, 1000, 3) + rod(1000, 1000 + STEP, 3)
    atoms = frame(xy, [0, 0, 0, 1, 1, 1])
    m = network_measures(atoms)
    assert m["n_contacts"] == 3 and m["n_edges"] == 1
    assert m["kbar"] == 3.0  # 2 · 3 / 2
    graph = electrical_graph(atoms)
    assert graph[0][1]["g"] == 3.0 and graph[0][1]["contacts"] == 3
    # σ̄ = g · r, the centres are STEP apart
    assert m["sigmabar"] == pytest.approx(3 * STEP, rel=1e-14)
    assert m["rhobar"] == pytest.approx(1 / (3 * STEP), rel=1e-14)
    assert m["n_components"] == 1 and m["largest_component"] == 2


def test_series_chain():
    xy = [(1000 + k * STEP, 1000) for k in range(4)]
    m = network_measures(frame(xy, range(4)))
    # R_ij = |i − j| and r_ij = |i − j| STEP: each of the 6 pairs adds STEP
    assert m["sigmabar"] == pytest.approx(6 * STEP, rel=1e-14)
    assert m["kbar"] == pytest.approx(2 * 3 / 4)


def test_triangle():
    xy = [(1000, 1000), (1000 + STEP, 1000), (1000 + STEP / 2, 1000 + STEP * np.sqrt(3) / 2)]
    m = network_measures(frame(xy, [0, 1, 2]))
    assert m["sigmabar"] == pytest.approx(3 * 1.5 * STEP, rel=1e-13)  # R = 2/3 per pair
    assert m["kbar"] == 2.0


def test_disconnected_parts_and_isolated_aggregate():
    xy = [(1000, 1000), (1000 + STEP, 1000), (8000, 8000), (8000, 8000 + STEP), (15000, 3000)]
    m = network_measures(frame(xy, range(5)))
    assert m["n_components"] == 3 and m["largest_component"] == 2
    assert m["sigmabar"] == pytest.approx(2 * STEP, rel=1e-14)
    assert m["kbar"] == pytest.approx(2 * 2 / 5)


def test_empty_network():
    m = network_measures(frame([(1000, 1000), (5000, 5000)], [0, 1]))
    assert m["sigmabar"] == 0.0 and m["rhobar"] == np.inf and m["kbar"] == 0.0
    assert m["n_components"] == 2 and m["n_edges"] == 0
    assert m["conductance_x"] == 0.0 and m["percolates_x"] is False


def test_edge_across_the_periodic_boundary():
    L = 10000.0
    across = frame([(200, 3000), (200 - STEP + L, 3000)], [0, 1], lengths=(L, L))
    inside = frame([(3000, 3000), (3000 + STEP, 3000)], [0, 1], lengths=(L, L))
    m1, m2 = network_measures(across), network_measures(inside)
    assert m1["n_contacts"] == 1 and m1["sigmabar"] == pytest.approx(STEP, rel=1e-12)
    for key in m2:
        assert m1[key] == pytest.approx(m2[key], rel=1e-12), key
    # not periodic: no contact, and the percolation measures are undefined
    m3 = network_measures(frame([(200, 3000), (200 - STEP + L, 3000)], [0, 1],
                                lengths=(L, L), pbc=(False, False)))
    assert m3["n_contacts"] == 0 and np.isnan(m3["percolates_x"])


def test_aggregate_across_the_boundary_and_longer_than_half_the_cell():
    """A rod of 6 particles (length 5000 Å + 2R) in a 7000 Å cell, split by the boundary;
    its centre of mass and distance to a neighbour come out as for the unsplit rod."""
    L = 7000.0
    xy = np.array(rod(-2500, 2000, 6))
    other = xy[2] + [0, STEP]  # touches the rod's third particle
    split = frame(np.vstack([xy % L, other % L]), [0] * 6 + [1], lengths=(L, L))
    whole = frame(np.vstack([xy + [4000, 0], other + [4000, 0]]), [0] * 6 + [1],
                  lengths=(L, L))
    net = electrical_network(split)
    centre = net.contacts.centre_ad
    d = centre[1] - centre[0]
    d -= L * np.round(d / L)
    np.testing.assert_allclose(d, [-R, STEP], atol=1e-9)  # rod centre at x = 0
    m1, m2 = network_measures(split), network_measures(whole)
    assert m1["sigmabar"] == pytest.approx(m2["sigmabar"], rel=1e-12)
    assert m1["sigmabar"] == pytest.approx(np.hypot(R, STEP), rel=1e-12)


def test_ring_percolates_and_conducts_along_x():
    n = 5
    L = n * STEP
    atoms = frame([(k * STEP + 100, 2000) for k in range(n)], range(n), lengths=(L, 9000.0))
    m = network_measures(atoms)
    assert m["percolates_x"] is True and m["percolates_y"] is False
    assert m["conductance_x"] == pytest.approx(1 / n, rel=1e-14)  # n contacts in series
    assert m["conductance_y"] == 0.0


def test_aggregate_touching_its_own_image():
    atoms = frame([(300, 300)], [0], lengths=(STEP, 9000.0))
    m = network_measures(atoms)
    assert m["n_contacts"] == 1 and m["n_edges"] == 0 and m["kbar"] == 0.0
    assert m["percolates_x"] is True and m["conductance_x"] == 1.0


def test_square_lattice_conductance():
    """4 × 3 periodic lattice of single particles: G_x = 3/4, G_y = 4/3 (unit contacts)."""
    nx_, ny_ = 4, 3
    xy = [(i * STEP + 50, j * STEP + 70) for i in range(nx_) for j in range(ny_)]
    atoms = frame(xy, range(len(xy)), lengths=(nx_ * STEP, ny_ * STEP))
    m = network_measures(atoms)
    assert m["n_edges"] == 2 * nx_ * ny_ - 0  # every site: one contact along x, one along y
    assert m["conductance_x"] == pytest.approx(ny_ / nx_, rel=1e-13)
    assert m["conductance_y"] == pytest.approx(nx_ / ny_, rel=1e-13)
    assert m["percolates_x"] and m["percolates_y"]


def test_triclinic_cell_and_three_dimensions():
    # a ring along a1 of a skewed 2D cell
    n = 4
    cell = np.array([[n * STEP, 0, 0], [3000.0, 8000.0, 0], [0, 0, 1000.0]])
    xy = [(k * STEP + 100, 500) for k in range(n)]
    atoms = Atoms(f"C{n}", positions=[(x, y, 0) for x, y in xy], cell=cell,
                  pbc=[True, True, False], tags=range(n), info={"radius": R})
    m = network_measures(atoms)
    assert m["percolates_x"] and not m["percolates_y"]
    assert m["conductance_x"] == pytest.approx(1 / n, rel=1e-13)
    # the same ring in 3D (z ≠ 0, fully periodic)
    atoms3 = Atoms(f"C{n}", positions=[(x, y, 2000.0) for x, y in xy],
                   cell=[n * STEP, 9000, 9000], pbc=True, tags=range(n), info={"radius": R})
    m3 = network_measures(atoms3)
    assert m3["percolates_x"] and not (m3["percolates_y"] or m3["percolates_z"])
    assert m3["conductance_x"] == pytest.approx(1 / n, rel=1e-13)
    assert m3["sigmabar"] == pytest.approx(m["sigmabar"], rel=1e-12)


def system1(seed=1):
    return random_composite([15] * 25 + [5] * 25, area_fraction=0.26, seed=seed)


@pytest.mark.parametrize("model", [Threshold(30.0), Threshold(1000.0),
                                   Simmons(1.0, threshold=1000.0)])
def test_invariant_under_relabelling_and_wrapping(model):
    atoms = system1()
    ref = network_measures(atoms, model)
    rng = np.random.default_rng(0)
    # relabel: new tag values in a shuffled order, atoms shuffled too
    new_tag = rng.permutation(50) * 7 + 3
    order = rng.permutation(len(atoms))
    relabelled = atoms[order]
    relabelled.set_tags(new_tag[atoms.get_tags()[order]])
    # wrap: every atom moved by its own random lattice vector, then a global shift and wrap
    moved = atoms.copy()
    moved.positions[:, :2] += rng.integers(-2, 3, (len(atoms), 2)) * moved.cell.lengths()[:2]
    shifted = atoms.copy()
    shifted.positions[:, :2] += [1234.5, -987.6]
    shifted.wrap()
    for other in (relabelled, moved, shifted):
        m = network_measures(other, model)
        for key, value in ref.items():
            # (Simmons: exp(−κd) turns 1e-13 Å of position rounding into ~1e-11)
            assert m[key] == pytest.approx(value, rel=1e-10), key


def test_graph_views():
    atoms = system1()
    model = Threshold(1000.0)
    net = electrical_network(atoms, model)
    graph = net.graph()
    assert graph.number_of_nodes() == 50
    a, b, g = net.aggregate_conductances()
    assert graph.number_of_edges() == a.size
    assert sum(d["g"] for *_, d in graph.edges(data=True)) == pytest.approx(g.sum())
    assert nx.number_connected_components(graph) == network_measures(atoms, model)[
        "n_components"]
    pg = particle_graph(atoms, model)
    kinds = nx.get_edge_attributes(pg, "kind")
    assert sum(k == "contact" for k in kinds.values()) == net.pair_p.size
    assert sum(k == "aggregate" for k in kinds.values()) >= len(atoms) - 50  # spanning trees
    # every aggregate is connected through its own bonds
    bonds = nx.Graph([(u, v) for u, v, k in pg.edges(data="kind") if k == "aggregate"])
    bonds.add_nodes_from(pg)
    for t in np.unique(atoms.get_tags()):
        assert nx.is_connected(bonds.subgraph(np.flatnonzero(atoms.get_tags() == t).tolist()))


def test_simmons_touching_pair_names_the_atoms():
    xy = rod(1000, 1000, 2) + [(1000 + 2 * R, 1000 + 2 * R)]  # atom 2 touches atom 1
    atoms = frame(xy, [0, 0, 1])
    with pytest.raises(GapError, match=r"atoms 1 and 2 of aggregates with tags 0 and 1") as e:
        network_measures(atoms, Simmons(1.0))
    assert (e.value.i, e.value.j) == (1, 2)
    assert network_measures(atoms, Threshold())["n_contacts"] == 1


def test_overlapping_aggregates_are_an_error_not_a_contact():
    xy = rod(1000, 1000, 2) + [(1000 + 2 * R, 1000 + 2 * R - 30.0)]  # 30 Å into atom 1
    atoms = frame(xy, [0, 0, 1])
    with pytest.raises(OverlapError, match=r"atoms 1 and 2 of different aggregates overlap") \
            as e:
        network_measures(atoms, Threshold())
    assert (e.value.i, e.value.j) == (1, 2) and e.value.gap == pytest.approx(-30.0, abs=0.1)


def test_missing_radius_and_bad_tags():
    atoms = frame([(1000, 1000), (1000 + STEP, 1000)], [0, 1])
    del atoms.info["radius"]
    with pytest.raises(ValueError, match="radius"):
        network_measures(atoms)
    assert network_measures(atoms, radius=R)["n_contacts"] == 1
    with pytest.raises(ValueError, match="tag 0"):  # one tag, two separate particles
        network_measures(frame([(1000, 1000), (1000 + STEP, 1000)], [0, 0]))


def test_user_callable_conduction():
    xy = [(1000, 1000), (1000 + STEP, 1000), (1000 + 2 * STEP + 5, 1000)]

    def g(d):
        return 1.0 / d

    m = network_measures(frame(xy, [0, 1, 2]), conduction=g)
    assert m["kbar"] == pytest.approx(2 * (1 / 10 + 1 / 15) / 3)
    # R = 10, 15 and 10 + 15 in series; r = STEP, STEP + 5, 2 STEP + 5
    expect = STEP / 10 + (STEP + 5) / 15 + (2 * STEP + 5) / 25
    assert m["sigmabar"] == pytest.approx(expect, rel=1e-13)


def mp_sigmabar(net):
    """σ̄ from 100-digit resistances of the aggregate network (reference)."""
    from ase_vdwcomposite.analysis.network import minimum_image
    a, b, g = net.aggregate_conductances()
    n = net.n_aggregates
    comp = nx.connected_components(net.graph())
    total = mp.mpf(0)
    c = net.contacts
    for nodes in comp:
        nodes = sorted(nodes)
        if len(nodes) < 2:
            continue
        local = {v: k for k, v in enumerate(nodes)}
        sel = [k for k in range(a.size) if a[k] in local]
        Rm = mp_resistances(len(nodes), [local[a[k]] for k in sel], [local[b[k]] for k in sel],
                            g[sel])
        for x in range(len(nodes)):
            for y in range(x):
                v = minimum_image((c.centre_ad[nodes[x]] - c.centre_ad[nodes[y]])[None],
                                  c.cell, c.pbc)
                total += mp.mpf(float(np.linalg.norm(v))) / Rm[x][y]
    assert n == c.n_aggregates
    return total


def test_simmons_sigmabar_matches_mpmath_with_26_decades():
    """Single particles at gaps from 0.5 to 34 Å (Simmons 4 eV: g spans ~1e30) on a jittered
    lattice with loops; σ̄ agrees with a 100-digit evaluation."""
    rng = np.random.default_rng(4)
    xy, k = [], 0
    for i in range(4):
        for j in range(3):
            xy.append((i * (2 * R + 17) + rng.uniform(-8, 8), j * (2 * R + 17)
                       + rng.uniform(-8, 8)))
            k += 1
    atoms = frame(xy, range(k), lengths=(30000, 30000))
    model = Simmons(4.0, threshold=40.0)
    net = electrical_network(atoms, model)
    a, b, g = net.aggregate_conductances()
    assert g.max() / g.min() > 1e20
    got = network_measures(atoms, model)["sigmabar"]
    ref = mp_sigmabar(net)
    assert abs(float((got - ref) / ref)) < 1e-12


def test_interaction_graph_matches_brute_force():
    """Edges: particles of different aggregates within the centre-distance cutoff (the cell is
    more than twice the cutoff, so minimum images are the only images)."""
    atoms = random_composite([3] * 8 + [1] * 4, area_fraction=0.2, seed=5)
    cutoff = 2500.0
    graph = interaction_graph(atoms, cutoff=cutoff)
    pos = atoms.positions[:, :2]
    L = atoms.cell.lengths()[:2]
    assert L.min() > 2 * cutoff
    tags = atoms.get_tags()
    d = pos[None, :, :] - pos[:, None, :]
    d -= L * np.round(d / L)
    r = np.linalg.norm(d, axis=2)
    expect = {(i, j) for i in range(len(atoms)) for j in range(i + 1, len(atoms))
              if tags[i] != tags[j] and r[i, j] < cutoff}
    assert {tuple(sorted(e)) for e in graph.edges()} == expect
    for i, j, data in graph.edges(data=True):
        assert data["distance"] == pytest.approx(r[i, j], rel=1e-12)
        assert data["gap"] == pytest.approx(r[i, j] - 2 * R, rel=1e-12) and data["images"] == 1
    assert nx.get_node_attributes(graph, "aggregate")[5] == tags[5]


@pytest.mark.parametrize("pbc", [(True, True, False), (True, False, True)])
def test_sigmabar_compiled_pass_equals_the_minimum_image_path(pbc):
    # the compiled pass for diagonal cells against the general one (minimum_image by rows):
    # centres across the boundaries, resistances with infinite entries (other components)
    from ase_vdwcomposite.analysis.measures import _sigma_bar, _sigma_bar_chunked
    rng = np.random.default_rng(7)
    n = 300
    cell = np.diag([5000.0, 7000.0, 3000.0])
    centres = rng.uniform(-0.2, 1.2, size=(n, 3)) * np.diag(cell)
    R = rng.uniform(0.1, 10.0, size=(n, n)) * 10.0 ** rng.integers(-20, 20, size=(n, n))
    R = np.minimum(R, R.T)
    R[rng.random((n, n)) < 0.3] = np.inf
    R = np.minimum(R, R.T)
    np.fill_diagonal(R, 0.0)
    got = _sigma_bar(centres, R, cell, np.array(pbc))
    ref = _sigma_bar_chunked(centres, R, cell, np.array(pbc))
    assert np.isfinite(got) and got > 0
    assert got == pytest.approx(ref, rel=1e-12)
    # a non-periodic axis is not wrapped: the same as the general path, not as all-periodic
    assert _sigma_bar(centres, R, cell, np.ones(3, bool)) != pytest.approx(got, rel=1e-6)


def test_sigmabar_estimate_is_calibrated_against_the_exact_sum():
    # a percolating random network of 300 aggregates with several components: the sampled
    # estimate lies within its error bars of the exact σ̄, its error bar shrinks as 1/√samples
    # and 95 % intervals cover the exact value about 95 % of the time
    from ase_vdwcomposite.analysis import sigmabar_estimate
    from ase_vdwcomposite.analysis.measures import compute_measures
    from ase_vdwcomposite.analysis.network import Contacts
    from ase_vdwcomposite.build import random_composite
    atoms = random_composite([15] * 150 + [5] * 150, area_fraction=0.26, seed=3)
    thr = 1500.0
    net = electrical_network(None, Threshold(thr), contacts=Contacts.from_atoms(atoms, reach=thr))
    m = compute_measures(net)
    exact = m["sigmabar"]
    assert m["n_components"] > 1 and exact > 0
    z = []
    for seed in range(20):
        est, se = sigmabar_estimate(net, samples=400, grounds=20, seed=seed)
        z.append((est - exact) / se)
    z = np.abs(np.array(z))
    assert z.max() < 4.0 and np.mean(z < 2.0) >= 0.8, z
    _, se_small = sigmabar_estimate(net, samples=400, grounds=20, seed=1)
    est, se_big = sigmabar_estimate(net, samples=6400, grounds=320, seed=1)
    assert 2.0 < se_small / se_big < 8.0
    assert est == pytest.approx(exact, rel=5 * se_big / exact)


def test_sigmabar_estimate_of_networks_without_pairs():
    from ase_vdwcomposite.analysis import sigmabar_estimate
    net = electrical_network(frame([(1000, 1000), (9000, 9000)], [0, 1]), Threshold(30.0))
    assert sigmabar_estimate(net) == (0.0, 0.0)
    with pytest.raises(ValueError, match="samples must be a positive integer"):
        sigmabar_estimate(net, samples=0)
    with pytest.raises(ValueError, match=r"grounds \(60\) must not exceed samples \(50\)"):
        sigmabar_estimate(net, samples=50, grounds=60)
