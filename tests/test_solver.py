"""The solver's linear algebra (pbrfit/solver.py): Householder QR and the damped step, written
out in JAX, against NumPy's float64 LAPACK."""

import numpy as np
import pytest

jnp = pytest.importorskip("jax.numpy")

from pbrfit.fitting.solver import householder, solve_upper  # noqa: E402


def _problem(m=3000, n=5, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(m, n)) * np.array([1.0, 50.0, 1e-2, 3.0, 1e3])[:n]   # columns of unlike size
    b = a @ rng.normal(size=n) + 1e-3 * rng.normal(size=m)
    return a, b


def test_householder_gives_r_and_qtb_of_lapack():
    a, b = _problem()
    r, qtb = householder(jnp.asarray(a.T, jnp.float32), jnp.asarray(b, jnp.float32))
    q0, r0 = np.linalg.qr(a)
    sign = np.sign(np.diag(r0)) * np.sign(np.diag(r))       # R is unique up to row signs
    assert np.allclose(np.triu(np.asarray(r)), np.asarray(r), atol=0)
    assert np.allclose(sign[:, None] * np.asarray(r), r0, rtol=1e-5, atol=1e-5 * np.abs(r0).max())
    assert np.allclose(sign * np.asarray(qtb), q0.T @ b, rtol=1e-4, atol=1e-5 * np.abs(q0.T @ b).max())


@pytest.mark.parametrize("lam", [1e-6, 1.0, 1e4])
def test_the_damped_step_is_the_regularised_least_squares_solution(lam):
    """[R; sqrt(lambda) I] d = [Q^T b; 0], what the solver's step solves, is the minimiser of
    |A d - b|^2 + lambda |d|^2, also with a parameter held fixed (its column all zero: the
    solver ignores its component, which is rounding divided by sqrt(lambda))."""
    a, b = _problem()
    a[:, 2] = 0.0
    n = a.shape[1]
    r, qtb = householder(jnp.asarray(a.T, jnp.float32), jnp.asarray(b, jnp.float32))
    damped = jnp.concatenate([r, np.sqrt(lam) * jnp.eye(n)]).T
    r2, qtb2 = householder(damped, jnp.concatenate([qtb, jnp.zeros(n)]))
    d = np.asarray(solve_upper(r2, qtb2))
    expected = np.linalg.solve(a.T @ a + lam * np.eye(n), a.T @ b)
    free = [0, 1, 3, 4]
    assert np.allclose(d[free], expected[free], rtol=1e-4, atol=1e-6 * np.abs(expected).max())
