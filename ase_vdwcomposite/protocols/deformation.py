"""Deformation gradients and the rigid deformation of a cell of aggregates.

A deformation gradient F (d × d) maps positions x → F x; the cell's rows (lattice vectors)
become ``cell @ F.T``.  Presets (``stretch`` λ = 1 + engineering strain along x):

* :func:`isochoric_uniaxial` — the paper's: diag(λ, 1/λ) in 2D, diag(λ, λ^-½, λ^-½) in 3D;
* :func:`uniaxial` — lateral engineering strain −ν (λ − 1) (ν the Poisson ratio);
* :func:`biaxial` — diag(λx, λy[, λz]);
* :func:`simple_shear` — I + γ e_x ⊗ e_y (x += γ y);
* any F through :class:`Deformation` with ``mode="linear"``: F(s) = I + s A.

:func:`deform` changes the cell with the aggregates moving rigidly: centres follow the cell
(fractional coordinates kept), orientations unchanged.  Moving touching aggregates' centres
affinely closes their contact by the strain times the distance of their *centres* (for the
paper's first 2.5 % step up to 125 Å against a 1.9 Å gap), which the Everaers wall cannot
take (infinite energy).  So :func:`deform` then separates the pairs the move pushed into each
other: each such pair of aggregates is translated apart along the line of the two particles'
centres, in proportion to the other aggregate's number of particles, until every pair is at
least at half of min(its gap before the move, the gap of the vdW well) — the minimiser's own
rule for a step (no gap closes by more than half); Gauss–Seidel sweeps in a fixed
order (deterministic).  With a predictor (``predict``, the linear response of the equilibrium,
``response.py``) the aggregates first take the predicted non-affine motion — contacts roll
instead of being pressed together — and only the few pairs the prediction leaves too close are
pushed.  Where the contacts jam (a chain that only rotations or sliding can
shorten; seen at 30 % density near 45 % strain) the step is split in halves with a
minimisation between them; the runner's minimisations let an overloaded aggregate neck yield
(:mod:`.yielding`), which is what opens a chain that no rigid motion can shorten.  This is a
starting point only — the minimiser then finds the equilibrium in the new cell.

:func:`open_pair` uses the same sweeps to open the broken neck of an aggregate that yielded.
"""
from dataclasses import dataclass

import numpy as np

from .. import units
from .._jit import jit
from ..errors import plain
from ..neighbours import NeighbourList
from ..potentials.everaers import Everaers
from ..rigid.constraint import RigidAggregates

MODES = ("isochoric", "uniaxial", "biaxial", "shear", "linear")


def _check_stretch(stretch):
    stretch = float(stretch)
    if not (np.isfinite(stretch) and stretch > 0):
        raise ValueError(f"stretch must be a positive number (1 = undeformed), got {plain(stretch)}")
    return stretch


def _check_dim(dim):
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {plain(dim)}")
    return int(dim)


def isochoric_uniaxial(stretch, dim=2):
    """The paper's isochoric uniaxial stretch λ along x: diag(λ, 1/λ) (2D) or
    diag(λ, λ^-½, λ^-½) (3D); det F = 1."""
    lam = _check_stretch(stretch)
    if _check_dim(dim) == 2:
        return np.diag([lam, 1.0 / lam])
    return np.diag([lam, lam**-0.5, lam**-0.5])


def uniaxial(stretch, poisson=0.0, dim=2):
    """Uniaxial stretch λ along x with lateral engineering strain −ν (λ − 1) (ν = ``poisson``;
    ν = 0: no lateral contraction)."""
    lam = _check_stretch(stretch)
    lat = 1.0 - float(poisson) * (lam - 1.0)
    if not lat > 0:
        raise ValueError(f"Poisson ratio {plain(poisson)} at stretch {plain(lam)} gives a lateral "
                         f"stretch {plain(lat)} <= 0")
    return np.diag([lam] + [lat] * (_check_dim(dim) - 1))


