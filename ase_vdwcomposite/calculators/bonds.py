"""The viscoelastic bond term: Prony-series bonds between particles of different aggregates.

The elastomer is a set of one-dimensional linear viscoelastic bonds (the paper's adaptation of
bond-based peridynamics).  Bond b joins atom ``i_b`` and the periodic image ``S_b`` of atom
``j_b`` (ASE's convention: D = r_j − r_i + S @ cell); its engineering strain is
ε = (|D| − r₀)/r₀ with r₀ the distance when the bond was created.

**State is explicit.**  Everything that changes along a strain run lives in a
:class:`BondState` value: the bonds (i, j, S, r₀), the material (Prony series, cross-section
a_b), the history at the end of the last completed step (strain ε_n, internal variables h_k,
time t_n) and the length Δt of the step now being solved.  :class:`BondTerm` (and so
``CompositeCalculator.calculate``) only reads it; :func:`advance` closes the step and returns a
new state.  A strain step is therefore::

    state = state.with_step(dt)          # open the step [t_n, t_n + Δt]
    ... deform the cell, calc.set_bonds(state), minimise ...
    state = advance(state, atoms)        # close it at the minimised configuration

**Energy.**  During a step the history is frozen and a bond's energy is
E_b = a_b r₀ W(ε) with W the incremental potential of :mod:`~ase_vdwcomposite.potentials.prony`,
so dE_b/dr = a_b σ — the force is the stress the exact update gives times the cross-section,
forces are exactly −∇E and the Hessian is consistent.  The paper's elastic strain energy
U = ½ σ ε r₀ a_b is reported beside it (``"elastic"``), not minimised.

**Wrapping.**  S_b refers to the positions the state was made at, whose fractional coordinates
``frac_n`` the state keeps; atoms that were wrapped since (moved by a lattice vector) are
re-imaged, so a bond stays the same bond.  (Atoms moving more than half a cell between two
states would be taken as wrapped — far beyond any strain step.)
"""
import copy
from dataclasses import dataclass, field, replace

import numpy as np

from .._jit import jit
from ..errors import plain
from ..geometry import CONTACT_TOLERANCE, Scene, particle_radius
from ..neighbours import NeighbourList
from ..potentials.prony import Prony, incremental
from .hessian import HessianPattern

#: Default bond horizon: centre distance 3000 Å = 6R for the paper's R = 500 Å (surface gap
#: ≤ 4R).  That is about two mean particle spacings at the paper's densities (1/√n = 1620 Å at
#: 30 %, 1900 Å at 22 %), so particles are bonded in all directions, while bonds stay local —
#: far below half the 32 000–41 500 Å cells and inside the 8000 Å vdW cutoff.
DEFAULT_HORIZON = 3000.0

#: Default bond cross-section a_b, Å²: the largest Everaers attraction of the paper's particles
#: (3.264 eV/Å at a surface gap of 2.43 Å; R = 500 Å, σ = 3.4 Å, A = 1e-19 J) divided by the
#: paper's long-term modulus G∞ = 1 MPa, so that a relaxed bond at unit strain pulls with the
#: largest van der Waals force.  At the paper's 50 % strain relaxed bonds along x carry half of
#: it, and the instant response to one 2.5 % ramp step of 1 s (b₁ = 6.3 MPa) 0.16 of it:
#: viscoelastic forces comparable to the largest vdW attraction (docs/model.md §9).  5.23e5 Å² is
#: (72.3 nm)², 0.67 of the particle's cross-section πR².
DEFAULT_BOND_AREA = 5.23e5


