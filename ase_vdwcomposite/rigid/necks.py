"""Aggregate necks: the contacts that join the particles of one aggregate, the load each one
carries, and the yield of a neck loaded beyond its strength.

A neck is a contact between two particles of one aggregate (centre distance 2R) whose removal
splits the aggregate in two (a bridge of the aggregate's contact graph; DLA aggregates are
trees, so every contact is a neck).  At an equilibrium of the rigid aggregate, the neck (i, j)
transmits the force

    F_ij = Σ_{n on j's side} f_n ,

f_n the particle forces of the calculator (van der Waals from other aggregates and the bonds).
Its moment is not part of the criterion.  A neck **yields** when |F_ij| exceeds the neck
strength: the aggregate splits there into two rigid aggregates (j's side takes a new tag), and
the two particles of the broken neck become a van der Waals contact, opened to a finite gap so
that the minimiser can take over (see docs/model.md, "Necks that yield").

Array names carry their index: ``_n`` particles, ``_k`` necks.
"""
from dataclasses import dataclass

import networkx as nx
import numpy as np

from .._jit import jit
from ..geometry import CONTACT_TOLERANCE
from .constraint import scene_of

#: Default neck strength, eV/Å (1e4 eV/Å = 16 μN): above every neck load of the paper's strain
#: study at its verified minima, below the loads of a chain of contacts crushed to gaps under
#: ~0.7 Å, where the Everaers wall alone carries 1e4 eV/Å (docs/model.md).
NECK_STRENGTH = 1e4


@dataclass(frozen=True)
class NeckLoads:
    """The necks of a scene and their loads.

    ``i_k``, ``j_k``: the two particles of every neck; ``force_kc``: the force the neck
    transmits to j's side, eV/Å (d components); ``load_k``: its magnitude, eV/Å.
    """
    i_k: np.ndarray
    j_k: np.ndarray
    force_kc: np.ndarray
    load_k: np.ndarray

    @property
    def max_load(self):
        """The largest load, eV/Å (0 without necks)."""
        return float(self.load_k.max(initial=0.0))


@jit
def _contacts(frac, lattice, periodic, order, start_a, lo2, hi2):
    """(E, 2) pairs of particles of one aggregate at a minimum-image centre distance² in
    [lo2, hi2] (``frac`` the fractional positions, ``periodic`` 1.0 along periodic axes;
    ``order`` the particles by aggregate, ``start_a`` its offsets)."""
    d = frac.shape[1]
    df = np.empty(d)
    count = 0
    for pass_ in range(2):
        if pass_ == 1:
            out = np.empty((count, 2), dtype=np.int64)
            count = 0
        for a in range(start_a.shape[0] - 1):
            for x in range(start_a[a], start_a[a + 1]):
                for y in range(x + 1, start_a[a + 1]):
                    i, j = order[x], order[y]
                    for c in range(d):
                        w = frac[j, c] - frac[i, c]
                        df[c] = w - periodic[c] * np.round(w)
                    r2 = 0.0
                    for c in range(d):
                        t = 0.0
                        for e in range(d):
                            t += df[e] * lattice[e, c]
                        r2 += t * t
                    if lo2 <= r2 <= hi2:
                        if pass_ == 1:
                            out[count, 0] = min(i, j)
                            out[count, 1] = max(i, j)
                        count += 1
    return out


@jit
def _forest(n, edges):
    """A breadth-first spanning forest of the contact graph: (parent of every particle, −1 for
    roots; the particles in breadth-first order)."""
    deg = np.zeros(n + 1, dtype=np.int64)
    for e in range(edges.shape[0]):
        deg[edges[e, 0] + 1] += 1
        deg[edges[e, 1] + 1] += 1
    ptr = np.cumsum(deg)
    adj = np.empty(ptr[-1], dtype=np.int64)
    fill = ptr[:-1].copy()
    for e in range(edges.shape[0]):
        a, b = edges[e, 0], edges[e, 1]
        adj[fill[a]] = b
        fill[a] += 1
        adj[fill[b]] = a
        fill[b] += 1
    parent = np.full(n, -2, dtype=np.int64)
    bfs = np.empty(n, dtype=np.int64)
    head = tail = 0
    for root in range(n):
        if parent[root] != -2:
            continue
        parent[root] = -1
        bfs[tail] = root
        tail += 1
        while head < tail:
            p = bfs[head]
            head += 1
            for m in range(ptr[p], ptr[p + 1]):
                q = adj[m]
                if parent[q] == -2:
                    parent[q] = p
                    bfs[tail] = q
                    tail += 1
    return parent, bfs