def biaxial(stretch_x, stretch_y=None, dim=2, stretch_z=1.0):
    """diag(λx, λy) (2D) or diag(λx, λy, λz) (3D); λy defaults to λx (equibiaxial)."""
    lx = _check_stretch(stretch_x)
    ly = lx if stretch_y is None else _check_stretch(stretch_y)
    if _check_dim(dim) == 2:
        return np.diag([lx, ly])
    return np.diag([lx, ly, _check_stretch(stretch_z)])


def simple_shear(gamma, dim=2):
    """Simple shear x += γ y: F = I + γ e_x ⊗ e_y."""
    f = np.eye(_check_dim(dim))
    f[0, 1] = float(gamma)
    return f


@dataclass(frozen=True)
class Deformation:
    """A one-parameter family of deformation gradients F(s), s the protocol's strain.

    Parameters
    ----------
    mode : {"isochoric", "uniaxial", "biaxial", "shear", "linear"}
        ``"isochoric"`` (default, the paper's): :func:`isochoric_uniaxial` at λ = 1 + s;
        ``"uniaxial"``: :func:`uniaxial` at λ = 1 + s with ``poisson``; ``"biaxial"``:
        λx = 1 + s, λy = 1 + ``ratio`` s (3D: λz = 1); ``"shear"``: :func:`simple_shear`, γ = s;
        ``"linear"``: F = I + s A with A = ``matrix`` (any F at s = 1).
    poisson : float
        Poisson ratio ν of ``"uniaxial"``.
    ratio : float
        ε_y / ε_x of ``"biaxial"``.
    matrix : tuple of tuples, optional
        A (d × d) of ``"linear"``.
    """

    mode: str = "isochoric"
    poisson: float = 0.0
    ratio: float = 1.0
    matrix: tuple = None

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"deformation mode must be one of {MODES}, got {self.mode!r}")
        if self.matrix is not None:
            m = np.asarray(self.matrix, dtype=float)
            if m.ndim != 2 or m.shape[0] != m.shape[1] or m.shape[0] not in (2, 3):
                raise ValueError(f"matrix must be 2 × 2 or 3 × 3, got shape {m.shape}")
            object.__setattr__(self, "matrix", tuple(tuple(float(x) for x in row) for row in m))
        elif self.mode == "linear":
            raise ValueError("mode 'linear' needs matrix= (A of F = I + s A)")

    def gradient(self, strain, dim):
        """F (dim × dim) at protocol strain ``strain``."""
        s = float(strain)
        if self.mode == "isochoric":
            return isochoric_uniaxial(1.0 + s, dim)
        if self.mode == "uniaxial":
            return uniaxial(1.0 + s, self.poisson, dim)
        if self.mode == "biaxial":
            return biaxial(1.0 + s, 1.0 + self.ratio * s, dim)
        if self.mode == "shear":
            return simple_shear(s, dim)
        a = np.asarray(self.matrix)
        if a.shape[0] != _check_dim(dim):
            raise ValueError(f"matrix is {a.shape[0]} × {a.shape[0]}, the scene is {dim}D")
        return np.eye(dim) + s * a

    def todict(self):
        return dict(mode=self.mode, poisson=self.poisson, ratio=self.ratio,
                    matrix=None if self.matrix is None else [list(r) for r in self.matrix])

    @classmethod
    def fromdict(cls, d):
        m = d.get("matrix")
        return cls(d["mode"], d.get("poisson", 0.0), d.get("ratio", 1.0),
                   None if m is None else tuple(tuple(r) for r in m))


def deformed_cell(reference_cell, gradient):
    """The (3, 3) cell ``reference_cell @ F.T`` for a (d × d) F (2D: the third row is kept)."""
    cell = np.array(reference_cell, dtype=float).reshape(3, 3)
    f = np.eye(3)
    d = np.shape(gradient)[0]
    f[:d, :d] = gradient
    return cell @ f.T


