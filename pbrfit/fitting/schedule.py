"""Where and in what order a batch's fits are solved: lanes, devices, segments, chunks, threads.

Fits are solved side by side (vmapped) in *lanes*, :data:`LANES` per device; on several devices
each call is one SPMD program whose lanes are split over them (:mod:`jax.sharding`). With more
fits than lanes the solver runs in segments of :data:`SEGMENT` steps and a lane whose fit is done
takes the next one (:func:`solve_bounded`). Samples of unequal count are padded by one rule,
:func:`pad_samples`; a batch of images is taken in chunks (:func:`chunk_size`) split between
threads (:func:`in_threads`), so that one thread's Python overlaps another's solve.
"""

from __future__ import annotations

import concurrent.futures
import functools
import sys
import threading
from typing import Any, NamedTuple

import jax
import numpy as np

from ..aot import enabled, host_empty, jit, kept, padded_rows, quick_options
from ..geometry import Incidence
from ..result import ACTIVE_SET_ROUNDS, Stop
from ..shading import shading_terms_samples_last
from .active_set import BOUND_TOL, next_round
from .lm import levenberg_marquardt
from .objective import evaluate, evaluate_gram, scaled_residuals
from .options import PARAMETRISATIONS
from .start import coarse_start

__all__ = ["LANES", "QUICK_SOLVER_CALLS", "QUICK_SOLVER_SAMPLES", "SEGMENT", "AtSolution", "Lanes", "batched",
           "chunk_size", "evaluate_batch", "evaluate_gram_batch", "in_lanes", "in_threads", "lm_batch", "pad_samples",
           "padded_incidence", "resident", "scaled_residuals_batch", "serial_blas", "shading_terms_batch",
           "solve_bounded", "start_batch", "take_rows"]

#: Fits solved side by side (vmapped) in one call of the solver, per device.
LANES = 8

class Lanes(NamedTuple):
    """Where a batch's fits are solved: ``count`` side by side (vmapped), on the default
    device, or, with a ``sharding`` over several devices, as one SPMD program whose batch axis
    is split over them (:mod:`jax.sharding`: each device solves ``count / devices`` lanes)."""
    count: int = LANES
    sharding: Any = None

    @classmethod
    def over(cls, devices) -> Lanes:
        """:data:`LANES` lanes per device of ``devices`` (one: no sharding)."""
        if len(devices) == 1:
            return cls()
        mesh = jax.sharding.Mesh(np.asarray(devices), ("fits",))
        return cls(LANES * len(devices), jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("fits")))

    def size(self, n: int) -> int:
        """The lanes a batch of ``n`` fits needs: ``count`` at most, a whole number per device."""
        if self.sharding is None:
            return min(self.count, n)
        d = len(self.sharding.mesh.devices.flat)
        return min(self.count, -(-n // d) * d)

    def put(self, tree, whole=False):
        """Host arrays placed for a call: split along their first (batch) axis over the devices,
        or, ``whole``, on each of them. Every process of a multi-host run holds all the host
        data (it runs the same fit_batch); each supplies the parts its own devices hold."""
        if self.sharding is None:
            return tree
        sharding = (jax.sharding.NamedSharding(self.sharding.mesh, jax.sharding.PartitionSpec())
                    if whole else self.sharding)

        def place(x):
            x = np.asarray(x)
            return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])
        return jax.tree_util.tree_map(place, tree)

    def get(self, tree):
        """A call's outputs as host arrays (gathered from every process of a multi-host run)."""
        if self.sharding is not None and jax.process_count() > 1:
            from jax.experimental import multihost_utils
            tree = multihost_utils.process_allgather(tree, tiled=True)
        return jax.tree_util.tree_map(np.asarray, tree)

#: Solver steps per call when more fits wait than there are lanes: a fit still running after
#: them continues (from where it stopped) in the next call, and a finished one gives its lane
#: to the next waiting fit, so that a slow fit holds up one lane, not a whole batch.
SEGMENT = 4

class AtSolution(NamedTuple):
    """What a fit's solver knew at its solution (:func:`solve_bounded`'s ``at_solution``),
    in the image's units divided by its mean: ``J^T J`` of every parameter (float32 sums),
    the weighted residuals ``(3, N)``, ``sum_i w_i J_i^T J_i`` (float32 sums: the sandwich
    covariance's middle, ``w_i`` from :func:`~pbrfit.fitting.objective.sandwich_weights`) and the
    Jacobians of F0 and of the diffuse colour."""
    jtj: np.ndarray
    residual: np.ndarray
    meat: np.ndarray
    d_f0: np.ndarray
    d_diffuse: np.ndarray


