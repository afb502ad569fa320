"""The benchmark's other contenders and measures (imported by ``benchmark.py``):

* :func:`adam_contender`: first-order optimisation of the same differentiable residual, as
  inverse-rendering tools do it (optax's Adam, the parameters projected into their box after
  each step, ``STEPS_PER_CALL`` steps per compiled call), for each learning rate of a small
  sweep: the time until the F0 and roughness errors are below each accuracy asked.
* :func:`dense_dataset`: a photograph set (96 images, one directional light each, every pixel of
  the sphere: about 1.5 M samples) fitted by ``pbrfit.photos.fit_dataset`` (least squares, the
  sphere and exposure known: SciPy's problem; the first call, compilation included, and a
  second) and by SciPy's ``least_squares`` on the same samples, each in a fresh process (peak
  memory of each; pbrfit before and after SciPy).
* :func:`fit_stages`: where one ``pbrfit.fit`` spends its time (each stage timed with its device
  work finished).
* :func:`run_measured`: a command's wall time and peak memory as a new process.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

#: Adam's steps per compiled call (the host checks the errors between calls).
STEPS_PER_CALL = 50
#: Learning rates of the sweep (the parameters live in [0, 1]).
LEARNING_RATES = (0.003, 0.01, 0.03, 0.1)


def adam_contender(batch, errors, accuracies, budget_s: float):
    """For each learning rate: the seconds (after compilation) and steps until ``errors(p)``
    (F0, roughness) are both below each of ``accuracies``, None where the ``budget_s`` ran out
    first; ``batch`` is the solver's ``(target, weight, terms)`` of one fit (a batch of one)."""
    import jax
    import jax.numpy as jnp
    import optax

    import pbrfit.fitting as F

    par = F.PARAMETRISATIONS["metallic"]
    lo, hi = jnp.asarray(par.lo, jnp.float32), jnp.asarray(par.hi, jnp.float32)
    args = jax.tree_util.tree_map(lambda x: x[0], batch)

    def loss(p):
        return jnp.sum(jnp.square(F.residuals(p, args, "metallic", "schlick-ggx")))

    rows = []
    for lr in LEARNING_RATES:
        opt = optax.adam(lr)

        @jax.jit
        def run(p, state):
            def step(carry, _):
                p, s = carry
                u, s = opt.update(jax.grad(loss)(p), s)
                return (jnp.clip(optax.apply_updates(p, u), lo, hi), s), None
            return jax.lax.scan(step, (p, state), None, length=STEPS_PER_CALL)[0]

        p0 = jnp.full(par.size, 0.5, jnp.float32)
        jax.block_until_ready(run(p0, opt.init(p0)))            # compiled before the clock starts
        p, state = p0, opt.init(p0)
        reached, steps, best = {}, 0, np.inf
        t0 = time.perf_counter()
        while len(reached) < len(accuracies) and time.perf_counter() - t0 < budget_s:
            p, state = run(p, state)
            steps += STEPS_PER_CALL
            err = max(errors(np.asarray(p, np.float64)))
            best = min(best, err)
            for a in accuracies:
                if a not in reached and err <= a:
                    reached[a] = (time.perf_counter() - t0, steps)
        rows.append(dict(lr=lr, steps=steps, seconds=time.perf_counter() - t0, best_error=float(best),
                         reached={str(a): reached.get(a) for a in accuracies}))
    return rows


_DENSE = """
import json, resource, sys, time
import numpy as np
mode, folder = sys.argv[1], sys.argv[2]
from pbrfit.photos import fit_dataset, load_dataset
from pbrfit.photos.joint import dataset_samples
from pbrfit.synthetic import SHINY_PLASTIC
t0 = time.perf_counter()
dataset = load_dataset(folder)
read_s = time.perf_counter() - t0
if mode != "scipy":
    # "pbrfit": the problem SciPy solves (least squares, the sphere and exposure known);
    # "defaults": what `pbrfit fit FOLDER` runs (both workflows, an unknown exposure, Huber
    # weights, the sphere refined by the images)
    opts = dict(model="metallic", scale="none", refine=False, loss="linear") if mode == "pbrfit" else {}
    t0 = time.perf_counter()
    r = fit_dataset(dataset, **opts)
    first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    r = fit_dataset(dataset, **opts)
    f0, roughness = np.asarray(r.f0), r.material.roughness
    out = dict(seconds=time.perf_counter() - t0, first_s=first_s, samples=r.samples, steps=r.iterations)
else:
    sys.path.insert(0, sys.argv[3])
    import benchmark
    s = dataset_samples(dataset, list(range(len(dataset.views))))
    keep = (s.weight > 0).all(-1)     # (the pixels with no channel clipped)
    inc = type(s.incidence)(*(np.asarray(x)[keep] for x in s.incidence))
    t0 = time.perf_counter()
    p, nfev = benchmark.scipy_fit(s.target[keep].astype(np.float64), inc, benchmark.START)
    out = dict(seconds=time.perf_counter() - t0, first_s=time.perf_counter() - t0, samples=int(keep.sum()),
               steps=int(nfev))
    f0, roughness = 0.04 * (1 - p[3]) + np.asarray(p[:3]) * p[3], p[4]
truth = SHINY_PLASTIC
out.update(read_s=read_s, f0_error=float(np.abs(f0 - truth.f0).max()),
           roughness_error=float(abs(roughness - truth.roughness)),
           peak_rss_gib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20)
print(json.dumps(out))
"""