#: A pair may end an affine increment at this fraction of min(its gap before, the floor), as
#: the minimiser lets a step close at most half of a gap: the slack lets small increments
#: through without any push, so splitting always ends.
SLACK = 0.5
#: The same after a predicted move (``predict``): the prediction leaves few pairs too close,
#: and pushing them only as far as needed for a finite energy keeps the sweeps from jamming a
#: loop of compressed contacts (measured at 30 %: 0.2 never jammed in the paper's ramp, 0.3
#: and 0.5 did); the minimiser opens them.
PREDICTED_SLACK = 0.2


class JammedError(RuntimeError):
    """The separation sweeps did not resolve the overlaps of an affine move."""


@dataclass
class Separation:
    """What :func:`deform` did: affine increments (1 unless the step had to be split), how
    many of them with the predicted motion, relaxations between them, pairs pushed apart,
    Gauss–Seidel sweeps, the largest total translation of an aggregate by the pushes (Å) and
    the smallest gap after the last increment (Å)."""
    increments: int = 0
    predicted: int = 0
    relaxations: int = 0
    pairs: int = 0
    sweeps: int = 0
    max_shift: float = 0.0
    min_gap: float = np.inf
    #: What the last ``relax`` between increments returned (None: none, or it returned None)
    last_relaxation: object = None


def deform(atoms, cell, floor=None, *, relax=None, radius=None, max_sweeps=500, max_splits=10,
           predict=None):
    """Change the cell of ``atoms`` with rigid aggregates: centres follow the cell affinely,
    orientations are kept, then pairs the move pushed too close are separated (see the module
    docstring).

    When the pushes cannot resolve the overlaps within ``max_sweeps`` sweeps (a jammed chain
    of contacts that only rotations or sliding can shorten), the deformation is split in two
    halves with ``relax(atoms)`` (a minimisation at the intermediate cell) between them,
    recursively up to ``max_splits`` times.

    Parameters
    ----------
    atoms : ase.Atoms
        With a :class:`~ase_vdwcomposite.RigidAggregates` constraint (attached if missing).
    cell : array (3, 3)
        The new cell, Å.
    floor : float, optional
        A pair ends at least at half of min(its gap before, ``floor``), Å (default the gap of
        the Everaers well of the paper's particles at the radius, :attr:`Everaers.well_gap`:
        1.9304 Å at 500 Å).
    relax : callable, optional
        ``relax(atoms)`` minimises at an intermediate cell; without it a jam raises
        :class:`JammedError`.  What it returns (a ``MinimiseResult``, say) is kept as
        ``Separation.last_relaxation`` and named in the error should the step still jam.
    radius : float, optional
        Particle radius R, Å (default the constraint's).
    max_sweeps : int
        Gauss–Seidel sweeps of one increment before it is split.
    max_splits : int
        Deepest recursion of the splitting (the smallest increment is 2^-max_splits of the
        step).
    predict : callable, optional
        ``predict(atoms, cell)`` is called before each affine increment and returns
        ``apply(atoms)``, which moves the aggregates once their centres are in ``cell`` (the
        non-affine motion of the linear response, :func:`.response.predictor`).  Pairs then
        end at least at :data:`PREDICTED_SLACK` of their gap; an increment that jams is
        tried again without the prediction.

    Returns
    -------
    Separation
    """
    con = _constraint(atoms)
    R = float(con.radius if radius is None else radius)
    if floor is None:
        floor = Everaers(R, units.PAPER_SIGMA, units.PAPER_HAMAKER).well_gap
    floor = float(floor)
    out = Separation()
    _reach(atoms, con, np.array(cell, dtype=float), 2.0 * R, floor, relax, max_sweeps,
           max_splits, 0, out, predict)
    return out


