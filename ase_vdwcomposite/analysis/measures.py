"""Connectivity and conductivity measures of the electrical network of one frame.

With g_ij the paper's aggregate-pair conductance (Σ g_k over contacts, all images) and n the
number of aggregates (isolated ones included):

* ``kbar`` — weighted mean nodal degree k̄ = Σ_i Σ_{j≠i} g_ij / n = 2 Σ_{i<j} g_ij / n, unit g
  (docs/model.md §7; contacts of an aggregate with its own image are not counted).
* ``sigmabar`` — σ̄ = Σ_{i<j} σ_ij r_ij with σ_ij = 1 / R_eff(i, j) (0 between components) and
  r_ij the minimum-image distance of the aggregates' centres of mass; unit g·Å.
* ``rhobar`` — ρ̄ = 1/σ̄, unit 1/(g·Å); ``inf`` for a network without edges.
* ``n_components``, ``largest_component`` — connected components of aggregates (isolated
  aggregates count as components) and the size of the largest, in aggregates.
* ``percolates_x`` (``_y``, ``_z``) — whether some cluster wraps the periodic cell along lattice
  vector a₁ (a₂, a₃): it holds a cycle of contacts whose net lattice winding has a non-zero
  component along that vector.  NaN for a non-periodic axis.
* ``conductance_x`` (``_y``, ``_z``) — macroscopic two-terminal conductance along that lattice
  vector: the periodic network with the potential dropping by 1 per cell period along it
  (contacts crossing the boundary carry the jump), total current through a cross-section, unit
  g (see :func:`~ase_vdwcomposite.analysis.resistance.periodic_conductance`).  For an
  orthorhombic 2D cell it is the sheet conductance × L_y / L_x.  NaN for a non-periodic axis.
* ``n_aggregates``, ``n_contacts`` (conducting particle pairs), ``n_edges`` (conducting
  aggregate pairs i < j).

g is the conduction model's unit (``Threshold``: 1, a contact count; ``Simmons``: S).
"""
import numpy as np

from .._jit import jit
from ..errors import plain
from .network import electrical_network, minimum_image
from .resistance import components, effective_resistances, periodic_conductance

AXES = "xyz"


def measure_names(dim):
    """Keys of :func:`compute_measures` for a ``dim``-dimensional scene, in order."""
    return (["n_aggregates", "n_contacts", "n_edges", "kbar", "sigmabar", "rhobar",
             "n_components", "largest_component"]
            + [f"percolates_{AXES[k]}" for k in range(dim)]
            + [f"conductance_{AXES[k]}" for k in range(dim)])


def measure_units(unit="g"):
    """Unit of each measure for conductances in ``unit``."""
    return {"n_aggregates": "1", "n_contacts": "1", "n_edges": "1", "kbar": unit,
            "sigmabar": f"{unit}·Å", "rhobar": f"1/({unit}·Å)", "n_components": "1",
            "largest_component": "1", "percolates_x": "1", "percolates_y": "1",
            "percolates_z": "1", "conductance_x": unit, "conductance_y": unit,
            "conductance_z": unit}


