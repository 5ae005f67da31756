"""The quadratic model of a Newton step at one state of a :class:`~..system.RigidSystem`.

The model is the reduced Hessian H of the energy in rigid-body coordinates, plus — for curved
steps — the curvature of the path that keeps every contact on its linear prediction:
M = H − Σ_c w_c ∇²r_c (:mod:`.contacts`).  While a large scene is far from a minimum
(‖g‖ > :attr:`.NewtonOptions.convex_approach`) the model leaves out the negative radial
curvature of pairs that are not contacts (an approaching pair's U'' < 0 would make every
model indefinite) and the far field's negligible pairs (:attr:`.NewtonOptions.model_curvature`);
the end game's model and the minimum test keep every pair.
"""
from dataclasses import dataclass

import numpy as np

from .contacts import Contacts
from ..equilibrium import newton_step, sparse_definite_factor


@dataclass(frozen=True)
class Model:
    """The model at a state: ``forces`` (n, 3) eV/Å and ``hess`` the particles' pair Hessian
    it was built from, ``contacts`` (:class:`~.contacts.Contacts` or None for straight
    steps), the gradient ``g`` (ndof,) eV/Å, the reduced Hessian ``h`` and the model matrix
    ``m`` (dense or CSR, eV/Å²), and whether they are ``sparse``."""
    forces: np.ndarray
    hess: object
    contacts: Contacts | None
    g: np.ndarray
    gradient_norm: float
    h: object
    m: object
    sparse: bool


def build_model(system, forces, hess, options, *, curved, large, sparse):
    """The :class:`Model` of ``system`` at its current pose.  ``sparse`` None decides from
    the reduced Hessian's fill (:attr:`.NewtonOptions.sparse_density`)."""
    s = system
    contacts = None
    if curved:
        contacts = Contacts(s, s.centres, s.rotations, s.contact_gap, options=options)
        s.set_pivots(np.concatenate([contacts.i_c, contacts.j_c]))
    arms = s.arms()
    g = s.gradient(forces, arms)
    gnorm = float(np.linalg.norm(g))
    convex = s.contact_gap if large and options.convex_approach and curved and \
        gnorm > options.convex_approach else None
    drop = options.model_curvature if convex is not None and options.model_curvature > 0 \
        else None
    h = s.hessian(hess, forces, arms, dense=sparse is False, convex_gap=convex, drop=drop)
    if sparse is None:
        sparse = h.nnz <= options.sparse_density * s.ndof**2
        if not sparse:
            h = s.hessian(hess, forces, arms, convex_gap=convex, drop=drop)
    sparse = bool(sparse)
    m = h
    if contacts is not None and len(contacts):
        # the model of the projected path: H − Σ w_c ∇²r_c (contacts.py)
        w = contacts.forces(g)
        m = h + contacts.curvature(-w) if sparse else contacts.curvature(-w, out=h.copy())
    return Model(forces, hess, contacts, g, gnorm, h, m, sparse)


def newton_norm(model, zero, keep, default, max_radius):
    """‖Newton step‖ of ``model`` (Å) when its matrix is positive definite — a start near a
    minimum, whose first trial is then the Newton step — else ``default``; at most
    ``max_radius``.  ``zero`` are the exact zero modes (dense), ``keep`` the unpinned
    coordinates (sparse)."""
    if model.sparse:
        lu = sparse_definite_factor(model.m.tocsr()[keep][:, keep].tocsc())
        if lu is None:
            return default
        norm = float(np.linalg.norm(lu.solve(model.g[keep])))
    else:
        try:
            norm = float(np.linalg.norm(newton_step(model.m, model.g, zero)))
        except np.linalg.LinAlgError:
            return default
    return min(max(norm * (1.0 + 1e-9), 1e-3), max_radius) if np.isfinite(norm) else default