def solve_bounded(p, target, weight, terms, *, model, max_steps, rounds=ACTIVE_SET_ROUNDS, lanes=Lanes(),
                  segment=SEGMENT, at_solution=False, gradients=False, fixed=None, pinned=None, **opts):
    """:func:`~pbrfit.fitting.lm.levenberg_marquardt` inside the box, by the active set of
    :func:`~pbrfit.fitting.active_set.next_round`: solve, fix or release parameters on their
    bounds, solve again, until the set stops changing (at most ``rounds`` times; a set still
    changing then is reported as :attr:`~pbrfit.result.Stop.UNSTABLE_BOUNDS`). Each round has
    ``max_steps`` steps. Returns the parameters (clipped into the box), costs, stop codes and
    steps, each with the batch axis first.

    Works on a batch (``p`` is ``(B, P)``; ``target``, ``weight`` and ``terms`` have the batch
    axis first), :class:`Lanes` ``lanes`` at a time. With more fits than lanes, the solver runs in
    segments of ``segment`` steps (a divisor of ``max_steps``) and a lane whose fit is done
    (or whose round is over) takes the next one: in a batch most fits take a few steps and
    some (rough metals) ten times as many, and solving them all together for the slowest
    one's steps would hold every lane that long.

    With ``at_solution``, also a list of each fit's :class:`AtSolution` of its returned
    parameters, from the solver's last call on it (at the parameters before they were clipped
    into the box: within :data:`~pbrfit.fitting.active_set.BOUND_TOL` of them, which the active
    set counts as the same point); None for a fit that the clip moved further (a set still
    changing). With ``gradients``, also each fit's cost gradient at its last solve ``(B, P)``
    (``J^T r`` in the solver's units: the image's divided by its mean) and the parameters held
    on their bounds there ``(B, P)``, after the rest. ``fixed`` ``(B, P)``: the parameters held in
    the first round (a solve again from a solution: its set), all free by default; ``pinned``
    ``(P,)``: those held in every round at their values in ``p`` (the user's holds: never
    released)."""
    par = PARAMETRISATIONS[model]
    lo, hi = np.asarray(par.lo), np.asarray(par.hi)
    p = np.array(p)
    n = len(p)
    count = lanes.size(n)
    seg = max_steps if n == 1 else max(d for d in range(1, min(segment, max_steps) + 1) if max_steps % d == 0)
    fixed = np.zeros(p.shape, bool) if fixed is None else np.array(fixed, bool)
    pinned = np.zeros(p.shape[1], bool) if pinned is None else np.asarray(pinned, bool)
    fixed |= pinned
    steps, round_steps, rounds_done = (np.zeros(n, np.int64) for _ in range(3))
    stable = np.zeros(n, bool)
    step_size = np.ones(n, target.dtype)
    cost = np.zeros(n)
    final_grad = np.zeros(p.shape)
    result = np.zeros(n, np.int64)
    waiting = list(range(n - 1, -1, -1))     # popped from the end: in order
    running: list[int] = []
    ats: list[AtSolution | None] = [None] * n
    while waiting or running:
        while len(running) < count and waiting:
            running.append(waiting.pop())
        idx = np.array(running + running[:1] * (count - len(running)))
        args = lanes.put(take_rows(idx, p.astype(target.dtype), fixed, step_size, target, weight, terms))
        out = lanes.get(lm_batch(*args, model=model, max_steps=seg, solution=at_solution, **opts))
        q, c, res, limited, more, grad, size = (x[:len(running)] for x in out[:7])
        still = []
        for k, j in enumerate(running):
            p[j], cost[j], result[j], final_grad[j] = q[k], c[k], res[k], grad[k]
            steps[j] += more[k]
            round_steps[j] += more[k]
            if limited[k] and round_steps[j] < max_steps:
                step_size[j] = size[k]          # the round goes on in the next segment
                still.append(j)
                continue
            # the round is over: the active set's rule decides whether another one follows
            turn = next_round(p[j], np.where(pinned, 0.0, grad[k]), fixed[j], lo, hi)   # (a pinned one stays)
            stable[j] = turn.stable
            rounds_done[j] += 1
            if not stable[j] and rounds_done[j] < rounds:
                fixed[j], p[j] = turn.fixed, turn.p
                round_steps[j] = 0
                step_size[j] = 1.0
                still.append(j)
            elif at_solution:               # done: the solver's last call on it was at its solution
                # a lane's rows copied, so that they do not hold the call's whole arrays (a call of one
                # lane: its own arrays, whose copy took 20 ms of a 1024x1024 fit's 194)
                ats[j] = AtSolution(*(x[k] if count == 1 else np.array(x[k]) for x in out[7:]))
        running = still
    # an unstable active set is reported, not hidden: it counts as not converged
    result = np.where(stable, result, int(Stop.UNSTABLE_BOUNDS))
    clipped = np.clip(p, lo, hi)
    out = (clipped, cost, result, steps)
    if at_solution:
        near = np.all(np.abs(clipped - p) <= BOUND_TOL, axis=1)
        out += ([at if ok else None for at, ok in zip(ats, near)],)
    return out + (final_grad, fixed) if gradients else out