@jit
def _cycle_windings(n, edge_a, edge_b, winding_ed):
    """Net winding of the cycle each edge closes in a BFS spanning forest, (E, d) integer.

    off[v]: lattice image of node v's copy reached from its component's root; an edge a → b
    (copy of b at winding s) closes a cycle of winding off[a] + s − off[b] (zero for tree edges).
    """
    m = edge_a.shape[0]
    d = winding_ed.shape[1]
    deg = np.zeros(n + 1, dtype=np.int64)
    for e in range(m):
        deg[edge_a[e] + 1] += 1
        deg[edge_b[e] + 1] += 1
    for v in range(n):
        deg[v + 1] += deg[v]
    nbr = np.empty(2 * m, dtype=np.int64)
    sgn = np.empty(2 * m, dtype=np.int64)
    eid = np.empty(2 * m, dtype=np.int64)
    fill = deg[:-1].copy()
    for e in range(m):
        for end in range(2):
            v = edge_a[e] if end == 0 else edge_b[e]
            u = edge_b[e] if end == 0 else edge_a[e]
            t = fill[v]
            fill[v] += 1
            nbr[t] = u
            sgn[t] = 1 if end == 0 else -1
            eid[t] = e
    off = np.zeros((n, d), dtype=np.int64)
    seen = np.zeros(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    for root in range(n):
        if seen[root]:
            continue
        seen[root] = True
        queue[0] = root
        head, tail = 0, 1
        while head < tail:
            v = queue[head]
            head += 1
            for t in range(deg[v], deg[v + 1]):
                u = nbr[t]
                if not seen[u]:
                    seen[u] = True
                    for k in range(d):
                        off[u, k] = off[v, k] + sgn[t] * winding_ed[eid[t], k]
                    queue[tail] = u
                    tail += 1
    out = np.empty((m, d), dtype=np.int64)
    for e in range(m):
        for k in range(d):
            out[e, k] = off[edge_a[e], k] + winding_ed[e, k] - off[edge_b[e], k]
    return out


@jit
def _sigma_bar_orthorhombic(centre_ad, R, lengths, periodic):
    """:func:`_sigma_bar` for a diagonal cell (``lengths`` (d,), ``periodic`` (d,) bool): one
    pass over the upper triangle, each row summed before it is added (error ~2n eps)."""
    n, d = centre_ad.shape
    total = 0.0
    for i in range(n - 1):
        row = 0.0
        for j in range(i + 1, n):
            r_ij = R[i, j]
            if not np.isfinite(r_ij):
                continue
            r2 = 0.0
            for k in range(d):
                x = centre_ad[j, k] - centre_ad[i, k]
                if periodic[k]:
                    x -= lengths[k] * np.round(x / lengths[k])
                r2 += x * x
            row += np.sqrt(r2) / r_ij
        total += row
    return total


def _sigma_bar(centre_ad, R, cell, pbc):
    """Σ_{i<j} r_ij / R_ij over the pairs with finite R (same component), g·Å; r_ij is the
    minimum-image distance of the centres (Å).  Diagonal cells in one compiled pass (2 000
    aggregates: ~10 ms instead of ~0.2 s); other cells row chunks at a time (bounded memory)
    with ``minimum_image``."""
    cell = np.asarray(cell, dtype=float)
    if np.count_nonzero(cell - np.diag(np.diag(cell))) == 0:
        return float(_sigma_bar_orthorhombic(np.ascontiguousarray(centre_ad, dtype=float), R,
                                             np.diag(cell).copy(),
                                             np.asarray(pbc, dtype=np.bool_)))
    return _sigma_bar_chunked(centre_ad, R, cell, pbc)


def _sigma_bar_chunked(centre_ad, R, cell, pbc):
    """:func:`_sigma_bar` for any cell, by rows in chunks through ``minimum_image``."""
    n = R.shape[0]
    total = 0.0
    chunk = max(1, 2**21 // max(n, 1))
    for start in range(0, n - 1, chunk):
        rows = np.arange(start, min(n - 1, start + chunk))
        R_r = R[rows]
        ii, jj = np.nonzero((np.arange(n)[None, :] > rows[:, None]) & np.isfinite(R_r))
        if ii.size:
            vec = minimum_image(centre_ad[jj] - centre_ad[rows[ii]], cell, pbc)
            total += float(np.sum(np.sqrt(np.einsum("pk,pk->p", vec, vec)) / R_r[ii, jj]))
    return total


def compute_measures(net):
    """All measures of an :class:`~ase_vdwcomposite.analysis.network.ElectricalNetwork` as a
    dict (keys :func:`measure_names`; see the module docstring for their meaning and units)."""
    n = net.n_aggregates
    d = net.dim
    a, b, g = net.aggregate_conductances()
    out = {"n_aggregates": n, "n_contacts": int(net.pair_p.size), "n_edges": int(a.size),
           "kbar": 2.0 * float(g.sum()) / n if n else np.nan}
    if n:
        n_comp, label = components(n, a, b)
        R = effective_resistances(n, a, b, g)
        sigma = _sigma_bar(net.contacts.centre_ad, R, net.contacts.cell, net.contacts.pbc)
        largest = int(np.bincount(label).max())
    else:
        n_comp, label, sigma, largest = 0, np.zeros(0, dtype=np.int64), 0.0, 0
    out["sigmabar"] = sigma
    out["rhobar"] = 1.0 / sigma if sigma > 0 else np.inf
    out["n_components"] = int(n_comp)
    out["largest_component"] = largest
    pbc = net.contacts.pbc
    if net.edge_a.size:
        cyc = _cycle_windings(n, net.edge_a, net.edge_b, net.winding_ed.astype(np.int64))
    else:
        cyc = np.zeros((0, d), dtype=np.int64)
    for k in range(d):
        out[f"percolates_{AXES[k]}"] = bool(np.any(cyc[:, k] != 0)) if pbc[k] else np.nan
    for k in range(d):
        if not pbc[k]:
            out[f"conductance_{AXES[k]}"] = np.nan
        elif np.any(cyc[:, k] != 0):
            out[f"conductance_{AXES[k]}"] = periodic_conductance(
                n, net.edge_a, net.edge_b, net.g_e, net.winding_ed[:, k])
        else:
            out[f"conductance_{AXES[k]}"] = 0.0
    return out


def sigmabar_estimate(net, samples=2000, grounds=50, seed=0):
    """Monte-Carlo estimate of σ̄ (g·Å) with its standard error, for networks whose exact
    all-pairs resistances (O(b³) in the largest biconnected block b) cost too much.

    Unordered pairs of aggregates in one component are drawn uniformly: ``grounds`` nodes j,
    each with probability ∝ (its component's size − 1), and for each ``samples // grounds``
    partners i uniformly among the rest of j's component.  One sparse factorisation of the
    Laplacian with j grounded (SuperLU) gives R_ij = v_i of L_j v = e_i for all of j's
    partners at once.  The estimate is P · mean(r_ij / R_ij), P the number of such pairs; its
    standard error is P · the spread of the ``grounds`` group means / √grounds (pairs that
    share j are correlated; inf with one ground).

    Accuracy: a float64 solve of the grounded Laplacian loses about eps · g_max/g_min
    relative, unlike :func:`~.resistance.effective_resistances` — fine for the threshold
    models (unit conductances) and spreads up to ~1e8; for Simmons networks with wider
    spreads use the exact path.  Returns ``(estimate, standard error)``; (0, 0) without pairs.
    """
    import scipy.sparse
    import scipy.sparse.linalg

    for name, value in (("samples", samples), ("grounds", grounds)):
        if int(value) != value or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {plain(value)}")
    if grounds > samples:
        raise ValueError(f"grounds ({grounds}) must not exceed samples ({samples})")
    n = net.n_aggregates
    a, b, g = net.aggregate_conductances()
    if n < 2 or a.size == 0:
        return 0.0, 0.0
    n_comp, label = components(n, a, b)
    size = np.bincount(label, minlength=n_comp)
    pairs = float((size * (size - 1) // 2).sum())
    if pairs == 0:
        return 0.0, 0.0
    rng = np.random.default_rng(seed)
    weight = (size[label] - 1).astype(float)
    grounds = int(grounds)
    per = int(samples) // grounds
    lap = scipy.sparse.coo_matrix((np.concatenate([-g, -g, g, g]),
                                   (np.concatenate([a, b, a, b]), np.concatenate([b, a, a, b]))),
                                  shape=(n, n)).tocsr()
    cell, pbc = net.contacts.cell, net.contacts.pbc
    centre = net.contacts.centre_ad
    means = np.empty(grounds)
    for t, j in enumerate(rng.choice(n, size=grounds, p=weight / weight.sum())):
        nodes = np.flatnonzero(label == label[j])
        others = nodes[nodes != j]
        i = rng.choice(others, size=per)
        sub = lap[others][:, others].tocsc()  # the component with j grounded
        local = np.searchsorted(others, i)
        rhs = np.zeros((others.size, per))
        rhs[local, np.arange(per)] = 1.0
        lu = scipy.sparse.linalg.splu(sub, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                      options={"SymmetricMode": True})
        r_ij = lu.solve(rhs)[local, np.arange(per)]
        vec = minimum_image(centre[i] - centre[j], cell, pbc)
        means[t] = np.mean(np.linalg.norm(vec, axis=1) / r_ij)
    sem = pairs * float(np.std(means, ddof=1)) / np.sqrt(grounds) if grounds > 1 else np.inf
    return pairs * float(means.mean()), sem


def network_measures(atoms, conduction=None, radius=None):
    """Connectivity and conductivity measures of one frame.

    Parameters
    ----------
    atoms : ase.Atoms
        Tags are aggregate ids.
    conduction : conduction model or callable g(d), optional
        ``Threshold(distance)``, ``Simmons(barrier, ...)``, or any g(d) with d in Å (default
        ``Threshold(30 Å)``, the paper's 3 nm).
    radius : float, optional
        Particle radius R, Å (default ``atoms.info['radius']``).

    Returns
    -------
    dict
        ``kbar`` (g), ``sigmabar`` (g·Å), ``rhobar`` (1/(g·Å), inf without edges),
        ``n_components`` and the other keys of :mod:`~ase_vdwcomposite.analysis.measures`.
    """
    return compute_measures(electrical_network(atoms, conduction, radius))