@dataclass(frozen=True, eq=False)
class BondState:
    """Bonds, material and history of the viscoelastic matrix (an immutable value).

    Attributes (B bonds, K Prony terms, N atoms, d = 2 or 3)
    ----------
    i_b, j_b : ndarray (B,) int64
        Atoms of each bond.
    S_b : ndarray (B, d) int64
        Periodic image of j_b, for the positions whose fractional coordinates are ``frac_n``.
    r0_b : ndarray (B,)
        Rest lengths r₀, Å.
    eps_b : ndarray (B,)
        Strains ε_n at ``time`` (the end of the last completed step).
    h_bk : ndarray (B, K)
        Internal variables h_k at ``time``, eV/Å³ (σ = G∞ ε + Σ_k h_k).
    frac_n : ndarray (N, d)
        Fractional coordinates of the atoms when S_b was taken (to recognise wrapped atoms).
    time : float
        Time t_n of the history, s.
    dt : float
        Length Δt of the open step, s (the calculator evaluates the step [t_n, t_n + Δt]).
    prony : Prony
        Relaxation modulus of the bonds (eV/Å³, s).
    area : float
        Cross-section a_b, Å²: bond force = a_b × stress.
    horizon : float
        Horizon the bonds were created with, Å (for the record).
    """

    i_b: np.ndarray
    j_b: np.ndarray
    S_b: np.ndarray
    r0_b: np.ndarray
    eps_b: np.ndarray
    h_bk: np.ndarray
    frac_n: np.ndarray
    time: float = 0.0
    dt: float = 0.0
    prony: Prony = field(default_factory=Prony.paper)
    area: float = DEFAULT_BOND_AREA
    horizon: float = DEFAULT_HORIZON

    def __post_init__(self):
        n = np.asarray(self.frac_n).shape[0]
        i_b = np.ascontiguousarray(self.i_b, dtype=np.int64).reshape(-1)
        j_b = np.ascontiguousarray(self.j_b, dtype=np.int64).reshape(-1)
        nb = i_b.size
        frac = np.ascontiguousarray(self.frac_n, dtype=float)
        if frac.ndim != 2 or frac.shape[1] not in (2, 3):
            raise ValueError(f"frac_n must have shape (N, 2) or (N, 3), got {frac.shape}")
        d = frac.shape[1]
        arrays = dict(i_b=i_b, j_b=j_b,
                      S_b=np.ascontiguousarray(self.S_b, dtype=np.int64).reshape(nb, d),
                      r0_b=np.ascontiguousarray(self.r0_b, dtype=float).reshape(nb),
                      eps_b=np.ascontiguousarray(self.eps_b, dtype=float).reshape(nb),
                      h_bk=np.ascontiguousarray(self.h_bk, dtype=float).reshape(
                          nb, self.prony.nterms),
                      frac_n=frac)
        if j_b.size != nb:
            raise ValueError(f"i_b has {nb} bonds, j_b {j_b.size}")
        if nb and (min(i_b.min(), j_b.min()) < 0 or max(i_b.max(), j_b.max()) >= n):
            raise ValueError(f"bond atom indices must lie in [0, {n}) (frac_n has {n} atoms)")
        bad = np.flatnonzero(~(arrays["r0_b"] > 0))
        if bad.size:
            raise ValueError(f"bond {bad[0]} has rest length {plain(arrays['r0_b'][bad[0]])}; rest "
                             "lengths must be positive (Å)")
        for name, value in arrays.items():
            value.flags.writeable = False
            object.__setattr__(self, name, value)
        for name in ("time", "dt", "area", "horizon"):
            object.__setattr__(self, name, float(getattr(self, name)))
        _check_dt(self.dt)
        if not (np.isfinite(self.area) and self.area > 0):
            raise ValueError(f"area must be a positive cross-section in Å², got {plain(self.area)}")

    # --- shape -----------------------------------------------------------------------------------
    @property
    def nbonds(self):
        return self.i_b.size

    @property
    def natoms(self):
        return self.frac_n.shape[0]

    @property
    def dim(self):
        return self.frac_n.shape[1]

    # --- steps -----------------------------------------------------------------------------------
    def with_step(self, dt):
        """The same history with the open step set to ``dt`` s (sharing the read-only arrays,
        checked when this state was made)."""
        new = copy.copy(self)
        object.__setattr__(new, "dt", _check_dt(float(dt)))
        return new

    def relaxed_history(self):
        """η_b = Σ_k a_k h_bk (eV/Å³) and b = Σ_k b_k (eV/Å³) of the open step."""
        a_k, b_k = self.prony.coefficients(self.dt)
        return self.h_bk @ a_k, float(b_k.sum())

    def step_stress(self, eps_b):
        """Stress σ_b (eV/Å³) at the end of the open step if the bonds have strains ``eps_b``."""
        eta_b, b = self.relaxed_history()
        return incremental(np.asarray(eps_b, float), self.eps_b, eta_b, self.prony.g_inf, b)[1]

    def stress(self):
        """Stress σ_b = G∞ ε_n + Σ_k h_k at ``time``, eV/Å³."""
        return self.prony.stress(self.eps_b, self.h_bk)

    def elastic_energy(self):
        """The paper's elastic strain energy Σ_b ½ σ_b ε_b r₀ a_b at ``time``, eV."""
        return float(0.5 * self.area * np.sum(self.stress() * self.eps_b * self.r0_b))

    # --- storage ---------------------------------------------------------------------------------
    def todict(self):
        """Plain dict of arrays and numbers (round-trips through ``atoms.info`` in a .traj)."""
        return dict(i_b=self.i_b.copy(), j_b=self.j_b.copy(), S_b=self.S_b.copy(),
                    r0_b=self.r0_b.copy(), eps_b=self.eps_b.copy(), h_bk=self.h_bk.copy(),
                    frac_n=self.frac_n.copy(), time=self.time, dt=self.dt,
                    prony=self.prony.todict(), area=self.area, horizon=self.horizon)

    @classmethod
    def fromdict(cls, d):
        d = dict(d)
        d["prony"] = Prony.fromdict(d["prony"])
        nk = d["prony"].nterms
        d["h_bk"] = np.asarray(d["h_bk"], dtype=float).reshape(-1, nk)
        d["S_b"] = np.asarray(d["S_b"]).reshape(-1, np.asarray(d["frac_n"]).shape[1])
        return cls(**d)

    def __repr__(self):
        return (f"BondState({self.nbonds} bonds, {self.natoms} atoms, {self.dim}D, t = "
                f"{self.time:g} s, open step dt = {self.dt:g} s, {self.prony}, "
                f"area = {self.area:g} Å²)")