def _reach(atoms, con, cell, contact, floor, relax, max_sweeps, max_splits, depth, out,
           predict=None, gaps0=None):
    """Deform to ``cell`` in one affine increment — with the predicted non-affine motion when
    ``predict`` is given, and without it when that one jams — or split it (see
    :func:`deform`).  ``gaps0``: what :func:`_start_gaps` gives at the state of ``atoms``
    (made when None)."""
    pos0, cell0 = atoms.positions.copy(), atoms.cell.array.copy()
    if gaps0 is None:  # (the retry starts from the same state)
        gaps0 = _start_gaps(atoms, con, contact, floor)
    for pred in ((predict, None) if predict is not None else (None,)):
        try:
            _affine_increment(atoms, con, cell, contact, floor, max_sweeps, out, pred,
                              gaps0=gaps0)
            out.increments += 1
            out.predicted += pred is not None
            return
        except JammedError as err:
            jam = err
            con.restore(atoms, pos0, cell0)
    if relax is None or depth >= max_splits:
        last = "" if out.last_relaxation is None else \
            f"; the last relaxation between increments: {out.last_relaxation}"
        raise JammedError(f"{jam} in an increment of 2^-{depth} of the step{last}") from None
    mid = cell0 + 0.5 * (cell - cell0)
    # (the first half starts from the state restored exactly: gaps0 is its start gaps, a
    # function of the positions, cell, pbc and tags alone)
    _reach(atoms, _constraint(atoms), mid, contact, floor, relax, max_sweeps, max_splits,
           depth + 1, out, predict, gaps0)
    done = relax(atoms)
    out.relaxations += 1
    if done is not None:
        out.last_relaxation = done
    # (a relaxation may split an aggregate at a neck that yields: its constraint is new)
    _reach(atoms, _constraint(atoms), cell, contact, floor, relax, max_sweeps, max_splits,
           depth + 1, out, predict)


def _constraint(atoms):
    """The :class:`RigidAggregates` of ``atoms`` (attached if missing)."""
    con = next((c for c in atoms.constraints if isinstance(c, RigidAggregates)), None)
    return RigidAggregates.attach(atoms) if con is None else con


def open_pair(atoms, i, j, gap, floor, *, max_sweeps=500):
    """Push particles ``i`` and ``j`` of two aggregates apart to the surface gap ``gap`` (Å) in
    the current cell, keeping every other pair at :data:`SLACK` × min(its gap now, ``floor``,
    Å: the gap of the van der Waals well) by the separation sweeps of :func:`deform` (the broken neck of an aggregate that yielded
    becomes a contact at a finite energy this way).  Returns the :class:`Separation`; raises
    :class:`JammedError` when the sweeps cannot make room."""
    con = _constraint(atoms)
    if atoms.get_tags()[i] == atoms.get_tags()[j]:
        raise ValueError(f"particles {int(i)} and {int(j)} are in one aggregate: no gap to "
                         "open between them")
    out = Separation()
    _affine_increment(atoms, con, atoms.cell.array.copy(), 2.0 * con.radius, float(floor),
                      max_sweeps, out, pin=(int(i), int(j), float(gap)))
    out.increments = 1
    return out


def _start_gaps(atoms, con, contact, floor):
    """The pairs of ``atoms`` closer than ``floor`` (surface gap, Å) and their gaps
    (:func:`_pair_gaps`)."""
    before = con.scene(atoms)  # (shared with the predictor's RigidSystem at this state)
    close = NeighbourList(contact + floor, 0.0, contact, con.tolerance)
    close.update(before.positions, before.cell, before.pbc, before.tags)
    return _pair_gaps(before, close, contact)