@jit
def _subtree_sums(parent, bfs, f):
    """Σ of ``f`` over every particle's subtree of the forest."""
    s = f.copy()
    for m in range(bfs.shape[0] - 1, -1, -1):
        n = bfs[m]
        if parent[n] >= 0:
            for c in range(f.shape[1]):
                s[parent[n], c] += s[n, c]
    return s


def _aggregate_contacts(scene, radius, tolerance):
    """(E, 2) contacts (i < j) between particles of one aggregate of ``scene`` (centre
    distance 2R within ``tolerance``, minimum image), and the offsets of the aggregates in the
    particles sorted by tag."""
    lattice = np.ascontiguousarray(scene.cell, dtype=float)
    frac = np.ascontiguousarray(scene.positions @ np.linalg.inv(lattice))
    periodic = np.asarray(scene.pbc, dtype=float)
    order = np.argsort(scene.tags, kind="stable").astype(np.int64)
    st = scene.tags[order]
    start_a = np.concatenate(([0], np.flatnonzero(st[1:] != st[:-1]) + 1,
                              [len(st)])).astype(np.int64)
    lo, hi = 2.0 * radius * (1 - tolerance), 2.0 * radius * (1 + tolerance)
    return _contacts(frac, lattice, periodic, order, start_a, lo * lo, hi * hi), start_a


def neck_loads(atoms, forces, radius, tolerance=CONTACT_TOLERANCE):
    """The necks of ``atoms`` and the force each transmits under particle ``forces``.

    Parameters
    ----------
    atoms : ase.Atoms
        Tags are aggregate ids.
    forces : array (N, 3)
        Particle forces, eV/Å (the calculator's, before any rigid projection).
    radius : float
        Particle radius R, Å.
    tolerance : float
        Relative tolerance of the contact distance 2R.

    Returns
    -------
    NeckLoads
    """
    scene = scene_of(atoms)
    tags = scene.tags
    edges, start_a = _aggregate_contacts(scene, radius, tolerance)
    n = len(atoms)
    parent, bfs = _forest(n, edges)
    f = np.ascontiguousarray(np.asarray(forces, dtype=float)[:, :scene.dim])
    sums = _subtree_sums(parent, bfs, f)
    child = np.flatnonzero(parent >= 0)
    bridge = np.ones(child.size, dtype=bool)
    if edges.shape[0] > child.size:  # aggregates with a loop of contacts: only their bridges
        agg_n = np.unique(tags, return_inverse=True)[1].reshape(-1)
        extra = np.bincount(agg_n[edges[:, 0]], minlength=start_a.size - 1) - \
            (np.diff(start_a) - 1)
        looped = extra[agg_n] > 0
        graph = nx.Graph()
        graph.add_edges_from(map(tuple, edges[looped[edges[:, 0]]]))
        bridges = {frozenset(e) for e in nx.bridges(graph)}
        bridge = np.array([not looped[c] or frozenset((int(parent[c]), int(c))) in bridges
                           for c in child], dtype=bool)
    child = child[bridge]
    force = sums[child]
    return NeckLoads(parent[child], child, force, np.sqrt(np.einsum("kc,kc->k", force, force)))


def split_at(atoms, i, j, radius, tolerance=CONTACT_TOLERANCE):
    """Split the aggregate of the neck (i, j): the particles on j's side take a new tag (one
    above the largest).  Returns the new tag."""
    tags = atoms.get_tags()
    if tags[i] != tags[j]:
        raise ValueError(f"particles {int(i)} and {int(j)} are in different aggregates "
                         f"({int(tags[i])} and {int(tags[j])}): not a neck")
    edges, _ = _aggregate_contacts(scene_of(atoms), radius, tolerance)
    graph = nx.Graph()
    graph.add_nodes_from(np.flatnonzero(tags == tags[i]).tolist())
    graph.add_edges_from(map(tuple, edges[tags[edges[:, 0]] == tags[i]].tolist()))
    if not graph.has_edge(int(i), int(j)):
        raise ValueError(f"particles {int(i)} and {int(j)} are not in contact: not a neck")
    graph.remove_edge(int(i), int(j))
    side = np.fromiter(nx.node_connected_component(graph, int(j)), dtype=int)
    if int(i) in side:
        raise ValueError(f"the contact of particles {int(i)} and {int(j)} lies on a loop of "
                         "contacts: not a neck")
    new = int(tags.max()) + 1
    tags[side] = new
    atoms.set_tags(tags)
    return new
