"""optimistix's Levenberg-Marquardt, adapted to fits whose optimum is float32 rounding, with
steps from the normal equations (:class:`NormalLevenbergMarquardt`, the fits' solver) or from a
QR of the whole Jacobian (:class:`LevenbergMarquardt` with :class:`QRDampedNewton`).

Imported only while a solver is traced (:func:`pbrfit.fitting.lm.levenberg_marquardt`): a
process that runs the programs kept by :mod:`pbrfit.aot` never imports optimistix or equinox.
How the solver stops is reported as a :class:`pbrfit.result.Stop` code, not optimistix's.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import optimistix as optx

from ..result import Stop
from .objective import spd_solve


def householder(at, b):
    """``R`` and ``Q^T b`` of the QR factorisation ``A = Q R`` of a tall ``A`` (``(m, n)``,
    m >= n), given as its transpose ``at`` (``(n, m)``: each column contiguous), by Householder
    reflections written out in JAX rather than LAPACK's ``geqrf``.

    Why not LAPACK: jaxlib's batched CPU QR runs its batch on XLA's CPU thread pool and waits
    for it there, so two executions of a vmapped solver at once (two devices sharing the CPU,
    or two threads) can each hold a pool thread while waiting for work only the pool can run,
    and hang. The reflections here are plain array operations, O(m n^2) flops as geqrf, in n
    passes over ``at`` (columns contiguous: the README's Speed section has the timings)."""
    n, m = at.shape
    idx = jnp.arange(m)
    rows = jnp.arange(n)[:, None]

    def reflect(k, ab):
        at, b = ab
        x = jnp.where(idx >= k, jax.lax.dynamic_index_in_dim(at, k, 0, keepdims=False), 0)
        norm = jnp.sqrt(jnp.sum(jnp.square(x)))
        xk = x[k]
        alpha = jnp.where(xk < 0, norm, -norm)
        v = x - alpha * (idx == k)
        vv = norm * (norm + jnp.abs(xk))          # = |v|^2 / 2
        beta = jnp.where(vv > 0, 1 / jnp.where(vv > 0, vv, 1), 0)
        at = at - jnp.where(rows >= k, (beta * (at @ v))[:, None] * v[None, :], 0)
        b = b - beta * v * (v @ b)
        return at, b

    at, b = jax.lax.fori_loop(0, n, reflect, (at, b))
    return jnp.triu(at[:, :n].T), b[:n]


def solve_upper(r, b):
    """``x`` with ``r x = b`` for an upper-triangular ``r``, by back-substitution."""
    n = r.shape[0]

    def row(j, x):
        i = n - 1 - j
        return x.at[i].set((b[i] - r[i] @ x) / r[i, i])

    return jax.lax.fori_loop(0, n, row, jnp.zeros_like(b))


class _QRState(eqx.Module):
    r: Any        # (n, n): R of the Jacobian's QR at the accepted point
    qtr: Any      # (n,): Q^T residual


class QRDampedNewton(optx.AbstractDescent):
    """optimistix's damped Newton (Levenberg-Marquardt) step, factorising the Jacobian once
    per accepted point instead of once per trial step: with ``J = Q R``, the damped step
    solves ``[J; sqrt(lambda) I] d = [r; 0]``, which is ``[R; sqrt(lambda) I] d = [Q^T r; 0]``,
    an ``(2n, n)`` problem. Both QRs are :func:`householder` (no LAPACK)."""

    def init(self, y, f_info_struct):
        n = y.size
        return _QRState(jnp.zeros((n, n), y.dtype), jnp.zeros(n, y.dtype))

    def query(self, y, f_info, state):
        basis = jnp.eye(y.size, dtype=y.dtype)
        jt = jax.vmap(lambda e: jnp.ravel(f_info.jac.mv(e)))(basis)       # J^T, (n, m)
        r, qtr = householder(jt, jnp.ravel(f_info.residual))
        return _QRState(r, qtr)

    def step(self, step_size, state):
        dtype = state.r.dtype
        # lambda = 1 / step_size; a region smaller than eps is no step (optimistix's
        # infinite lambda, whose square root would overflow the reflections here)
        pred = step_size > jnp.finfo(dtype).eps
        n = state.qtr.shape[0]
        damping = jnp.sqrt(1 / jnp.where(pred, step_size, 1)) * jnp.eye(n, dtype=dtype)
        r, qtr = householder(jnp.concatenate([state.r, damping]).T,
                             jnp.concatenate([state.qtr, jnp.zeros(n, dtype)]))
        return jnp.where(pred, -solve_upper(r, qtr), 0), optx.RESULTS.successful


class FloorTrustRegion(optx.ClassicalTrustRegion):
    """Levenberg-Marquardt's trust region, except that a step whose loss is worse by less
    than the rounding noise ``floor`` is accepted. At the optimum of a noise-free image the
    loss is rounding noise; the classical rule then rejects about every other step and
    shrinks the region many times before a step is small enough to pass."""

    floor: float = 0.0
    #: The rounding of the loss ``0.5 |r|^2`` that grows with the residuals, per unit of ``|r|``
    #: (:meth:`rounding_of`): a noisy image's.
    rounding: Any = 0.0
    #: The region's starting size: 1 for a new fit, the last one when a fit continues.
    step_size0: Any = 1.0

    def rounding_of(self, loss):
        """The rounding noise of a loss ``0.5 |r|^2``: ``floor + rounding |r|``."""
        return self.floor + self.rounding * jnp.sqrt(2 * jnp.maximum(loss, 0))

    def init(self, y, f_info_struct):
        state = super().init(y, f_info_struct)
        return eqx.tree_at(lambda s: s.step_size, state, jnp.asarray(self.step_size0, state.step_size.dtype))

    def step(self, first_step, y, y_eval, f_info, f_eval_info, state):
        step_size, accept, result, new_state = super().step(first_step, y, y_eval, f_info,
                                                            f_eval_info, state)
        within = f_eval_info.as_min() - f_info.as_min() <= self.rounding_of(f_info.as_min())
        return (jnp.where(within & ~accept, state.step_size, step_size), accept | within, result,
                jax.tree_util.tree_map(lambda a, b: jnp.where(within & ~accept, a, b), state, new_state))


def within_tolerance(solver, diff, x):
    """Whether ``diff`` is below ``atol + rtol |x|`` in the ``solver``'s norm: optimistix's
    Cauchy test, for the parameters or the residuals."""
    return solver.norm(jnp.abs(diff) / (solver.atol + solver.rtol * jnp.abs(x))) < 1


class LevenbergMarquardt(optx.LevenbergMarquardt):
    """optimistix's Levenberg-Marquardt, which also stops when an accepted step moves the
    parameters by less than the tolerance and the loss by no more than the rounding floor of
    its :class:`FloorTrustRegion`. optimistix's own test asks the residuals to change by
    less than ``atol``; at the optimum of a noise-free float32 image each step moves them by
    their rounding (~1e-5 of the mean at a highlight), and the solver can alternate between
    two equally good points until its step limit."""

    def step(self, fn, y, args, options, state, tags):
        y_new, new_state, aux = super().step(fn, y, args, options, state, tags)
        accepted = new_state.num_accepted_steps > state.num_accepted_steps
        moved = within_tolerance(self, y_new - y, y_new)
        loss = 0.5 * jnp.sum(jnp.square(new_state.f_info.residual))
        loss_change = jnp.abs(loss - 0.5 * jnp.sum(jnp.square(state.f_info.residual)))
        at_floor = accepted & ~state.first_step & moved & (loss_change <= self.search.rounding_of(loss))
        return y_new, eqx.tree_at(lambda s: s.terminate, new_state, new_state.terminate | at_floor), aux


class NormalEquations(eqx.Module):
    """The normal equations of the accepted point: what :class:`NormalDampedNewton` solves."""

    hessian: Any  # (n, n): J^T J
    grad: Any     # (n,): J^T r


class NormalDampedNewton(optx.AbstractDescent):
    """The damped Newton (Levenberg-Marquardt) step from the normal equations: ``(J^T J +
    lambda I) d = -J^T r``, ``lambda`` the inverse of the trust region's size, each trial step a
    solve of the equilibrated ``(n, n)`` system (:func:`~pbrfit.fitting.objective.spd_solve`)."""

    def init(self, y, f_info_struct):
        n = y.size
        return NormalEquations(jnp.zeros((n, n), y.dtype), jnp.zeros(n, y.dtype))

    def query(self, y, f_info, state):
        return NormalEquations(f_info.hessian.as_matrix(), f_info.grad)

    def step(self, step_size, state):
        dtype = state.grad.dtype
        pred = step_size > jnp.finfo(dtype).eps     # a region smaller than eps is no step
        n = state.grad.shape[0]
        damping = (1 / jnp.where(pred, step_size, 1)).astype(dtype)   # the region's size may be wider
        damped = state.hessian + damping * jnp.eye(n, dtype=dtype)
        # equilibrated (unit diagonal), so that parameters of unlike scale round alike
        d = jnp.sqrt(jnp.diagonal(damped))
        step = spd_solve(damped / d[:, None] / d[None, :], state.grad / d) / d
        return jnp.where(pred, -step, 0), optx.RESULTS.successful


class _NormalState(eqx.Module):
    first_step: Any
    y_eval: Any
    search_state: Any
    loss: Any             # 0.5 |r|^2 at the accepted point
    residual: Any         # r there (for the stopping test)
    full_hessian: Any     # J^T J of every parameter there (what the standard errors ask), or a stack of
                          # full_hessians (n, n) matrices
    full_grad: Any        # J^T r of every parameter there (what the active set asks)
    descent_state: Any    # the free parameters' normal equations there
    flat: Any             # whether the step to it changed the loss by no more than its rounding
    terminate: Any
    result: Any


class NormalLevenbergMarquardt(optx.AbstractLeastSquaresSolver):
    """Levenberg-Marquardt whose steps come from the normal equations of each accepted point,
    ``normal(y, args) -> (J^T J, J^T r, full J^T J, full J^T r, r)`` (the free parameters', then
    every parameter's, whose ``J^T J`` may be a stack of ``full_hessians`` matrices that the
    solver only keeps: the standard errors' sums; one forward pass of the Jacobian's
    tangents, never held whole, whose primal is the residuals), with optimistix's trust region
    (:class:`FloorTrustRegion`), stopping test and iteration. A trial point costs that one pass
    (its loss from its residuals, its normal equations kept if it is accepted): optimistix's
    own Gauss-Newton step linearises every trial point and materialises the Jacobian for its
    factorisation.

    It stops as :class:`LevenbergMarquardt` does: parameters and residuals both moved by less
    than the tolerances (optimistix's Cauchy test), or parameters by less than the tolerance
    and the loss by no more than the rounding floor; and when two accepted steps in a row each
    changed the loss by no more than its rounding, however far they moved. Under noise, a sharp
    highlight's Gauss-Newton steps can alternate between two points whose losses differ by
    rounding alone, each step accepted as within it and none shrinking the region: 128x128 gold
    at roughness 0.1 under 1 % noise took 288 steps (the step limit) where it now takes 36."""

    rtol: float
    atol: float
    normal: Callable = eqx.field(static=True)
    full_hessians: int = eqx.field(static=True, default=1)
    search: FloorTrustRegion = FloorTrustRegion()
    descent: NormalDampedNewton = NormalDampedNewton()
    norm: Callable = optx.rms_norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        n = y.size
        zeros = lambda *shape: jnp.zeros(shape, y.dtype)  # noqa: E731
        f_info = optx.FunctionInfo.EvalGradHessian(zeros(), zeros(n), lx.MatrixLinearOperator(zeros(n, n)))
        return _NormalState(jnp.array(True), y, self.search.init(y, f_info), zeros(),
                            jnp.zeros(f_struct.shape, f_struct.dtype),
                            zeros(n, n) if self.full_hessians == 1 else zeros(self.full_hessians, n, n), zeros(n),
                            self.descent.init(y, f_info), jnp.array(False), jnp.array(False), optx.RESULTS.successful)

    def step(self, fn, y, args, options, state, tags):
        # one pass of the tangents at the trial point: its residuals, and the normal equations
        # it keeps if accepted (a pass of the residuals first, then one of the tangents when
        # accepted, read the samples twice for most steps)
        hessian, grad, full_hessian, full_grad, r_eval = self.normal(state.y_eval, args)
        loss_eval = 0.5 * jnp.sum(jnp.square(r_eval))
        eqs = state.descent_state
        f_info = optx.FunctionInfo.EvalGradHessian(state.loss, eqs.grad, lx.MatrixLinearOperator(eqs.hessian))
        step_size, accept, search_result, search_state = self.search.step(
            state.first_step, y, state.y_eval, f_info, optx.FunctionInfo.Eval(loss_eval), state.search_state)
        info = optx.FunctionInfo.EvalGradHessian(loss_eval, grad, lx.MatrixLinearOperator(hessian))
        descent_eval = self.descent.query(state.y_eval, info, state.descent_state)
        # optimistix's Cauchy test (both moved by less than the tolerances), or the rounding floor
        # (for a small step, or for the second step in a row that the loss cannot tell from rounding)
        moved = within_tolerance(self, state.y_eval - y, state.y_eval)
        at_floor = ~state.first_step & (jnp.abs(loss_eval - state.loss) <= self.search.rounding_of(state.loss))
        stop = moved & (within_tolerance(self, r_eval - state.residual, r_eval) | at_floor) | (at_floor & state.flat)
        y, loss, residual, full_hessian, full_grad, descent_state, flat, terminate = jax.lax.cond(
            accept, lambda _: (state.y_eval, loss_eval, r_eval, full_hessian, full_grad, descent_eval, at_floor, stop),
            lambda _: (y, state.loss, state.residual, state.full_hessian, state.full_grad, state.descent_state,
                       state.flat, jnp.array(False)), None)
        y_descent, descent_result = self.descent.step(step_size, descent_state)
        # (the trust region's result is a constant, not traced: compared eagerly, a program of its own)
        result = descent_result if search_result is optx.RESULTS.successful else optx.RESULTS.where(
            search_result == optx.RESULTS.successful, descent_result, search_result)
        state = _NormalState(jnp.array(False), y + y_descent, search_state, loss, residual, full_hessian, full_grad,
                             descent_state, flat, terminate, result)
        return y, state, None

    def terminate(self, fn, y, args, options, state, tags):
        return state.terminate, state.result

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}