def _affine_increment(atoms, con, cell, contact, floor, max_sweeps, out, predict=None,
                      pin=None, gaps0=None):
    """Affine move of the centres to ``cell``, then Gauss–Seidel separation sweeps; raises
    :class:`JammedError` (atoms then half-way: the caller restores them).  ``pin`` = (i, j,
    gap): the pair of particles i and j is pushed to at least that gap, Å.  ``gaps0``: what
    :func:`_start_gaps` gives at the state of ``atoms`` (made when None)."""
    if gaps0 is None:
        gaps0 = _start_gaps(atoms, con, contact, floor)
    apply = predict(atoms, cell) if predict is not None else None
    con.set_cell(atoms, cell)
    slack = SLACK
    if apply is not None:
        apply(atoms)
        slack = PREDICTED_SLACK
    scene = con.scene(atoms)
    agg_n = np.ascontiguousarray(con.bodies.agg_n, dtype=np.int64)
    size_a = np.bincount(agg_n).astype(float)
    order = np.argsort(agg_n, kind="stable")
    start_a = np.concatenate([[0], np.cumsum(np.bincount(agg_n))]).astype(np.int64)
    shift_a = np.zeros((size_a.size, scene.dim))
    skin = 2.0 * contact
    pos = np.ascontiguousarray(scene.positions.copy())
    done = pairs = sweeps = 0
    while True:
        nl = NeighbourList(contact + floor, skin, contact, con.tolerance)
        nl.update(pos, scene.cell, scene.pbc, scene.tags)
        target_p = _targets(nl, gaps0, floor, slack)
        if pin is not None:
            i, j, gap = pin
            mask = ((nl.i_p == i) & (nl.j_p == j)) | ((nl.i_p == j) & (nl.j_p == i))
            target_p[mask] = np.maximum(target_p[mask], gap)
        off_pc = np.ascontiguousarray(nl.S_p @ scene.cell)
        status, n_sw, n_push, gmin = _separate(
            pos, nl.i_p.astype(np.int64), nl.j_p.astype(np.int64), off_pc, agg_n, order,
            start_a, size_a, target_p, contact, max_sweeps - done, 0.5 * skin, shift_a)
        done += n_sw
        pairs += n_push
        sweeps += n_sw
        if status == 0:
            break
        if status == 2:
            raise RuntimeError("deform: two particles of one aggregate meet across the "
                               "periodic boundary: the cell is too small for it")
        if status == 3 or done >= max_sweeps:
            raise JammedError(f"deform: pairs still too close after {max_sweeps} separation "
                              f"sweeps: {_worst_pair(pos, nl, off_pc, target_p, contact, agg_n)}")
        # status 1: moved beyond half the skin — rebuild the list and go on
    out.pairs += pairs
    out.sweeps += sweeps
    out.max_shift = max(out.max_shift,
                        float(np.sqrt((shift_a**2).sum(axis=1)).max(initial=0.0)))
    out.min_gap = float(gmin)
    if pairs:
        atoms.positions[:, :scene.dim] = pos  # rigid translations: the constraint re-fits


@jit
def _separate(pos, i_p, j_p, off_pc, agg_n, order, start_a, size_a, target_p, contact,
              max_sweeps, max_move, shift_a):
    """Gauss–Seidel sweeps over the pairs: a pair closer than its target gap pushes its two
    aggregates apart along the pair's line (in inverse proportion to their sizes).  Returns
    (status, sweeps, pushes, smallest gap); status 0 done, 1 moved more than ``max_move``
    (rebuild the list), 2 a pair inside one aggregate, 3 ``max_sweeps`` reached.  ``pos``
    (N, d, Å) is moved in place; the sweeps work on a copy in aggregate order (``order``,
    ``start_a``), each aggregate's particles contiguous, with the same arithmetic."""
    n_at = pos.shape[0]
    d = pos.shape[1]
    ps = np.empty((n_at, d))
    rank = np.empty(n_at, dtype=np.int64)
    for m in range(n_at):
        rank[order[m]] = m
        for k in range(d):
            ps[m, k] = pos[order[m], k]
    npair = i_p.shape[0]
    ri_p = np.empty(npair, dtype=np.int64)
    rj_p = np.empty(npair, dtype=np.int64)
    for p in range(npair):
        ri_p[p] = rank[i_p[p]]
        rj_p[p] = rank[j_p[p]]
    out = _sweeps(ps, ri_p, rj_p, off_pc, i_p, j_p, agg_n, start_a, size_a, target_p,
                  contact, max_sweeps, max_move, shift_a)
    for m in range(n_at):
        for k in range(d):
            pos[order[m], k] = ps[m, k]
    return out


