"""ASE Calculator for carbon-black/elastomer composites: a sum of terms.

The terms are the van der Waals (Everaers) energy between particles of different aggregates
(:class:`~ase_vdwcomposite.calculators.vdw.VdWTerm`) and, once a bond state is set
(:meth:`CompositeCalculator.set_bonds`), the viscoelastic bonds
(:class:`~ase_vdwcomposite.calculators.bonds.BondTerm`).  Each term computes only what is asked,
and an absent term costs nothing.
"""
import copy
import difflib
import functools

import numpy as np
from ase.calculators.calculator import Calculator, all_changes
from ase.cell import Cell

from .. import units
from ..errors import plain
from ..geometry import CONTACT_TOLERANCE, Scene, equal_arrays
from ..potentials.cutoff import DEFAULT_MODE, Cutoff, auto_cutoff
from ..potentials.everaers import Everaers
from .bonds import BondState, BondTerm
from .vdw import VdWTerm


#: Default far-field force tolerance of ``cutoff="auto"``, eV/Å per particle: a hundredth of
#: the verified minimum's default gtol (1e-5 eV/Å), the tightest minimisation a strain run
#: makes.  The model ladder (docs/model.md §4) finds the starts' minima moved at cutoffs whose
#: far-field error reaches that gtol.
FAR_FIELD_TOL = 1e-7
#: Significant digits of the particle density the ``"auto"`` cutoff is resolved from.
_DENSITY_DIGITS = 9