def batched(fn, static_argnames, in_axes=0, quick=False):
    """``fn`` vmapped over the leading (batch) axis of its arguments and jitted as a whole,
    once per shape: what the pipeline calls, a :class:`Lanes` group at a time (a batch of one:
    ``fn`` itself, unvmapped); ``quick``: compiled as :func:`pbrfit.aot.jit` says."""
    @functools.partial(jit, static_argnames=static_argnames, quick=quick)
    def run(*args, **kwargs):
        f = functools.partial(fn, **kwargs)
        axes = in_axes if isinstance(in_axes, tuple) else (in_axes,) * len(args)
        if all(jax.tree_util.tree_leaves(a)[0].shape[0] == 1 for a, ax in zip(args, axes) if ax == 0):
            # a batch of one (a single fit): the function itself, whose loops need no
            # batching (a vmapped loop runs while any lane runs, masking each step)
            squeeze = [jax.tree_util.tree_map(lambda x: x[0], a) if ax == 0 else a for a, ax in zip(args, axes)]
            return jax.tree_util.tree_map(lambda x: x[None], f(*squeeze))
        return jax.vmap(f, in_axes=in_axes)(*args)
    return run


def resident(n: int, lanes: Lanes) -> bool:
    """Whether a batch of ``n`` fits keeps its samples on the device from stage to stage: a
    single fit on one device does (a dense photograph set's 75 MB of targets and shading terms
    cost ~80 ms to copy into each program call on a CPU); a batch's lanes take rows of them."""
    return n == 1 and lanes.sharding is None


def take_rows(idx, *args):
    """Rows ``idx`` of each batch (host) array in ``args`` (the arrays themselves when ``idx``
    is all of them, in order: a single fit is not copied)."""
    def rows(x):
        return x if len(idx) == len(x) and np.array_equal(idx, np.arange(len(x))) else x[idx]
    return [jax.tree_util.tree_map(rows, a) for a in args]


def in_lanes(run, n, lanes, *args, whole=(), host=True, **kwargs):
    """``run`` (a :func:`batched` function) over all ``n`` fits of a batch, placed by the
    :class:`Lanes` ``lanes`` (the last group padded with repeats), its outputs concatenated
    in order. ``args`` are arrays with the batch axis first, on the host (each call gets its
    rows, cheaper than indexing a big array inside the jit) or, for a :func:`resident` fit, on
    the device; ``whole`` follow them unbatched. With
    ``host`` False, one group's outputs stay on the device, as JAX arrays (see
    :func:`resident`)."""
    count = lanes.size(n)
    outs = []
    for start in range(0, n, count):
        idx = np.minimum(np.arange(start, start + count), n - 1)
        out = run(*lanes.put(take_rows(idx, *args)), *lanes.put(whole, whole=True), **kwargs)
        if host or not resident(n, lanes):
            out = lanes.get(out)
        outs.append(out if n - start >= count else jax.tree_util.tree_map(lambda x: x[:n - start], out))
    if len(outs) == 1:          # one group (a single fit): its outputs, not a copy of them
        return outs[0]
    return jax.tree_util.tree_map(lambda *x: np.concatenate(x), *outs)


def _start_in_units(target, weight, terms, unit, coarse, **kw):
    """The start of one fit, and a scene's unit-free ``terms`` put in its image's ``unit`` for
    the stages after it (a scene's terms serve all its images)."""
    terms = terms.in_units(unit)
    return coarse_start(target, weight, terms, coarse, **kw), terms