@jit
def _gap(ps, i, j, off_pc, p, contact, dv):
    """Surface gap (Å) of pair ``p`` (rows ``i``, ``j`` of ``ps``); its vector j − i in
    ``dv``.  Returns (gap, centre distance)."""
    r2 = 0.0
    for k in range(ps.shape[1]):
        dv[k] = ps[j, k] + off_pc[p, k] - ps[i, k]
        r2 += dv[k] * dv[k]
    r = np.sqrt(r2)
    return r - contact, r


@jit
def _sweeps(ps, ri_p, rj_p, off_pc, i_p, j_p, agg_n, start_a, size_a, target_p, contact,
            max_sweeps, max_move, shift_a):
    """The sweeps of :func:`_separate` on positions ``ps`` in aggregate order (``ri_p``,
    ``rj_p`` the pairs' rows there; ``i_p``, ``j_p`` their particles).

    A pair more than ``near`` = contact / 2 above its target gap when the pairs were last
    classified is passed over while no aggregate has moved by more than near / 4 since: its
    gap is then still above target + near / 2, a pair the plain sweeps pass as well; the
    first push beyond that has every later pair of the sweep computed and the pairs
    classified again at the next sweep.  The smallest gap of the last sweep (status 0) is the
    near pairs' when it is below near / 2 (every passed-over gap is above), else every
    pair's; with another status it is of the pairs computed."""
    npair = ri_p.shape[0]
    d = ps.shape[1]
    naggregates = shift_a.shape[0]
    dv = np.empty(d)
    shift0_a = shift_a.copy()
    near = 0.5 * contact
    far_p = np.zeros(npair, dtype=np.bool_)
    class_a = shift_a.copy()  # the shifts when the pairs were classified, Å
    budget2 = (0.25 * near) ** 2
    stale = True
    pushes = 0
    for sweep in range(max_sweeps + 1):
        if stale:
            for p in range(npair):
                gap, r = _gap(ps, ri_p[p], rj_p[p], off_pc, p, contact, dv)
                far_p[p] = gap - target_p[p] > near
            for a in range(naggregates):
                for k in range(d):
                    class_a[a, k] = shift_a[a, k]
            stale = False
        every = False  # this sweep computes every pair from here on
        bad = 0
        gmin = np.inf
        for p in range(npair):
            if far_p[p] and not every:
                continue
            gap, r = _gap(ps, ri_p[p], rj_p[p], off_pc, p, contact, dv)
            if gap >= target_p[p] - 1e-9:
                if gap < gmin:
                    gmin = gap
                continue
            if sweep == max_sweeps:
                return 3, sweep, pushes, gmin
            ai = agg_n[i_p[p]]
            aj = agg_n[j_p[p]]
            if ai == aj:
                return 2, sweep, pushes, gmin
            delta = (target_p[p] - gap) * (1 + 1e-6) + 1e-9
            wi = size_a[aj] / (size_a[ai] + size_a[aj])
            for k in range(d):
                n = dv[k] / r
                si = -wi * delta * n
                sj = (1.0 - wi) * delta * n
                for m in range(start_a[ai], start_a[ai + 1]):
                    ps[m, k] += si
                for m in range(start_a[aj], start_a[aj + 1]):
                    ps[m, k] += sj
                shift_a[ai, k] += si
                shift_a[aj, k] += sj
            bad += 1
            pushes += 1
            mi = 0.0
            mj = 0.0
            for k in range(d):
                x = shift_a[ai, k] - class_a[ai, k]
                y = shift_a[aj, k] - class_a[aj, k]
                mi += x * x
                mj += y * y
            if not (mi <= budget2 and mj <= budget2):
                every = True
                stale = True
        if bad == 0:
            if not gmin < 0.5 * near:
                for p in range(npair):
                    gap, r = _gap(ps, ri_p[p], rj_p[p], off_pc, p, contact, dv)
                    if gap < gmin:
                        gmin = gap
            return 0, sweep, pushes, gmin
        moved = 0.0  # largest move of an aggregate since the list was built
        for a in range(naggregates):
            m2 = 0.0
            for k in range(d):
                x = shift_a[a, k] - shift0_a[a, k]
                m2 += x * x
            moved = max(moved, m2)
        if np.sqrt(moved) > max_move:
            return 1, sweep + 1, pushes, gmin
    return 3, max_sweeps, pushes, gmin