def dense_dataset(folder, here, size: int = 176, radius_px: float = 76.0, n_lights: int = 96):
    """pbrfit and SciPy on every pixel of a simulated 96-image set (written to ``folder``; 16-bit,
    shot noise, known exposure and white balance), each in a fresh process; pbrfit before and
    after SciPy (its time the mean of the two), so that the machine's drift over SciPy's half
    minute weighs on both sides alike; and ``fit_dataset`` with its defaults, as ``pbrfit fit
    FOLDER`` runs it (no baseline: SciPy's problem is the first)."""
    from pbrfit.synthetic import simulate_photos

    simulate_photos(folder, n_lights=n_lights, size=size, radius_px=radius_px, exposure=1.0, force=True)
    env = dict(os.environ, PBRFIT_CACHE_DIR="off")
    runs = {"pbrfit": [], "scipy": [], "defaults": []}
    for mode in ("pbrfit", "scipy", "pbrfit", "defaults"):
        proc = subprocess.run([sys.executable, "-c", _DENSE, mode, str(folder), str(here)], capture_output=True,
                              text=True, env=env, check=True)
        runs[mode].append(json.loads(proc.stdout.strip().splitlines()[-1]))
    out = {"scipy": runs["scipy"][0], "pbrfit": dict(runs["pbrfit"][0]), "defaults": runs["defaults"][0]}
    ours = out["pbrfit"]
    ours["runs_s"] = [r["seconds"] for r in runs["pbrfit"]]
    ours["seconds"] = float(np.mean(ours["runs_s"]))
    ours["peak_rss_gib"] = max(r["peak_rss_gib"] for r in runs["pbrfit"])
    out["scipy_over_pbrfit"] = out["scipy"]["seconds"] / out["pbrfit"]["seconds"]
    out["scipy_over_pbrfit_first"] = out["scipy"]["seconds"] / out["pbrfit"]["first_s"]
    return out


def fit_stages(image, scene, repeats: int = 5):
    """Median seconds of each stage of ``pbrfit.fit(image, scene)`` over ``repeats`` warm runs
    (each stage's outputs made ready before its clock stops), and of the whole fit."""
    import jax

    import pbrfit
    from pbrfit.fitting import api, pipeline

    stages = {"scene samples": (api, "scene_samples"), "image samples": (api, "image_samples"),
              "shading terms (kept per scene)": (pipeline, "scene_terms"), "start": (pipeline, "start_batch"),
              "LM + active set": (pipeline, "solve_bounded"), "residual + Jacobian": (pipeline, "evaluate_batch"),
              "standard errors, result": (api, "to_result"), "diagnosis": (api, "diagnosed")}
    times = {name: [] for name in stages}
    originals = {name: getattr(mod, attr) for name, (mod, attr) in stages.items()}

    def timed(name, fn):
        def wrapper(*a, **k):
            t = time.perf_counter()
            out = jax.block_until_ready(fn(*a, **k))
            times[name][-1] += time.perf_counter() - t
            return out
        return wrapper

    whole = []
    try:
        for name, (mod, attr) in stages.items():
            setattr(mod, attr, timed(name, originals[name]))
        for i in range(repeats + 1):
            for v in times.values():
                v.append(0.0)
            t = time.perf_counter()
            pbrfit.fit(image, scene)
            whole.append(time.perf_counter() - t)
    finally:
        for name, (mod, attr) in stages.items():
            setattr(mod, attr, originals[name])
    out = {name: float(np.median(v[1:])) for name, v in times.items()}      # the first run compiles
    out["whole fit"] = float(np.median(whole[1:]))
    out["other (host)"] = out["whole fit"] - sum(v for k, v in out.items() if k != "whole fit")
    return out


_RUSAGE = """
import resource, subprocess, sys, time
t = time.perf_counter()
subprocess.run(sys.argv[1:], check=True, capture_output=True)
print(time.perf_counter() - t, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**20)
"""


def run_measured(cmd, env) -> tuple[float, float]:
    """Wall seconds and peak resident memory (GiB) of ``cmd`` as a new process."""
    out = subprocess.run([sys.executable, "-c", _RUSAGE, *cmd], capture_output=True, text=True, env=env, check=True)
    seconds, gib = out.stdout.split()
    return float(seconds), float(gib)