def _check_dt(dt):
    """``dt`` (s), refused unless a finite time step >= 0."""
    if not (np.isfinite(dt) and dt >= 0):
        raise ValueError(f"dt must be a finite time step >= 0 in s, got {plain(dt)}")
    return dt


def _scene(atoms_or_scene):
    return atoms_or_scene if isinstance(atoms_or_scene, Scene) else Scene.from_atoms(
        atoms_or_scene)


def create_bonds(atoms, horizon=DEFAULT_HORIZON, prony=None, area=DEFAULT_BOND_AREA, *,
                 radius=None, time=0.0, dt=0.0, contact_tolerance=CONTACT_TOLERANCE):
    """Bonds between every pair of particles of different aggregates within ``horizon``.

    Parameters
    ----------
    atoms : ase.Atoms
        Tags are aggregate ids (pairs inside one copy of an aggregate are not bonded; a
        particle and a periodic image of its own aggregate are).  Usually the structure right
        after the van der Waals equilibration.
    horizon : float
        Largest centre distance of a bond, Å (default :data:`DEFAULT_HORIZON`, 3000 Å).
    prony : Prony, optional
        Relaxation modulus (default the paper's: G∞ = 1 MPa, G₁ = 10 MPa, τ₁ = 1 s).
    area : float
        Bond cross-section a_b, Å² (default :data:`DEFAULT_BOND_AREA`).
    radius : float, optional
        Particle radius R, Å, to recognise the contacts inside aggregates (default
        ``atoms.info['radius']``).
    time : float
        Time of the new (unstrained) history, s.
    dt : float
        Open step length, s (default 0).

    Returns
    -------
    BondState
        Rest lengths = the current distances, zero strain and internal variables.
    """
    horizon = float(horizon)
    if not (np.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon must be a positive distance in Å, got {plain(horizon)}")
    prony = Prony.paper() if prony is None else prony
    if not isinstance(prony, Prony):
        raise TypeError(f"prony must be a Prony series, got {type(prony).__name__}")
    radius = particle_radius(atoms, radius)
    scene = Scene.from_atoms(atoms)
    nl = NeighbourList(horizon, 0.0, 2.0 * float(radius), contact_tolerance)
    nl.update(scene.positions, scene.cell, scene.pbc, scene.tags)
    i_b = nl.i_p.astype(np.int64)
    j_b = nl.j_p.astype(np.int64)
    S_b = nl.S_p.astype(np.int64)
    r_b = _lengths(scene, i_b, j_b, S_b)
    keep = r_b < horizon
    i_b, j_b, S_b, r_b = i_b[keep], j_b[keep], S_b[keep], r_b[keep]
    return BondState(i_b, j_b, S_b, r_b, np.zeros(i_b.size), np.zeros((i_b.size, prony.nterms)),
                     _fractional(scene), time=time, dt=dt, prony=prony, area=area,
                     horizon=horizon)


def _fractional(scene, inverse=None):
    return scene.positions @ (np.linalg.inv(scene.cell) if inverse is None else inverse)


def bond_images(state, scene, inverse=None):
    """Image shifts (B, d) int64 of the bonds for the positions of ``scene`` (re-imaging atoms
    that were wrapped since the state was made) and the scene's fractional coordinates;
    ``inverse``: the inverse of the scene's cell, if known."""
    _check(state, scene)
    frac = _fractional(scene, inverse)
    if not state.nbonds:
        return state.S_b, frac
    m_n = np.rint(state.frac_n - frac).astype(np.int64)
    m_n[:, ~np.asarray(scene.pbc, bool)] = 0
    if not m_n.any():
        return state.S_b, frac
    return state.S_b + m_n[state.j_b] - m_n[state.i_b], frac


def bond_vectors(state, atoms):
    """Bond vectors D_b = r_j − r_i + S_b @ cell, (B, d) Å, of ``atoms`` (or a Scene)."""
    scene = _scene(atoms)
    S_b, _ = bond_images(state, scene)
    return scene.positions[state.j_b] - scene.positions[state.i_b] + S_b @ scene.cell


def bond_strains(state, atoms):
    """Engineering strains ε_b = (r − r₀)/r₀ of ``atoms`` (or a Scene), computed as the
    kernel computes them (so a new state has strains exactly 0)."""
    scene = _scene(atoms)
    S_b, _ = bond_images(state, scene)
    return _strains(scene, state, S_b)


def _readonly(a):
    """A read-only view: the kernels see the same array type for a BondState's arrays and
    fresh ones (numba compiles once per type, and read-only is a type)."""
    v = a.view()
    v.flags.writeable = False
    return v


def _lengths(scene, i_b, j_b, S_b):
    r_b = np.empty(i_b.size)
    _bond_lengths(np.ascontiguousarray(scene.positions, dtype=float), _readonly(i_b),
                  _readonly(j_b), np.ascontiguousarray(S_b @ scene.cell, dtype=float), r_b)
    return r_b


def _strains(scene, state, S_b):
    return (_lengths(scene, state.i_b, state.j_b, S_b) - state.r0_b) / state.r0_b


@jit(inline="always")
def _length(pos, i, j, shift_bc, q, x):
    """|r_j − r_i + shift_bc[q]| (Å), the separation left in ``x``: the one definition of a bond
    length, shared by every kernel so that a new bond has strain exactly 0."""
    r2 = 0.0
    for k in range(pos.shape[1]):
        x[k] = pos[j, k] + shift_bc[q, k] - pos[i, k]
        r2 += x[k] * x[k]
    return np.sqrt(r2)


@jit
def _bond_lengths(pos, i_b, j_b, shift_bc, out):
    x = np.empty(pos.shape[1])
    for q in range(i_b.shape[0]):
        out[q] = _length(pos, i_b[q], j_b[q], shift_bc, q, x)


def advance(state, atoms):
    """Close the open step at the configuration of ``atoms`` (or a Scene): a new state with
    strains ε_b of that configuration, internal variables updated exactly for a strain linear
    in time over the step (h_k ← a_k h_k + b_k (ε − ε_n)), time t + Δt, and S_b re-referenced
    to these positions.  Pure: ``state`` is not changed.  The open step length is kept."""
    scene = _scene(atoms)
    S_b, frac = bond_images(state, scene)
    eps_b = _strains(scene, state, S_b)
    h_bk = state.prony.update(state.h_bk, eps_b - state.eps_b, state.dt)
    return replace(state, S_b=S_b, eps_b=eps_b, h_bk=h_bk, frac_n=frac,
                   time=state.time + state.dt)


def _check(state, scene):
    if state.natoms != scene.natoms:
        raise ValueError(f"the bond state is for {state.natoms} atoms, the atoms have "
                         f"{scene.natoms}")
    if state.dim != scene.dim:
        raise ValueError(f"the bond state is {state.dim}D, the scene {scene.dim}D")


@jit
def bond_sum(pos, i_b, j_b, shift_bc, r0_b, eps_n_b, eta_b, g_inf, b, area, want_forces,
             want_virial, want_hessian, slot_ij, slot_ji, hdiag, hdata, eps_b, sig_b):
    """Sum over bonds of the incremental energy a_b r₀ W(ε).

    ``pos`` (N, d) Å; bond q joins i_b[q] and j_b[q] displaced by ``shift_bc[q]`` (Å);
    history ε_n (``eps_n_b``), η (``eta_b``, eV/Å³); ``g_inf``, ``b`` (eV/Å³), ``area`` (Å²).
    Writes each bond's strain and stress into ``eps_b``, ``sig_b``; with ``want_hessian`` adds
    the off-diagonal pair blocks into ``hdata`` at ``slot_ij``/``slot_ji`` and the diagonal ones
    into ``hdiag`` (N, 3, 3), as :mod:`~ase_vdwcomposite.calculators.pairsum` does.

    Returns (energy eV, elastic energy ½σε r₀ a_b eV, forces (N, d) eV/Å, virial (d, d) eV).
    """
    n, d = pos.shape
    nb = i_b.shape[0]
    energy = 0.0
    elastic = 0.0
    forces = np.zeros((n, d))
    virial = np.zeros((d, d))
    x = np.empty(d)
    for q in range(nb):
        i = i_b[q]
        j = j_b[q]
        r = _length(pos, i, j, shift_bc, q, x)
        r2 = r * r
        r0 = r0_b[q]
        eps = (r - r0) / r0
        w, s, kt = incremental(eps, eps_n_b[q], eta_b[q], g_inf, b)
        energy += area * r0 * w
        elastic += 0.5 * area * r0 * s * eps
        eps_b[q] = eps
        sig_b[q] = s
        gm = area * s / r  # (dE/dr) / r
        if want_forces:
            for k in range(d):
                f = gm * x[k]
                forces[i, k] += f
                forces[j, k] -= f
        if want_virial:
            for k in range(d):
                for c in range(d):
                    virial[k, c] += gm * x[k] * x[c]
        if want_hessian:
            # K = E'' n⊗n + (E'/r)(I − n⊗n), E'' = a_b W''/r₀
            a = (area * kt / r0 - gm) / r2
            si = slot_ij[q]
            sj = slot_ji[q]
            for k in range(d):
                for c in range(d):
                    kk = a * x[k] * x[c]
                    if k == c:
                        kk += gm
                    hdata[si, k, c] -= kk
                    hdata[sj, k, c] -= kk
                    hdiag[i, k, c] += kk
                    hdiag[j, k, c] += kk
    return energy, elastic, forces, virial


class BondTerm:
    """The viscoelastic bonds of a :class:`BondState` as a term of the calculator.

    ``compute(scene, forces, virial, hessian)`` returns ``energy`` (the incremental potential
    Σ a_b r₀ W(ε), eV), ``elastic`` (the paper's Σ ½ σ ε r₀ a_b, eV), ``strain_b`` and
    ``stress_b`` (eV/Å³) of every bond, and on request ``forces`` (N, d) eV/Å, ``virial``
    (d, d) eV and ``hessian`` (scipy BSR (3N, 3N), 3 × 3 blocks, eV/Å²).  The state is never
    modified.
    """

    name = "bonds"

    def __init__(self, state):
        if not isinstance(state, BondState):
            raise TypeError(f"bonds must be a BondState, got {type(state).__name__}")
        self.state = state
        self._eta_b, self._b = state.relaxed_history()
        self._pattern = None
        self._cell = None  # (cell bytes, its inverse, S_b, S_b @ cell) of the last compute

    @property
    def pattern(self):
        if self._pattern is None:
            self._pattern = HessianPattern.of(self.state.natoms, self.state.i_b,
                                              self.state.j_b)
        return self._pattern

    def _shifts(self, scene):
        """S_b @ cell (B, d), Å, at ``scene``; the cell's inverse and the product are kept for
        the next call with the same cell and images (a minimiser's many calls)."""
        key = np.asarray(scene.cell, dtype=float).tobytes()
        last = self._cell
        if last is None or last[0] != key:
            last = (key, np.linalg.inv(scene.cell), None, None)
        S_b, _ = bond_images(self.state, scene, last[1])
        if last[2] is not S_b:
            last = last[:2] + (S_b, np.ascontiguousarray(S_b @ scene.cell, dtype=float))
        self._cell = last
        return last[3]

    def compute(self, scene, forces=False, virial=False, hessian=False):
        """Energy, strains and stresses, and on request forces, virial and Hessian (scipy BSR;
        ``hessian="blocks"``: its arrays as a :class:`~.hessian.BlockHessian`)."""
        st = self.state
        shift_bc = self._shifts(scene)
        if hessian:
            pat = self.pattern
            hdata = np.zeros((pat.nblocks, 3, 3))
            hdiag = np.zeros((scene.natoms, 3, 3))
            slots = (pat.slot_ij, pat.slot_ji)
        else:
            hdata = np.zeros((0, 3, 3))
            hdiag = hdata
            slots = (np.zeros(0, np.int64), np.zeros(0, np.int64))
        eps_b = np.empty(st.nbonds)
        sig_b = np.empty(st.nbonds)
        energy, elastic, f, w = bond_sum(
            np.ascontiguousarray(scene.positions, dtype=float), st.i_b, st.j_b, shift_bc,
            st.r0_b, st.eps_b, self._eta_b, st.prony.g_inf, self._b, st.area, forces, virial,
            hessian, slots[0], slots[1], hdiag, hdata, eps_b, sig_b)
        out = {"energy": energy, "elastic": elastic, "strain_b": eps_b, "stress_b": sig_b}
        if forces:
            out["forces"] = f
        if virial:
            out["virial"] = w
        if hessian:
            hdata[self.pattern.slot_d] += hdiag
            blocks = isinstance(hessian, str) and hessian == "blocks"
            out["hessian"] = (self.pattern.blocks if blocks else self.pattern.matrix)(hdata)
        return out