def least_squares(fn, y0, args, *, rtol, atol, floor, step_size, max_steps, jac="fwd", descent="normal",
                  normal=None, full_hessians=1, rounding=0.0):
    """Minimise ``0.5 * sum(fn(y, args)**2)`` from ``y0`` with a trust region of ``step_size``
    and one of three damped steps (``descent``): ``"normal"``, the normal equations' (the
    default: :class:`NormalLevenbergMarquardt`, given its ``normal`` equations); ``"qr-once"``,
    the Householder QR of the whole Jacobian once per accepted point (for problems whose
    tolerances float32 normal equations cannot meet: the lights' refinement); ``"lineax-qr"``,
    optimistix's own, which factorises ``[J; sqrt(lambda) I]`` with lineax's (LAPACK) QR for
    every trial step (kept for ``experiments/solver_choices.py``, which measures them all). The
    last two take the Jacobian by forward (``jac="fwd"``) or reverse (``"bwd"``)
    differentiation. Returns the solution, optimistix's
    result code, whether the step limit stopped it, the number of steps, the trust region's
    last size (to continue from) and, for ``"normal"``, the cost, the full gradient, the full
    ``J^T J`` (as ``normal`` gives it: ``full_hessians`` of them) and the residuals at the solution
    (None otherwise)."""
    search = FloorTrustRegion(floor=floor, rounding=rounding, step_size0=step_size)
    if descent == "normal":
        solver = NormalLevenbergMarquardt(rtol=rtol, atol=atol, normal=normal, full_hessians=full_hessians,
                                          search=search)
        sol = optx.least_squares(fn, solver, y0, args=args, max_steps=max_steps, throw=False)
        hit_limit = sol.result == optx.RESULTS.nonlinear_max_steps_reached
        return (sol.value, stop_code(sol.result), hit_limit, sol.stats["num_steps"], sol.state.search_state.step_size,
                (2 * sol.state.loss, sol.state.full_grad, sol.state.full_hessian, sol.state.residual))
    solver = LevenbergMarquardt(rtol=rtol, atol=atol, norm=optx.rms_norm)
    if descent == "qr-once":
        solver = eqx.tree_at(lambda s: (s.search, s.descent), solver, (search, QRDampedNewton()))
    else:
        solver = eqx.tree_at(lambda s: s.search, solver, search)
    sol = optx.least_squares(fn, solver, y0, args=args, max_steps=max_steps, throw=False, options=dict(jac=jac))
    hit_limit = sol.result == optx.RESULTS.nonlinear_max_steps_reached
    return sol.value, stop_code(sol.result), hit_limit, sol.stats["num_steps"], sol.state.search_state.step_size, None


def stop_code(result):
    """optimistix's result as a :class:`~pbrfit.result.Stop` code (an integer array)."""
    R = optx.RESULTS
    return jnp.select([result == R.successful, result == R.nonlinear_max_steps_reached,
                       result == R.nonlinear_divergence, result == R.nonfinite],
                      [int(Stop.CONVERGED), int(Stop.STEP_LIMIT), int(Stop.DIVERGED), int(Stop.NON_FINITE)],
                      int(Stop.LINEAR_SOLVE))