class CompositeCalculator(Calculator):
    """Energy, forces, stress and Hessian of a filler network.

    Aggregates are read from ``atoms.get_tags()`` (one tag per rigid aggregate; pairs inside one
    copy of an aggregate do not interact).  A scene with pbc[2] False and every z = 0 is computed
    in 2D (see :mod:`ase_vdwcomposite.geometry`).

    Parameters
    ----------
    radius : float or None
        Particle radius R, Å.  Default None: ``atoms.info['radius']`` (what the builders
        write), else 500 Å, the paper's 50 nm.  A value that disagrees with
        ``atoms.info['radius']`` is refused (ValueError), so the structure and the energy
        cannot use two radii.
    hamaker : float
        Hamaker constant A, eV (default 1e-19 J = 0.62415 eV).
    sigma : float
        Lennard-Jones length σ of the Everaers potential, Å (default 3.4 Å, carbon).
    cutoff : float or "auto"
        Centre-distance cutoff r_c, Å, or ``"auto"`` (default): for each scene the smallest
        cutoff (a whole nm) whose far-field force bound at the scene's particle density is
        at most ``far_field_tol``
        (:func:`~ase_vdwcomposite.potentials.cutoff.auto_cutoff`; :meth:`cutoff_for` tells
        which).  The paper's is 8000 Å (800 nm) with ``cutoff_mode="truncate"``.
    far_field_tol : float
        The force error the ``"auto"`` cutoff may leave on one particle, eV/Å (default
        :data:`FAR_FIELD_TOL`; chosen by the strain study's model ladder, docs/model.md).
    cutoff_mode : {"smooth", "shift", "truncate"}
        Truncation at r_c (default ``"smooth"``: energy, force and Hessian continuous;
        ``"truncate"`` is LAMMPS's and the paper's plain cutoff).  See
        :mod:`ase_vdwcomposite.potentials.cutoff`.
    switch_width : float or None
        Width of the ``"smooth"`` switch, Å (default None = 0.1·cutoff).
    skin : float or None
        Verlet skin of the neighbour list, Å (default None = 0.05·cutoff).
    contact_tolerance : float
        Relative tolerance on the contact distance 2R that joins particles of one aggregate
        (default 1e-4).  Affine cell deformations (``set_cell(scale_atoms=True)``, ASE's
        numerical stress, cell filters) stretch aggregates; beyond this strain their contacts
        break and :class:`~ase_vdwcomposite.errors.AggregateError` is raised — move aggregates
        rigidly with the cell instead.
    bonds : BondState, optional
        Viscoelastic bonds (not a parameter: a state, see :meth:`set_bonds`).

    Properties: ``energy`` and ``free_energy`` (eV), ``forces`` (eV/Å), ``stress`` (eV/Å³, Voigt
    xx yy zz yz xz xy, (1/V) ∂E/∂ε, tension positive; for 2D V = area × |a₃| and the z components
    are 0), ``hessian`` (``get_property('hessian')``: scipy BSR (3N, 3N), eV/Å², atom order; zero
    z rows and columns in 2D).  Per-term energies: :meth:`get_energy_terms` (``"vdw"``, and
``"bonds"`` — the bonds' incremental potential — when bonds are set); the bonds' elastic
energy, strains and stresses: :meth:`get_bond_results`.

    Raises :class:`~ase_vdwcomposite.errors.OverlapError` when particles of different aggregates
    overlap, naming the two atoms and their gap.
    """

    implemented_properties = ["energy", "free_energy", "forces", "stress", "hessian"]
    default_parameters = dict(
        radius=None,
        hamaker=units.PAPER_HAMAKER,
        sigma=units.PAPER_SIGMA,
        cutoff="auto",
        far_field_tol=FAR_FIELD_TOL,
        cutoff_mode=DEFAULT_MODE,
        switch_width=None,
        skin=None,
        contact_tolerance=CONTACT_TOLERANCE,
    )

    def __init__(self, bonds=None, **kwargs):
        self._terms = None  # the terms, built on first use (terms_for, terms)
        self._terms_key = None  # (radius, cutoff) the terms were built with, Å
        self._used = None  # the parameters the terms are (or will be) built from
        self._bonds = self._checked_bonds(bonds)
        self._bond_term = None
        super().__init__(**kwargs)  # (ASE's __init__ calls set, which checks the parameters)
        if self._used is None:
            self._term_parts(self.parameters)
            self._used = dict(self.parameters)

    def set(self, **kwargs):
        unknown = [k for k in kwargs if k not in self.default_parameters]
        if unknown:
            k = unknown[0]
            close = difflib.get_close_matches(k, self.default_parameters, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise TypeError(f"CompositeCalculator got an unknown parameter {k!r}{hint} "
                            f"Known parameters: {', '.join(self.default_parameters)}")
        candidate = dict(self.parameters or self.get_default_parameters()) | kwargs
        self._term_parts(candidate)  # validates before anything is stored
        changed = super().set(**kwargs)
        if changed or self._used is None:
            self._terms, self._terms_key = None, None
            self._used = dict(self.parameters)
            self.reset()
        return changed

    def _make_terms(self, p, radius=None, cutoff=None):
        """The terms of the energy for parameters ``p`` (validated here, before
        use), the particle radius ``radius`` (default ``p['radius']``, else 500 Å), Å, and the
        resolved ``cutoff`` (Å; default ``p['cutoff']``, and for ``"auto"`` a placeholder of
        the paper's 800 nm until a scene resolves it).

        Every term has ``name`` and ``compute(scene, forces, virial, hessian)`` returning a dict
        with ``energy`` and what was asked.  The viscoelastic bond term joins this list when a
        bond state with bonds is set; a term that is absent costs nothing.
        """
        pot, cut, skin = self._term_parts(p, radius, cutoff)
        return [VdWTerm(pot, cut, skin, p["contact_tolerance"])] + self._bond_terms()

    def _term_parts(self, p, radius=None, cutoff=None):
        """(potential, cutoff, skin Å) of the van der Waals term for ``p``, ``radius`` and
        ``cutoff`` as :meth:`_make_terms` takes them, after checking the parameters (what
        ``set`` refuses)."""
        if not (np.isfinite(p["contact_tolerance"]) and p["contact_tolerance"] >= 0):
            raise ValueError("contact_tolerance must be a non-negative number, got "
                             f"{plain(p['contact_tolerance'])}")
        if p["skin"] is not None and not (np.isfinite(p["skin"]) and p["skin"] >= 0):
            raise ValueError(f"skin must be a non-negative distance in Å, got {plain(p['skin'])}")
        if radius is None:
            radius = units.PAPER_RADIUS if p["radius"] is None else p["radius"]
        pot = Everaers(radius, p["sigma"], p["hamaker"])
        if isinstance(p["cutoff"], str):
            if p["cutoff"] != "auto":
                raise ValueError(f"cutoff must be a distance in Å or 'auto', got "
                                 f"{p['cutoff']!r}")
            if not (np.isfinite(p["far_field_tol"]) and p["far_field_tol"] > 0):
                raise ValueError("far_field_tol must be a positive force in eV/Å, got "
                                 f"{plain(p['far_field_tol'])}")
        if cutoff is None:
            cutoff = units.PAPER_CUTOFF if p["cutoff"] == "auto" else p["cutoff"]
        cut = Cutoff(cutoff, p["cutoff_mode"], p["switch_width"])
        if cut.cutoff <= pot.contact:
            raise ValueError(f"cutoff {plain(cut.cutoff)} Å must exceed the contact distance 2R = "
                             f"{plain(pot.contact)} Å")
        skin = 0.05 * cut.cutoff if p["skin"] is None else p["skin"]
        return pot, cut, skin

    def radius_for(self, atoms):
        """The particle radius the energy of ``atoms`` uses, Å: the ``radius`` parameter, else
        ``atoms.info['radius']``, else 500 Å.  Raises ValueError when the parameter and
        ``info['radius']`` disagree."""
        p = self.parameters["radius"]
        info = None if atoms is None else atoms.info.get("radius")
        if p is None:
            return units.PAPER_RADIUS if info is None else float(info)
        if info is not None and float(info) != float(p):
            raise ValueError(f"CompositeCalculator(radius={float(p)!r} Å) disagrees with "
                             f"atoms.info['radius'] = {float(info)!r} Å: leave radius out (it "
                             "then follows info) or make the two equal")
        return float(p)

    def cutoff_for(self, atoms, scene=None):
        """The cutoff the energy of ``atoms`` uses, Å: the ``cutoff`` parameter, or for
        ``"auto"`` :meth:`cutoff_at` the scene's particle density and dimension (``scene``:
        the atoms' :class:`~ase_vdwcomposite.geometry.Scene`, when the caller has it).  Raises
        ValueError for ``"auto"`` on a scene without a cell (no density)."""
        if self.parameters["cutoff"] != "auto":
            return float(self.parameters["cutoff"])
        scene = Scene.from_atoms(atoms) if scene is None else scene
        size = abs(float(np.linalg.det(scene.cell)))
        if not size > 0:
            raise ValueError("cutoff='auto' resolves the cutoff from the particle density, "
                             "and a scene without a cell has none: give the cutoff in Å")
        return self.cutoff_at(scene.natoms / size, scene.dim, self.radius_for(atoms))

    def cutoff_at(self, density, dim, radius=None):
        """The cutoff, Å, at particle number ``density`` (Å⁻² in 2D, Å⁻³ in 3D) in ``dim``
        dimensions for particles of ``radius`` (Å, default the ``radius`` parameter, else
        500 Å): the ``cutoff`` parameter, or for ``"auto"`` the smallest whole nm whose
        far-field force bound is at most ``far_field_tol``
        (:func:`~ase_vdwcomposite.potentials.cutoff.auto_cutoff`; the density is rounded to
        9 significant digits, so that a scene deformed at constant area or volume keeps its
        cutoff through rounding)."""
        p = self.parameters
        if p["cutoff"] != "auto":
            return float(p["cutoff"])
        if radius is None:
            radius = units.PAPER_RADIUS if p["radius"] is None else float(p["radius"])
        density = float(f"{float(density):.{_DENSITY_DIGITS}g}")
        return _auto_cutoff(float(radius), float(p["sigma"]), float(p["hamaker"]), density,
                            int(dim), float(p["far_field_tol"]), p["cutoff_mode"])

    def terms_for(self, atoms, scene=None):
        """The terms of the energy of ``atoms`` (for its :meth:`radius_for` and
        :meth:`cutoff_for`; ``scene`` as there)."""
        self._sync_parameters()
        key = (self.radius_for(atoms), self.cutoff_for(atoms, scene))
        if self._terms is None or key != self._terms_key:
            self._terms, self._terms_key = self._make_terms(self.parameters, *key), key
        return list(self._terms)

    def _bond_terms(self):
        """[BondTerm] of the current bond state, or [] without bonds (no cost at all)."""
        if self._bonds is None or not self._bonds.nbonds:
            return []
        if self._bond_term is None or self._bond_term.state is not self._bonds:
            self._bond_term = BondTerm(self._bonds)
        return [self._bond_term]

    @property
    def terms(self):
        """The terms of the energy (each with ``name`` and ``compute(scene, forces, virial,
        hessian)``) for the current parameters (also after ``parameters`` was edited in place)
        and the radius of the atoms last calculated (:meth:`terms_for` for other atoms)."""
        if self.atoms is not None:
            return self.terms_for(self.atoms)
        self._sync_parameters()
        if self._terms is None:
            self._terms = self._make_terms(self.parameters)
        return list(self._terms)

    # --- viscoelastic bonds ----------------------------------------------------------------------
    @staticmethod
    def _checked_bonds(bonds):
        if bonds is not None and not isinstance(bonds, BondState):
            raise TypeError(f"bonds must be a BondState or None, got {type(bonds).__name__}")
        return bonds

    @property
    def bonds(self):
        """The :class:`~ase_vdwcomposite.calculators.bonds.BondState` evaluated (or None)."""
        return self._bonds

    def set_bonds(self, state):
        """Evaluate the bonds of ``state`` (a BondState, or None for none) from now on; the
        cached results are dropped.  The calculator never advances the state."""
        state = self._checked_bonds(state)
        if state is self._bonds:
            return
        self._bonds = state
        if self._terms is not None:
            self._terms = [t for t in self._terms if t.name != BondTerm.name] + \
                self._bond_terms()
        self.reset()

    _ARRAYS = ("positions", "numbers", "initial_charges", "initial_magmoms", "tags")

    def check_state(self, atoms, tol=1e-15):
        """What changed since the last calculation: ASE's checks (positions, numbers, cell, pbc,
        initial charges and magnetic moments) by exact comparison, plus tags and parameters.
        (ASE's own ``compare_atoms`` costs more than a 500-particle energy+forces.)"""
        if self.atoms is None:
            changes = list(all_changes)
        else:
            old, new = self.atoms, atoms
            changes = [k for k in self._ARRAYS
                       if not equal_arrays(old.arrays.get(k), new.arrays.get(k))]
            if not equal_arrays(old.cell.array, new.cell.array):
                changes.append("cell")
            if not equal_arrays(old.pbc, new.pbc):
                changes.append("pbc")
        if self._sync_parameters():
            changes.append("parameters")
        if self._terms_key is not None:  # info['radius'] is not an array; nor is the density
            radius, cutoff = self._terms_key
            if self.radius_for(atoms) != radius:
                changes.append("radius")
            if self.parameters["cutoff"] == "auto" and "cell" in changes and \
                    self.cutoff_for(atoms) != cutoff:
                changes.append("cutoff")
        return changes

    def get_property(self, name, atoms=None, allow_calculation=True):
        if self._sync_parameters():  # ASE skips check_state when atoms is None
            self.results = {}
        return super().get_property(name, atoms, allow_calculation)

    def _sync_parameters(self):
        """Check ``parameters`` edited in place (not through ``set``) and drop the terms built
        from the old ones (they are built again on first use); whether they were edited."""
        if self._used == dict(self.parameters):
            return False
        self._term_parts(self.parameters)
        self._terms, self._terms_key = None, None
        self._used = dict(self.parameters)
        return True

    def calculate(self, atoms=None, properties=("energy",), system_changes=all_changes):
        if atoms is not None:
            self.atoms = _state_copy(atoms)
        scene = Scene.from_atoms(self.atoms)
        want_f = "forces" in properties
        want_s = "stress" in properties
        want_h = "hessian" in properties
        volume = scene.checked_volume() if want_s else None
        energy = 0.0
        forces = np.zeros_like(scene.positions) if want_f else None
        virial = np.zeros((scene.dim, scene.dim)) if want_s else None
        hessian = None
        by_term = {}
        for term in self.terms_for(self.atoms, scene):
            out = term.compute(scene, forces=want_f, virial=want_s, hessian=want_h)
            by_term[term.name] = out["energy"]
            if term.name == "bonds":
                self.results["bond_elastic_energy"] = out["elastic"]
                self.results["bond_strain"] = out["strain_b"]
                self.results["bond_stress"] = out["stress_b"]
            energy += out["energy"]
            if want_f:
                forces += out["forces"]
            if want_s:
                virial += out["virial"]
            if want_h:
                hessian = out["hessian"] if hessian is None else hessian + out["hessian"]
        self.results["energy"] = energy
        self.results["free_energy"] = energy
        self.results["energy_terms"] = by_term
        if want_f:
            self.results["forces"] = scene.embed(forces)
        if want_s:
            s = np.zeros((3, 3))
            s[:scene.dim, :scene.dim] = virial / volume
            self.results["stress"] = s.flat[[0, 4, 8, 5, 2, 1]]
        if want_h:
            self.results["hessian"] = hessian

    def get_energy_terms(self, atoms=None):
        """Energy of each term, eV, as a dict (e.g. ``{"vdw": -12.3, "bonds": 0.4}``)."""
        self.get_potential_energy(atoms)
        return dict(self.results["energy_terms"])

    def get_bond_results(self, atoms=None):
        """The bonds at the current configuration: ``elastic_energy`` (the paper's
        Σ ½ σ ε r₀ a_b, eV), ``strain`` (B,), ``stress`` (B,) eV/Å³ (the stress at the end of
        the open step) and ``stress_sum`` Σ|σ_b| (eV/Å³, the paper's total viscoelastic
        stress).  Empty arrays and zeros without bonds."""
        self.get_potential_energy(atoms)
        if "bond_stress" not in self.results:
            return dict(elastic_energy=0.0, strain=np.zeros(0), stress=np.zeros(0),
                        stress_sum=0.0)
        sig = self.results["bond_stress"]
        return dict(elastic_energy=float(self.results["bond_elastic_energy"]),
                    strain=self.results["bond_strain"].copy(), stress=sig.copy(),
                    stress_sum=float(np.abs(sig).sum()))


@functools.lru_cache(maxsize=64)
def _auto_cutoff(radius, sigma, hamaker, density, dim, tol, mode):
    """:func:`~ase_vdwcomposite.potentials.cutoff.auto_cutoff` for the Everaers potential of
    these parameters (a pure function: cached, since a strain run asks once per step)."""
    return auto_cutoff(Everaers(radius, sigma, hamaker), density, dim, tol, mode)


def _state_copy(atoms):
    """A copy of ``atoms`` for :meth:`CompositeCalculator.check_state` and the energy: arrays,
    cell, pbc and info, without constraints.  ASE's ``Calculator.calculate`` stores
    ``atoms.copy()``, which builds a new ``Atoms`` and deep-copies the constraints on every
    calculation (a fifth of the force kernel's time on 5 000 particles at a short cutoff); this
    calculator writes no files, so it needs nothing else from that method."""
    new = atoms.__class__.__new__(atoms.__class__)
    for k, v in atoms.__dict__.items():  # the cell, pbc and cell displacement are copied
        new.__dict__[k] = v.copy() if isinstance(v, (np.ndarray, Cell)) else v
    new.arrays = {k: v.copy() for k, v in atoms.arrays.items()}
    new.info = copy.deepcopy(atoms.info)
    new.constraints = []
    new.calc = None
    return new