def _worst_pair(pos, nl, off_pc, target_p, contact, agg_n):
    """Which listed pairs are below their target gap, and the one farthest below (its
    particles, aggregates, gap and target, Å), for the error of a jammed increment."""
    d = pos[nl.j_p] + off_pc - pos[nl.i_p]
    short = target_p - (np.sqrt(np.einsum("pc,pc->p", d, d)) - contact)
    bad = np.flatnonzero(short > 1e-9)
    if not bad.size:
        return "none below its target now"
    p = bad[np.argmax(short[bad])]
    i, j = int(nl.i_p[p]), int(nl.j_p[p])
    return (f"{bad.size} pair(s) below their target gap; the farthest, particles {i} and {j} "
            f"(aggregates {int(agg_n[i])} and {int(agg_n[j])}), at a gap of "
            f"{target_p[p] - short[p]:.3f} Å against {target_p[p]:.3f} Å")


def _pair_rows(nl):
    """(P, 2 + d) int64 rows (i, j, S) of a neighbour list's pairs; S is relative to the
    positions, so a pair keeps its row when the cell changes with the atoms' images kept."""
    return np.column_stack([nl.i_p.astype(np.int64), nl.j_p.astype(np.int64),
                            np.asarray(nl.S_p, dtype=np.int64)])


def _pair_gaps(scene, nl, contact):
    """(pair rows, their surface gaps, Å) of a neighbour list."""
    D = scene.positions[nl.j_p] - scene.positions[nl.i_p] + nl.S_p @ scene.cell
    return _pair_rows(nl), np.sqrt(np.einsum("pc,pc->p", D, D)) - contact


def _targets(nl, gaps0, floor, slack=SLACK):
    """Target gap of every listed pair: ``slack`` × min(gap before the move, floor)."""
    rows0, g0 = gaps0
    out = np.full(nl.npairs, float(floor))
    if rows0.shape[0] and nl.npairs:
        rows = _pair_rows(nl)
        keys0, keys = _row_keys(rows0, rows)
        if keys is None:  # (a key range beyond int64: exact matching of the rows by a sort)
            _, ids = np.unique(np.vstack([rows0, rows]), axis=0, return_inverse=True)
            ids = ids.reshape(-1)
            gap_of = np.full(ids.max() + 1, np.inf)
            gap_of[ids[:rows0.shape[0]]] = g0
            out = np.minimum(out, gap_of[ids[rows0.shape[0]:]])
        else:
            order = np.argsort(keys0, kind="stable")
            sorted0 = keys0[order]
            at = np.minimum(np.searchsorted(sorted0, keys), sorted0.size - 1)
            hit = sorted0[at] == keys
            matched = np.full(keys.size, np.inf)
            matched[hit] = g0[order[at[hit]]]
            out = np.minimum(out, matched)
    return slack * out


def _row_keys(rows0, rows):
    """One int64 per pair row (i, j, S) of both lists, equal exactly when the rows are equal;
    (rows0's keys, None) when the rows' range does not fit."""
    lo = np.minimum(rows0.min(axis=0), rows.min(axis=0))
    span = np.maximum(rows0.max(axis=0), rows.max(axis=0)) - lo + 1
    if float(np.prod(span.astype(float))) >= 2.0**62:
        return None, None
    keys = []
    for r in (rows0, rows):
        k = r[:, 0] - lo[0]
        for c in range(1, r.shape[1]):
            k = k * span[c] + (r[:, c] - lo[c])
        keys.append(k)
    return keys[0], keys[1]
