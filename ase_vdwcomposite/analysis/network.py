"""Graphs from one frame: contact pairs, the electrical network of aggregates, networkx views.

Aggregates are the sets of atoms with one tag.  Each aggregate is unwrapped along its own
contacts (:func:`~ase_vdwcomposite.neighbours.aggregate_images`), so it may straddle the cell
boundary or be longer than half the cell.  A *contact* is a pair of particles of different
aggregates — or of an aggregate and one of its own periodic images — whose surface gap
d = |r| − 2R (minimum image, every image within reach) is strictly below the conduction
model's threshold.

The electrical network has one node per aggregate (isolated aggregates included).  Its edges
are kept per periodic image: edge (a, b, s) joins the copy of aggregate a in the home cell to the
copy of b shifted by s (integer lattice vector, the *winding*), with conductance g = Σ g_k over
the contacts between those copies.  The paper's g_ij is the sum over s; windings are what
percolation and the periodic conductance need.
"""
from dataclasses import dataclass

import numpy as np

from ..errors import OverlapError, plain
from ..geometry import CONTACT_TOLERANCE, Scene, particle_radius
from ..neighbours import NeighbourList
from .tunnelling import DEFAULT_THRESHOLD, GapError, as_conduction



@dataclass(frozen=True)
class Contacts:
    """Close particle pairs of one frame and the aggregate geometry.

    Attributes
    ----------
    dim : int
        2 or 3 (see :class:`~ase_vdwcomposite.geometry.Scene`).
    cell, pbc : ndarray
        (d, d) lattice rows, Å; (d,) periodic axes.
    radius : float
        Particle radius R, Å.
    reach : float
        Pairs with surface gap below ``reach`` (Å) are listed.
    tag_a : ndarray (n_a,)
        Tag of each aggregate; aggregates are numbered 0 … n_a − 1 in increasing tag order.
    aggregate_n : ndarray (N,)
        Aggregate index of each atom.
    centre_ad : ndarray (n_a, d)
        Centre of mass of each unwrapped aggregate, Å.
    unwrapped_nd : ndarray (N, d)
        Positions that put every aggregate in one piece, Å.
    i_p, j_p : ndarray (P,)
        Atoms of each pair (ASE meaning: D = pos[j] − pos[i] + S @ cell).
    shift_pd : ndarray (P, d)
        ASE's integer shift S of each pair.
    winding_pd : ndarray (P, d)
        Lattice vector from the copy of i's aggregate to the copy of j's aggregate, integer.
    gap_p : ndarray (P,)
        Surface gap |D| − 2R, Å.
    """

    dim: int
    cell: np.ndarray
    pbc: np.ndarray
    radius: float
    reach: float
    tag_a: np.ndarray
    aggregate_n: np.ndarray
    centre_ad: np.ndarray
    unwrapped_nd: np.ndarray
    i_p: np.ndarray
    j_p: np.ndarray
    shift_pd: np.ndarray
    winding_pd: np.ndarray
    gap_p: np.ndarray

    @property
    def n_aggregates(self):
        return self.tag_a.shape[0]

    @classmethod
    def from_atoms(cls, atoms, radius=None, reach=DEFAULT_THRESHOLD, contact_tolerance=CONTACT_TOLERANCE):
        """Contacts of ``atoms`` with surface gap below ``reach`` (Å).

        Parameters
        ----------
        atoms : ase.Atoms
            Tags are aggregate ids.
        radius : float, optional
            Particle radius R, Å (default ``atoms.info['radius']``).
        reach : float
            Largest surface gap listed, Å (the largest threshold of the models to evaluate).
        contact_tolerance : float
            Relative tolerance on 2R for particles of one aggregate (as the calculator's).

        Raises :class:`~ase_vdwcomposite.OverlapError` naming the atoms when particles of
        different aggregates overlap (a negative gap would count as a contact).
        """
        radius = particle_radius(atoms, radius)
        if not (np.isfinite(reach) and reach > 0):
            raise ValueError(f"reach must be a positive gap in Å, got {plain(reach)}")
        scene = Scene.from_atoms(atoms)
        pos, cell, pbc, tags = scene.positions, scene.cell, scene.pbc, scene.tags
        tag_a, aggregate_n = np.unique(tags, return_inverse=True)
        n_a = tag_a.shape[0]
        if len(atoms) == 0:
            d = scene.dim
            empty = np.zeros(0, dtype=np.int64)
            return cls(d, cell, pbc, radius, float(reach), tag_a, aggregate_n,
                       np.zeros((0, d)), np.zeros((0, d)), empty, empty,
                       np.zeros((0, d), dtype=np.int64), np.zeros((0, d), dtype=np.int64),
                       np.zeros(0))
        nl = NeighbourList(cutoff=2 * radius + reach, skin=0.0, contact=2 * radius,
                           contact_tolerance=contact_tolerance)
        nl.update(pos, cell, pbc, tags)
        images_n = nl.images_n
        i_p, j_p = nl.i_p.astype(np.int64), nl.j_p.astype(np.int64)
        shift_pd = nl.S_p
        vec_pd = pos[j_p] - pos[i_p] + shift_pd @ cell
        gap_p = np.sqrt(np.einsum("pk,pk->p", vec_pd, vec_pd)) - 2 * radius
        if gap_p.size and gap_p.min() < 0:  # a negative gap is no contact: the frame is broken
            q = int(np.argmin(gap_p))
            raise OverlapError(i_p[q], j_p[q], gap_p[q], shift_pd[q])
        winding_pd = shift_pd + images_n[i_p] - images_n[j_p]
        unwrapped = pos + images_n @ cell
        masses = atoms.get_masses()
        mass_a = np.bincount(aggregate_n, weights=masses, minlength=n_a)
        centre_ad = np.stack([np.bincount(aggregate_n, weights=masses * unwrapped[:, k],
                                          minlength=n_a) for k in range(scene.dim)], axis=1)
        centre_ad /= mass_a[:, None]
        return cls(scene.dim, cell, pbc, radius, float(reach), tag_a, aggregate_n, centre_ad,
                   unwrapped, i_p, j_p, shift_pd, winding_pd, gap_p)


