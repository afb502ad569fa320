"""One Levenberg-Marquardt solve of the residuals, some parameters held: what each round of
the active set runs, and what the scheduler runs in segments.

The solver itself is :mod:`pbrfit.fitting.solver` (optimistix, adapted), imported only when
this is traced (:func:`import_solver_ahead` starts that import early).
"""

from __future__ import annotations

import functools
import sys
import threading

import jax
import jax.numpy as jnp
import numpy as np

from .. import aot
from .objective import meat_in_one_pass, middle_sum, normal_equations, residuals, shading_jacobians, small_inverse

__all__ = ["LOSS_FLOOR", "LOSS_ROUNDING", "import_solver_ahead", "levenberg_marquardt"]

#: Rounding noise of the float32 loss, per residual, in units of the image's mean squared: a
#: highlight 100x the mean carries ~1e-5 of rounding, so two evaluations of the same optimum
#: can differ by this much.
LOSS_FLOOR = 1e-9
#: The rest of the loss's rounding, which grows with the residuals: each float32 render is off
#: by some eps of its value, and the loss ``0.5 |r|^2`` by their sum with the residuals, of order
#: ``eps |r| max|render|``. At the optimum of gold under 1 % noise, moving the parameters by one
#: float32 step moved the loss by up to 1.7 (256x256) and 7.3 (128x128) of those; the floor
#: takes LOSS_ROUNDING of them. Below it, the trust region shrank 13 times at the optimum, each
#: trial rejected by rounding alone, before it stopped at the same point (23 steps where 10 do).
#: (Wider than most fits' rounding, 0.1-6 of those units at one or two float32 steps from 45
#: noisy optima: a step the loss cannot tell from rounding is accepted, and two in a row stop
#: the fit, :class:`~pbrfit.fitting.solver.NormalLevenbergMarquardt`.)
LOSS_ROUNDING = 16.0


def import_solver_ahead() -> None:
    """Start importing the solver (optimistix and equinox: ~0.5 s) in a background thread,
    when no fit has yet, so that the import overlaps the compilation of the stages before the
    solver's: a process's first fit 2.43-2.56 -> 2.23-2.34 s (five interleaved pairs). Not
    when programs are kept (:mod:`pbrfit.aot`): a warm command line runs the kept solver and
    never imports them."""
    if __package__ + ".solver" in sys.modules or aot.enabled() or _IMPORTING:
        return
    _IMPORTING.append(threading.Thread(target=_import_solver, name="pbrfit-import-solver", daemon=True))
    _IMPORTING[0].start()


_IMPORTING: list[threading.Thread] = []     # the one import thread, once started


def _import_solver() -> None:
    try:
        from . import solver  # noqa: F401
    except BaseException:       # (the interpreter exiting meanwhile): the trace imports it again
        pass


@functools.partial(jax.jit, static_argnames=("model", "geometry", "scale", "max_steps", "jac", "descent", "solution"))
def levenberg_marquardt(p_start, fixed, step_size, target, weight, terms, *, model, geometry, scale, max_steps,
                        rtol, atol, jac="fwd", descent="normal", solution=False):
    """Levenberg-Marquardt from ``p_start`` and a trust region of ``step_size``, unbounded,
    with the parameters where ``fixed`` is True held at their start. Returns the parameters,
    the cost, the :class:`~pbrfit.result.Stop` code, whether the step limit stopped it, the
    number of steps, the gradient of the cost (for the active set) and the trust region's last
    size (for a fit that continues). With ``solution``, also what the standard errors need at the
    solution: ``J^T J`` of every parameter (float32), the weighted residuals ``(3, N)``, the
    sandwich covariance's middle sum (float32; :func:`~pbrfit.fitting.objective.sandwich_weights`) and
    :func:`~pbrfit.fitting.objective.shading_jacobians` (so that a fit needs no program after the
    solver's). ``jac`` and ``descent`` are the choices ``experiments/solver_choices.py`` measures
    (:func:`pbrfit.fitting.solver.least_squares`)."""
    from . import solver  # optimistix: imported only when this is traced

    args = (target, weight, terms)
    # the held parameters travel in the solver's arguments: its functions close over no array
    fn = lambda y, a: residuals(jnp.where(a[1], a[0], y), a[2], model, geometry, scale)  # noqa: E731
    # the sandwich covariance's middle sum in each step's pass, kept at the solution with its J^T J,
    # where the samples are one part: a pass after the solver's, its own copy of the render, made
    # the kept solver program 541 KB where this is 396 (331 without the sandwich) and compiled in
    # 0.82-0.90 s where this takes 0.63-0.72 (0.47-0.57); a 256x256 fit 15.2-17.3 -> 15.9-16.1 ms
    # (13.9-15.3). Else (parts: a dense set, a large image) one pass over them after the solver's
    in_loop = solution and meat_in_one_pass(args, model, scale)

    def normal(y, a):       # the normal equations of the free parameters, of all of them, the residuals
        jtj, jtr, r, *meat = normal_equations(jnp.where(a[1], a[0], y), a[2], model, geometry, scale, meat=in_loop,
                                              keep=~a[1])   # (the leverages of the parameters solved for)
        free = ~a[1]
        full = jnp.stack([jtj, *meat]) if in_loop else jtj
        return jnp.where(free[:, None] & free[None, :], jtj, 0), jnp.where(free, jtr, 0), full, jtr, r

    precision = (np.finfo(target.dtype).eps / np.finfo(np.float32).eps) ** 2
    value, result, hit_limit, steps, size, final = solver.least_squares(
        fn, p_start, (p_start, fixed, args), rtol=rtol, atol=atol, floor=LOSS_FLOOR * precision * target.size,
        step_size=step_size, max_steps=max_steps, jac=jac, descent=descent, normal=normal,
        full_hessians=2 if in_loop else 1,
        rounding=LOSS_ROUNDING * np.finfo(target.dtype).eps * jnp.max(jnp.abs(weight * target)))
    p = jnp.where(fixed, p_start, value)
    if final is not None:   # the cost, gradient, J^T J and residuals of the solution, from its normal equations
        cost, grad, jtj, r = final
        if in_loop:
            jtj, meat = jtj
        elif solution:
            meat = normal_equations(p, args, model, geometry, scale, meat=small_inverse(jtj, ~fixed))[3]
    else:
        # the cost and its gradient J^T r by forward differentiation: the tangents the solver's own
        # steps take, rather than a reverse pass (a second, larger copy of the render in the program)
        res = lambda q: residuals(q, args, model, geometry, scale)  # noqa: E731
        r, jt = jax.vmap(lambda e: jax.jvp(res, (p,), (e,)), out_axes=(None, 0))(jnp.eye(p.size, dtype=p.dtype))
        jt = jt.reshape(p.size, -1)
        cost, grad, jtj = jnp.sum(jnp.square(r)), jt @ r.ravel(), jt @ jt.T
        if solution:
            meat = middle_sum(r.ravel(), jt, small_inverse(jtj, ~fixed))
    out = (p, cost, result, hit_limit, steps, grad, size)
    return out + (jtj, r, meat, *shading_jacobians(p, model)) if solution else out