#: A single fit (one lane) of at most this many samples (rays, when supersampled; a 256x256
#: image's sphere has 51 k) compiles its solver quick (:func:`pbrfit.aot.jit`) on a CPU, unless
#: its program is kept (:func:`pbrfit.aot.enabled`), for the process's first
#: :data:`QUICK_SOLVER_CALLS` calls of it: a process's first fit 0.3-0.5 s shorter (2.74 -> 2.21 s,
#: medians of ten interleaved runs), each 256x256 fit 2.2-4.0 ms longer (13.4-14.7 -> 16.9-17.3 ms,
#: alternating in one process). A kept program is compiled once for every later process, a
#: batch's lanes and larger fits run often or long: they compile for speed (a 512x512 fit's
#: solver 32 ms, quick 44-46; a dense set's fit 0.25-0.32 s, quick 0.34-0.40).
QUICK_SOLVER_SAMPLES = 1 << 16
#: Calls of a quick solver program (in a process, counted for each program, that is for each
#: shape of samples and lights and each choice of model, tolerances, ...: one call per
#: active-set round of a fit, more for a robust loss) after which that program is compiled for
#: speed (the next call waits for that compilation, 0.6-1.1 s): about where the milliseconds
#: lost add up to the compilation saved, so that a process that goes on fitting pays at most
#: about twice what the better choice would have cost (a ski rental). The counts are
#: approximate under threads (unlocked).
QUICK_SOLVER_CALLS = 256
_QUICK_CALLS: dict[tuple, int] = {}


def _quick_solver(p_start, fixed, step_size, target, weight, terms, **static) -> bool:
    if (p_start.shape[0] != 1 or terms.n_dot_l.shape[-1] > QUICK_SOLVER_SAMPLES or enabled()
            or quick_options() is None or jax.default_backend() != "cpu"):
        return False        # (on another device the options change nothing: one program, not two)
    # each program its own count: a new image size met after many fits of another is compiled
    # quick, rather than paying the slow compilation at once and the quick one never
    key = (tuple((np.shape(x), str(x.dtype)) for x in jax.tree_util.tree_leaves((p_start, target, terms))),
           tuple(sorted((k, str(v)) for k, v in static.items())))
    _QUICK_CALLS[key] = calls = _QUICK_CALLS.get(key, 0) + 1
    return calls <= QUICK_SOLVER_CALLS


# The stages as the host calls them, a batch at a time, from programs kept between runs when the
# command line asks (pbrfit.aot).
lm_batch = kept(batched(levenberg_marquardt, ("model", "geometry", "scale", "max_steps", "rtol", "atol", "jac",
                                              "descent", "solution"), quick=_quick_solver), "fitting.lm")
# the start runs once per fit, on a few thousand samples however many the fit has: compiled
# quick (0.2 s less of a first fit's 2.2 s, each fit 0.3-0.5 ms longer; the shading terms, whose
# time grows with the samples, would save 0.07 s of compilation and take 0.45 ms longer on 53 k)
start_batch = kept(batched(_start_in_units, ("model", "geometry", "scale"), in_axes=(0, 0, 0, 0, None), quick=True),
                   "fitting.start")
# the Jacobian at the solution runs faster compiled quick, in the same compilation time (one 256x256 fit's
# 3.2 -> 2.1 ms, a batch's lanes 5.8 -> 3.0 ms per call; a dense set's Gram in parts, 37 -> 42 ms, stays);
# a robust fit's residuals as fast (0.35 ms), compiled in 0.09 s against 0.12
scaled_residuals_batch = kept(batched(scaled_residuals, ("model", "geometry", "scale"), quick=True),
                              "fitting.scaled_residuals")
evaluate_batch = kept(batched(evaluate, ("model", "geometry", "scale"), quick=True), "fitting.evaluate")
evaluate_gram_batch = kept(batched(evaluate_gram, ("model", "geometry", "scale")), "fitting.evaluate_gram")
shading_terms_batch = kept(jax.jit(jax.vmap(shading_terms_samples_last)), "fitting.shading_terms")


