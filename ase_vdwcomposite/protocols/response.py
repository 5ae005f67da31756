"""The linear response of a rigid-aggregate equilibrium to a change of the cell: the predictor
of a strain step.

At a minimum q₀ in the cell C₀, the equilibrium in the cell C(t) = C₀ + t (C₁ − C₀) moves, to
first order, by the affine motion of the centres (they follow the cell, orientations kept) plus

    Δq = −H⁻¹ (g₀ + ∂g/∂t),

with H the reduced Hessian at q₀, g₀ the reduced gradient there (zero at a minimum; the
change of the bonds' history between steps makes it non-zero) and ∂g/∂t the change of the
gradient under the affine motion, by a central difference.  Applied after the affine move,
Δq takes the aggregates most of the way to the new equilibrium: contacts roll and slide as the
network's stiffness says instead of being pressed into the repulsive wall.  Contacts that form
or break during the step are beyond a linear model; the caller separates the pairs the
prediction leaves too close (``deformation.deform``) and the minimiser does the rest.
"""
import numpy as np

from ..rigid.constraint import RigidAggregates
from ..rigid.equilibrium import lifted, newton_step
from ..rigid.system import RigidSystem

#: Relative size of the cell change of the central difference of ∂g/∂t.
DELTA = 1e-5


def _gradient(atoms, cell=None):
    """RigidSystem of ``atoms`` (first moved affinely into ``cell`` when given), its reduced
    gradient, and with ``cell=None`` its reduced Hessian."""
    if cell is not None:
        _constraint(atoms).set_cell(atoms, cell)
    system = RigidSystem(atoms)
    _, forces, hess = system.evaluate(hessian=cell is None)
    arms = system.arms()
    g = system.gradient(forces, arms)
    return system, g, (system.hessian(hess, forces, arms) if cell is None else None)


def _constraint(atoms):
    return next(c for c in atoms.constraints if isinstance(c, RigidAggregates))


def linear_response(atoms, cell, delta=DELTA):
    """Δq (reduced coordinates of :class:`~ase_vdwcomposite.rigid.system.RigidSystem`, Å) that
    takes the aggregates of ``atoms`` from their affine images in ``cell`` (3 × 3, Å) to the
    linear prediction of the equilibrium there.  ``atoms`` (with a calculator and
    :class:`~ase_vdwcomposite.RigidAggregates`) is left as it was."""
    con = _constraint(atoms)
    pos0, cell0 = atoms.positions.copy(), atoms.cell.array.copy()
    cell = np.asarray(cell, dtype=float)
    system, g0, h = _gradient(atoms)
    g_t = []
    for t in (delta, -delta):
        try:
            g_t.append(_gradient(atoms, cell0 + t * (cell - cell0))[1])
        finally:  # back to the start, exactly
            con.restore(atoms, pos0, cell0)
    b = g0 + (g_t[0] - g_t[1]) / (2.0 * delta)
    z = system.zero_modes()
    try:
        return newton_step(h, b, z)
    except np.linalg.LinAlgError:  # not at a minimum: the saddle-free |H| step
        b -= z @ (z.T @ b)  # the zero modes: no force, no motion
        lam, vec = np.linalg.eigh(lifted(h, z))
        lam = np.maximum(np.abs(lam), 1e-12 * max(1.0, np.abs(lam).max(initial=0.0)))
        return -vec @ ((vec.T @ b) / lam)


def predictor(atoms, cell):
    """For ``deformation.deform(predict=predictor)``: computes the response at the current
    state and returns the function that applies it once the centres are in ``cell``."""
    dq = linear_response(atoms, cell)

    def apply(moved):
        system = RigidSystem(moved)
        system.accept(*system.moved(dq, pivots=False))
        system.write()
    return apply