@dataclass(frozen=True)
class ElectricalNetwork:
    """One node per aggregate; edges per periodic image (see the module docstring).

    Attributes
    ----------
    contacts : Contacts
    model : conduction model used
    pair_p : ndarray (K,)
        Indices into ``contacts`` of the pairs that conduct (g > 0).
    g_p : ndarray (K,)
        Their conductances, unit ``model.unit``.
    edge_a, edge_b : ndarray (E,)
        Aggregates of each edge, a ≤ b (a == b: an aggregate and its own image).
    winding_ed : ndarray (E, d)
        Winding of each edge (copy of b relative to the home copy of a); for a == b it is
        lexicographically positive.
    g_e : ndarray (E,)
        Edge conductance, Σ g_k over its contacts.
    """

    contacts: Contacts
    model: object
    pair_p: np.ndarray
    g_p: np.ndarray
    edge_a: np.ndarray
    edge_b: np.ndarray
    winding_ed: np.ndarray
    g_e: np.ndarray

    @property
    def n_aggregates(self):
        return self.contacts.n_aggregates

    @property
    def dim(self):
        return self.contacts.dim

    def aggregate_conductances(self):
        """The paper's g_ij: (a, b, g) for a < b, summed over images; self-contacts left out."""
        use = self.edge_a != self.edge_b
        a, b, g = self.edge_a[use], self.edge_b[use], self.g_e[use]
        if a.size == 0:
            return a, b, g
        key = a * self.n_aggregates + b
        uniq, inv = np.unique(key, return_inverse=True)
        return (uniq // self.n_aggregates, uniq % self.n_aggregates,
                np.bincount(inv, weights=g, minlength=uniq.size))

    def graph(self):
        """``networkx.Graph``: nodes 0 … n_a − 1 (attributes ``tag``, ``centre`` Å), edges
        a < b with ``g`` (the paper's g_ij) and ``contacts`` (number of particle pairs).
        Contacts of an aggregate with its own images are not edges here."""
        import networkx as nx

        c = self.contacts
        graph = nx.Graph()
        for a in range(self.n_aggregates):
            graph.add_node(a, tag=int(c.tag_a[a]), centre=c.centre_ad[a].copy())
        pa = c.aggregate_n[c.i_p[self.pair_p]]
        pb = c.aggregate_n[c.j_p[self.pair_p]]
        for x, y, g in zip(pa, pb, self.g_p):
            if x == y:
                continue
            x, y = (int(x), int(y)) if x < y else (int(y), int(x))
            if graph.has_edge(x, y):
                graph[x][y]["g"] += float(g)
                graph[x][y]["contacts"] += 1
            else:
                graph.add_edge(x, y, g=float(g), contacts=1)
        return graph