def chunk_size(n_samples: int, n_params: int, budget_bytes: float) -> int:
    """How many fits of ``n_samples`` samples fit in ``budget_bytes`` of the largest array of
    a batch (the Jacobian of the standard errors, float32)."""
    return max(1, int(budget_bytes // (n_samples * 3 * (n_params + 3) * 4 * 4)))


def pad_samples(items, n_samples: int, lanes: int):
    """The one padding rule of a batch: each fit's samples ``(target, weight, incidence)``
    (``weight`` ``(N, 3)`` per channel) padded to ``n_samples`` with zeros of weight 0 (they add
    nothing to any sum of the fit; a supersampled incidence to as many times its rays per pixel), and a
    batch of fewer fits than ``lanes`` padded with repeats of its last one, so that a short
    last chunk runs the same compiled lanes. Returns stacked ``target``, ``weight``,
    ``incidence`` with the batch axis first (the incidence laid out by :func:`padded_incidence`)."""
    padded = list(items) + [items[-1]] * (lanes - len(items))
    target = _stacked([padded_rows(t, n_samples) for t, _, _ in padded])
    weight = _stacked([padded_rows(w, n_samples) for _, w, _ in padded])
    if padded[0][2] is None:
        return target, weight, None
    return target, weight, padded_incidence([i for _, _, i in padded], len(padded[0][0]), n_samples)


def padded_incidence(incs, n: int, n_samples: int):
    """Incidences of ``n`` samples each (``(N, L)``; a supersampled one: its rays per sample)
    padded to ``n_samples`` with zeros (:func:`pad_samples`' rule) and stacked along a new batch
    axis, the cosines laid out with the sample axis last in the same copy, as
    :func:`~pbrfit.shading.shading_terms_samples_last` takes them: ``(B, L, N)``; the radiance
    ``(B, N, L, 3)``. The padding's ``sin2_h`` is 1 (GGX's value of ``n.h = 0``, not its peak);
    its ``n_dot_h`` is None (the terms take ``sin2_h``)."""
    rays = len(incs[0].n_dot_l) // n
    size = n_samples * rays

    def samples_last(name, fill):
        arrays = [getattr(inc, name) for inc in incs]
        out = host_empty((len(arrays), arrays[0].shape[1], size), np.result_type(*arrays))
        for row, x in zip(out, arrays):
            row[:, :len(x)] = x.T
            row[:, len(x):] = fill
        return out
    cosines = {name: samples_last(name, 1.0 if name == "sin2_h" else 0.0)
               for name in ("n_dot_v", "n_dot_l", "h_dot_v", "sin2_h")}
    return Incidence(**cosines, n_dot_h=None, radiance=_stacked([padded_rows(inc.radiance, size) for inc in incs]))


def _stacked(rows):
    """Arrays stacked along a new batch axis (a batch of one: its array with one, not a copy),
    in a :func:`~pbrfit.aot.host_empty` array."""
    if len(rows) == 1:
        return rows[0][None]
    return np.stack(rows, out=host_empty((len(rows),) + rows[0].shape, np.result_type(*rows)))


def in_threads(items, workers: int, solve) -> list:
    """``solve(part)`` of ``items`` split into ``workers`` interleaved parts at once, in threads;
    the parts' outputs (lists) concatenated."""
    parts = [items[k::workers] for k in range(min(workers, len(items)))]
    with concurrent.futures.ThreadPoolExecutor(len(parts)) as pool:
        return [out for part in pool.map(solve, parts) for out in part]


class _SerialBlas:
    """The scope of :func:`serial_blas`: NumPy's BLAS held to the calling thread while any fit
    runs (a count, so that fits in several threads restore the user's setting once, at the end).
    The BLAS libraries are found at the first fit, and again at a fit after the process imported
    more modules (a search takes 1.2 ms, a limit 0.07): SciPy, imported after a first fit, brings
    a BLAS of its own, which a limit found before would leave spinning."""

    def __init__(self):
        self.lock, self.depth, self.limit, self.controller, self.modules = threading.Lock(), 0, None, None, 0

    def __enter__(self):
        with self.lock:
            if self.depth == 0:
                if self.controller is None or len(sys.modules) != self.modules:
                    from threadpoolctl import ThreadpoolController
                    self.controller = ThreadpoolController()
                    self.modules = len(sys.modules)
                self.limit = self.controller.limit(limits=1, user_api="blas")
            self.depth += 1

    def __exit__(self, *exc):
        with self.lock:
            self.depth -= 1
            if self.depth == 0:
                self.limit.restore_original_limits()


_SERIAL_BLAS = _SerialBlas()


def serial_blas(fn):
    """``fn`` (a public fit) run with NumPy's BLAS in the calling thread. A fit's host work
    makes small BLAS calls (an image's mean, sums of squares, the standard errors' float64
    Gram); OpenBLAS's worker threads then spin for a while, and on two cores they took one from
    the XLA programs that ran next: a 256x256 fit 61-68 ms -> 43-52 ms (three pairs of processes,
    as with ``OPENBLAS_NUM_THREADS=1``). The user's own setting returns when the last fit ends."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with _SERIAL_BLAS:
            return fn(*args, **kwargs)
    return wrapper
