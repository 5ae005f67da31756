"""Finite-difference reference values for tests (as matscipy's ``numerical.py``).

Steps are in Å (default 1e-3 Å, suited to 500 Å particles whose energies vary on the scale of
σ = 3.4 Å) and use central differences.  ``calc`` is any ASE calculator; atoms are copied.
"""
import numpy as np
from ase.calculators.fd import calculate_numerical_forces


def _with(atoms, calc):
    a = atoms.copy()
    a.calc = calc
    return a


def numerical_forces(atoms, calc, indices=None, d=1e-3, dims=3):
    """−∂E/∂x by central differences (``ase.calculators.fd``), eV/Å, for atoms ``indices``
    (default all), shape (n, 3); the first ``dims`` Cartesian components (others 0)."""
    indices = list(range(len(atoms)) if indices is None else indices)
    out = np.zeros((len(indices), 3))
    out[:, :dims] = calculate_numerical_forces(_with(atoms, calc), eps=d, iatoms=indices,
                                               icarts=range(dims))
    return out


def numerical_stress(atoms, calc, d=1e-7, components=None):
    """(1/V) ∂E/∂ε by central differences of an affine strain (positions scaled with the cell),
    eV/Å³, Voigt order (xx, yy, zz, yz, xz, xy).  ``components`` limits the Voigt indices
    computed (others are 0); V is ``atoms.get_volume()``.  (``ase.calculators.fd`` strains
    every component, which lifts a 2D scene out of its plane.)"""
    voigt = [(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]
    components = range(6) if components is None else components
    out = np.zeros(6)
    cell0 = np.array(atoms.get_cell())
    for v in components:
        a_, b_ = voigt[v]
        e = []
        for sign in (1, -1):
            eps = np.zeros((3, 3))
            eps[a_, b_] += 0.5 * sign * d
            eps[b_, a_] += 0.5 * sign * d
            a = _with(atoms, calc)
            a.set_cell(cell0 @ (np.eye(3) + eps), scale_atoms=False)
            a.positions = atoms.positions @ (np.eye(3) + eps)
            e.append(a.get_potential_energy())
        out[v] = (e[0] - e[1]) / (2 * d) / atoms.get_volume()
    return out


def numerical_hessian(atoms, calc, indices=None, d=1e-3):
    """Columns ∂²E/∂x∂x_(i,k) = −∂F/∂x_(i,k) by central differences of forces, eV/Å²,
    for atoms ``indices`` (default all): shape (3N, 3·len(indices))."""
    indices = range(len(atoms)) if indices is None else indices
    cols = []
    for i in indices:
        for k in range(3):
            fs = []
            for sign in (1, -1):
                a = atoms.copy()
                a.positions[i, k] += sign * d
                a.calc = calc
                fs.append(a.get_forces().ravel())
            cols.append(-(fs[0] - fs[1]) / (2 * d))
    return np.array(cols).T
