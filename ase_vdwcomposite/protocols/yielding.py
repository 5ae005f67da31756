"""Necks that yield: a minimisation after which no aggregate neck carries more than its strength.

A chain of rigid aggregates joined by double contacts (which lock their relative rotation) can
span the periodic cell; the lateral compression of a stretch then presses it together, and no
rigid-body motion can shorten it: the contacts are crushed (the wall of the Everaers potential
carries 1e4 eV/Å at a gap of 0.7 Å, 3e6 eV/Å at 0.38 Å).  Carbon-black aggregates break under
such loads.  :func:`settle` minimises, and while the most loaded neck
(:mod:`ase_vdwcomposite.rigid.necks`) carries more than the neck strength, splits its aggregate
there, opens the broken neck to a finite gap and minimises again (docs/model.md, "Necks that
yield").
"""
from dataclasses import dataclass

import numpy as np

from ..geometry import particle_radius
from ..rigid.constraint import RigidAggregates
from ..rigid.necks import neck_loads, split_at
from .deformation import SLACK, open_pair

#: Most necks that may yield in one minimisation before it is refused.
MAX_YIELDS = 50
#: Relative margin below the strength under which :func:`load_bound` settles that no neck
#: yields (far above the rounding of the loads' sums, ~N × 1e-16).
BOUND_MARGIN = 1e-6


@dataclass(frozen=True)
class Yield:
    """A neck that yielded: its particles, the load it carried (eV/Å) and the new tag of the
    particles on j's side."""
    i: int
    j: int
    load: float
    tag: int


class YieldError(RuntimeError):
    """More necks yielded in one minimisation than :data:`MAX_YIELDS`."""


def load_bound(atoms, forces):
    """An upper bound of the load of every neck of ``atoms`` under particle ``forces`` (N × 3,
    eV/Å), eV/Å: the largest Σ_n |f_n| over the particles of one aggregate (a neck carries
    the sum of the forces on one side of it; NaN forces give NaN)."""
    f = np.asarray(forces, dtype=float)
    _, agg_n = np.unique(atoms.get_tags(), return_inverse=True)
    size = np.sqrt(np.einsum("nc,nc->n", f, f))
    return float(np.bincount(agg_n.reshape(-1), weights=size).max(initial=0.0))


def yield_neck(atoms, strength, floor, forces=None):
    """Split the aggregate of the most loaded neck of ``atoms`` if it carries more than
    ``strength`` (eV/Å) and open the broken neck to ``SLACK × floor`` (Å; ``floor`` the gap of
    the van der Waals well).  ``forces``: the particle forces, eV/Å (default the calculator's,
    before the rigid projection).  Returns the :class:`Yield`, or None when every neck holds."""
    radius = particle_radius(atoms)
    if forces is None:
        forces = atoms.calc.get_forces(atoms)
    if load_bound(atoms, forces) <= strength * (1.0 - BOUND_MARGIN):
        return None  # (every neck holds: its load is at most the bound)
    loads = neck_loads(atoms, forces, radius)
    if not loads.load_k.size:
        return None
    k = int(np.argmax(loads.load_k))
    if not loads.load_k[k] > strength:
        return None
    i, j = int(loads.i_k[k]), int(loads.j_k[k])
    tag = split_at(atoms, i, j, radius)
    RigidAggregates.attach(atoms)
    open_pair(atoms, i, j, SLACK * floor, floor)
    return Yield(i, j, float(loads.load_k[k]), tag)


def settle(atoms, minimise, strength, floor, forces=None):
    """``minimise(atoms)`` until no neck carries more than ``strength`` (eV/Å, None: necks
    never yield): after each minimisation that reached a verified minimum the most loaded neck
    beyond it yields (:func:`yield_neck`).  ``forces(atoms)``: the particle forces, eV/Å
    (default the calculator's).  Returns (the minimisations' results, the :class:`Yield` of
    every neck that yielded)."""
    results, yields = [minimise(atoms)], []
    # (loads balance only at an equilibrium: a minimisation that found none yields nothing)
    while strength is not None and results[-1].converged:
        done = yield_neck(atoms, strength, floor,
                          None if forces is None else forces(atoms))
        if done is None:
            break
        yields.append(done)
        if len(yields) > MAX_YIELDS:
            raise YieldError(f"more than {MAX_YIELDS} necks yielded in one minimisation (the "
                             f"last, particles {done.i} and {done.j}, at {done.load:.4g} eV/Å "
                             f"against a strength of {strength:.4g} eV/Å)")
        results.append(minimise(atoms))
    return results, yields