def electrical_network(atoms, conduction=None, radius=None, contacts=None):
    """The electrical network of aggregates of one frame.

    Parameters
    ----------
    atoms : ase.Atoms or None
        The frame (tags = aggregates); may be None when ``contacts`` is given.
    conduction : conduction model or callable g(d), optional
        Default ``Threshold(30 Å)``; see :mod:`~ase_vdwcomposite.analysis.tunnelling`.
    radius : float, optional
        Particle radius R, Å (default ``atoms.info['radius']``).
    contacts : Contacts, optional
        Precomputed pairs (reach ≥ the model's threshold), to evaluate several models on one
        frame without searching pairs again.

    Raises :class:`~ase_vdwcomposite.analysis.tunnelling.GapError` naming the two atoms when
    the model cannot evaluate a pair's gap (Simmons: d ≤ 0).
    """
    model = as_conduction(conduction)
    if contacts is None:
        contacts = Contacts.from_atoms(atoms, radius=radius, reach=model.threshold)
    elif contacts.reach < model.threshold:
        raise ValueError(f"contacts were listed up to a gap of {contacts.reach:g} Å but model "
                         f"{model!r} needs {model.threshold:g} Å")
    c = contacts
    under = np.flatnonzero(c.gap_p < model.threshold)
    try:
        g = np.asarray(model(c.gap_p[under]), dtype=float).reshape(under.shape)
    except GapError as err:
        if err.index is None:
            raise
        k = int(under[err.index])
        i, j, s = int(c.i_p[k]), int(c.j_p[k]), c.shift_pd[k]
        img = f" (image {tuple(int(x) for x in s)})" if s.any() else ""
        raise GapError(f"{model!r}: atoms {i} and {j}{img} of aggregates with tags "
                       f"{c.tag_a[c.aggregate_n[i]]} and {c.tag_a[c.aggregate_n[j]]} have "
                       f"surface gap {c.gap_p[k]:.6g} Å: {err.reason}", c.gap_p[k], index=k,
                       i=i, j=j, shift=tuple(int(x) for x in s), reason=err.reason) from err
    bad = np.flatnonzero(~(np.isfinite(g) & (g >= 0)))
    if bad.size:
        k = int(under[bad[0]])
        raise ValueError(f"{model!r} gave conductance {float(g[bad[0]])!r} for atoms "
                         f"{c.i_p[k]} and {c.j_p[k]} (gap {c.gap_p[k]:.6g} Å); it must be "
                         "finite and >= 0")
    live = g > 0
    pair_p, g_p = under[live], g[live]
    a = c.aggregate_n[c.i_p[pair_p]]
    b = c.aggregate_n[c.j_p[pair_p]]
    s = c.winding_pd[pair_p].copy()
    flip = a > b
    a, b = np.where(flip, b, a), np.where(flip, a, b)
    s[flip] *= -1
    if s.size:  # a == b: s and −s are one edge; keep the lexicographically positive one
        first = np.argmax(s != 0, axis=1)
        lead = s[np.arange(s.shape[0]), first]
        s[(a == b) & (lead < 0)] *= -1
    d = c.dim
    if pair_p.size:
        rows = np.column_stack([a, b, s])
        uniq, inv = np.unique(rows, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        g_e = np.bincount(inv, weights=g_p, minlength=uniq.shape[0])
        edge_a = np.ascontiguousarray(uniq[:, 0])
        edge_b = np.ascontiguousarray(uniq[:, 1])
        winding_ed = np.ascontiguousarray(uniq[:, 2:])
    else:
        edge_a = edge_b = np.zeros(0, dtype=np.int64)
        winding_ed = np.zeros((0, d), dtype=np.int64)
        g_e = np.zeros(0)
    return ElectricalNetwork(c, model, pair_p, g_p, edge_a, edge_b, winding_ed, g_e)


def electrical_graph(atoms, conduction=None, radius=None):
    """``networkx.Graph`` of aggregates with edge attribute ``g`` (the paper's g_ij = Σ g_k);
    see :meth:`ElectricalNetwork.graph`."""
    return electrical_network(atoms, conduction, radius).graph()


def particle_graph(atoms, conduction=None, radius=None, bonds=True, contact_tolerance=CONTACT_TOLERANCE):
    """``networkx.Graph`` of particles and their conducting contacts (for the van der Waals
    interaction graph see :func:`interaction_graph`).

    Nodes are atom indices (attributes ``aggregate`` = tag, ``position`` = unwrapped position,
    Å).  Edges of kind ``"contact"`` join particles of different aggregates (or of an
    aggregate and its image) that conduct under ``conduction``, with ``gap`` (Å), ``g`` and
    ``shift`` (ASE's S); with ``bonds``, edges of kind ``"aggregate"`` join touching particles
    of one aggregate (centre distance 2R within ``contact_tolerance``).
    """
    import networkx as nx

    net = electrical_network(atoms, conduction, radius)
    c = net.contacts
    graph = nx.Graph()
    for n in range(c.aggregate_n.shape[0]):
        graph.add_node(n, aggregate=int(c.tag_a[c.aggregate_n[n]]),
                       position=c.unwrapped_nd[n].copy())
    for k, g in zip(net.pair_p, net.g_p):
        graph.add_edge(int(c.i_p[k]), int(c.j_p[k]), kind="contact", gap=float(c.gap_p[k]),
                       g=float(g), shift=tuple(int(x) for x in c.shift_pd[k]))
    if bonds:
        lo, hi = 2 * c.radius * (1 - contact_tolerance), 2 * c.radius * (1 + contact_tolerance)
        order = np.argsort(c.aggregate_n, kind="stable")
        bounds = np.searchsorted(c.aggregate_n[order], np.arange(c.n_aggregates + 1))
        for a in range(c.n_aggregates):
            members = order[bounds[a]:bounds[a + 1]]
            u = c.unwrapped_nd[members]
            r = np.linalg.norm(u[:, None] - u[None], axis=2)
            for x, y in zip(*np.nonzero(np.triu((r >= lo) & (r <= hi), 1))):
                graph.add_edge(int(members[x]), int(members[y]), kind="aggregate")
    return graph


def interaction_graph(atoms, cutoff=None, radius=None, contact_tolerance=CONTACT_TOLERANCE):
    """The paper's particle interaction graph: ``networkx.Graph`` of particles with an edge
    for every pair that interacts through the van der Waals term.

    Parameters
    ----------
    atoms : ase.Atoms
        Tags are aggregate ids.
    cutoff : float, optional
        Centre-distance cutoff, Å (default the paper's 800 nm, ``units.PAPER_CUTOFF``).
    radius : float, optional
        Particle radius R, Å (default ``atoms.info['radius']``); used to unwrap aggregates.

    Nodes are atom indices (attribute ``aggregate`` = tag).  Pairs of particles of one copy of
    an aggregate are not edges (they are rigidly bonded); particles of different aggregates,
    and of different periodic copies of one aggregate, are.  Edge attributes: ``distance``
    (centre distance of the nearest image, Å), ``gap`` (distance − 2R, Å), ``shift`` (ASE's S
    of that image) and ``images`` (how many images lie within the cutoff; > 1 only for cutoffs
    beyond half the cell).  A particle within the cutoff of its own image has a self-loop.
    """
    import networkx as nx

    from ..units import PAPER_CUTOFF

    cutoff = PAPER_CUTOFF if cutoff is None else float(cutoff)
    radius = particle_radius(atoms, radius)
    scene = Scene.from_atoms(atoms)
    nl = NeighbourList(cutoff=cutoff, skin=0.0, contact=2 * radius,
                       contact_tolerance=contact_tolerance)
    nl.update(scene.positions, scene.cell, scene.pbc, scene.tags)
    i_p, j_p, shift_pd = nl.i_p, nl.j_p, nl.S_p
    vec_pd = scene.positions[j_p] - scene.positions[i_p] + shift_pd @ scene.cell
    r_p = np.sqrt(np.einsum("pk,pk->p", vec_pd, vec_pd))
    graph = nx.Graph()
    tags = scene.tags
    graph.add_nodes_from((n, {"aggregate": int(tags[n])}) for n in range(len(atoms)))
    for i, j, s, r in zip(i_p.tolist(), j_p.tolist(), shift_pd.tolist(), r_p.tolist()):
        if graph.has_edge(i, j):
            data = graph[i][j]
            data["images"] += 1
            if r >= data["distance"]:
                continue
        else:
            graph.add_edge(i, j, images=1)
            data = graph[i][j]
        data.update(distance=r, gap=r - 2 * radius, shift=tuple(s))
    return graph


def minimum_image(vec_kd, cell, pbc):
    """Minimum-image versions of difference vectors (K, d), Å, for any cell.

    Orthorhombic cells are reduced by rounding; other cells by ``ase.geometry.find_mic``
    (Minkowski-reduced, exact for any cell).  Non-periodic axes are left alone.
    """
    vec_kd = np.asarray(vec_kd, dtype=float)
    cell = np.asarray(cell, dtype=float)
    pbc = np.asarray(pbc, dtype=bool)
    d = cell.shape[0]
    if not pbc.any():
        return vec_kd
    if np.count_nonzero(cell - np.diag(np.diag(cell))) == 0:
        out = vec_kd.copy()
        for k in np.flatnonzero(pbc):
            length = cell[k, k]
            out[:, k] -= length * np.round(out[:, k] / length)
        return out
    from ase.geometry import find_mic

    if d == 2:
        cell3 = np.zeros((3, 3))
        cell3[:2, :2] = cell
        cell3[2, 2] = 1.0
        v3 = np.zeros((vec_kd.shape[0], 3))
        v3[:, :2] = vec_kd
        return find_mic(v3, cell3, list(pbc) + [False])[0][:, :2]
    return find_mic(vec_kd, cell, pbc)[0]
