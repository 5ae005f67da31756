"""The dense Cholesky solve (``rigid.linalg.cholesky_solve``) against numpy's solve."""
import numpy as np
import pytest
import scipy.linalg

from ase_vdwcomposite.rigid.linalg import cholesky_solve


@pytest.mark.parametrize("lower", [True, False])
@pytest.mark.parametrize("dtype, tol", [(np.float64, 1e-12), (np.float32, 1e-4)])
@pytest.mark.parametrize("shape", [(40,), (40, 3)])
def test_cholesky_solve_matches_a_direct_solve(lower, dtype, tol, shape):
    rng = np.random.default_rng(7)
    n = shape[0]
    a = rng.standard_normal((n, n))
    a = a @ a.T + 0.5 * np.eye(n)  # cond ~1e3: the two triangular solves must be the right ones
    b = rng.standard_normal(shape)
    c, low = scipy.linalg.cho_factor(a.astype(dtype), lower=lower)
    x = cholesky_solve(np.asfortranarray(c), b, low)
    ref = np.linalg.solve(a, b)
    assert x.dtype == dtype and x.shape == b.shape
    assert np.abs(x - ref).max() <= tol * np.abs(ref).max()


def test_cholesky_solve_leaves_its_right_hand_side_alone():
    a = np.array([[4.0, 1.0], [1.0, 3.0]])
    b = np.array([1.0, 2.0])
    c = scipy.linalg.cho_factor(a, lower=True)[0]
    cholesky_solve(c, b)
    assert b.tolist() == [1.0, 2.0]
