"""How fast is one fit? pbrfit against the SciPy fit a user would otherwise write, in one run.

    python experiments/benchmark.py [--quick]

The problem: the default scene (three point lights), metallic workflow, gold at roughness
0.35, noise-free, 256x256 (128x128 with --quick). Contenders, all from the same starting point
(albedo 0.5, metallic 0.5, roughness 0.5) and the same tolerance where they have one:

* ``pbrfit.fit``: the whole pipeline as users call it (coarse search, two starts, polish);
* ``pbrfit LM``: pbrfit's jitted Levenberg-Marquardt alone from the common start;
* ``scipy trf``: ``scipy.optimize.least_squares(method="trf")`` on a NumPy version of the same
  model (written below, labelled BASELINE), finite-difference Jacobian, ftol = xtol = gtol = 1e-8.

Printed: median wall time after compilation over repeated runs, the first call's time
(compilation included), iterations, the worst error in F0 and roughness, and the ratio
baseline / pbrfit. Writes experiments/results/benchmark.json.
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import jax.numpy as jnp  # noqa: E402

import pbrfit  # noqa: E402
from pbrfit.fit import _PARAMS, _polish  # noqa: E402
from pbrfit.render import incidence, light_arrays, pixel_geometry  # noqa: E402

START = np.array([0.5, 0.5, 0.5, 0.5, 0.5])


# --- BASELINE: the lecture's model in plain NumPy, as a user would write it for SciPy ---------

def numpy_render(p, n_dot_v, n_dot_l, n_dot_h, h_dot_v, radiance):
    albedo, metallic, roughness = p[:3], p[3], p[4]
    f0 = 0.04 * (1 - metallic) + albedo * metallic
    alpha = max(roughness**2, 1e-3)
    a2 = alpha * alpha
    d = a2 / (np.pi * (n_dot_h**2 * (a2 - 1) + 1) ** 2)
    k = (roughness + 1) ** 2 / 8
    g = n_dot_v / (n_dot_v * (1 - k) + k) * n_dot_l / (n_dot_l * (1 - k) + k)
    f = f0 + (1 - f0) * (1 - h_dot_v[..., None]) ** 5
    spec = f * (d * g / np.maximum(4 * n_dot_v * n_dot_l, 1e-7))[..., None]
    diffuse = (1 - f) * albedo * (1 - metallic) / np.pi
    return np.sum((diffuse + spec) * radiance * n_dot_l[..., None], axis=-2)


def scipy_fit(target, inc):
    from scipy.optimize import least_squares

    cos = [np.asarray(x, np.float64) for x in (inc.n_dot_v, inc.n_dot_l, inc.n_dot_h, inc.h_dot_v)]
    radiance = np.asarray(inc.radiance, np.float64)
    lo, hi = np.array(_PARAMS["metallic"].lo), np.array(_PARAMS["metallic"].hi)
    sol = least_squares(lambda p: (numpy_render(p, *cos, radiance) - target).ravel(), START,
                        bounds=(lo, hi), method="trf", ftol=1e-8, xtol=1e-8, gtol=1e-8)
    return sol.x, sol.nfev


# --- the run --------------------------------------------------------------------------------

def timed(fn, repeats):
    t = time.perf_counter()
    first = fn()
    first_s = time.perf_counter() - t
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return first, first_s, float(np.median(times)), out


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="128x128, fewer repeats")
    args = parser.parse_args()
    size, repeats = (128, 2) if args.quick else (256, 5)
    scene = pbrfit.default_scene(size)
    truth = pbrfit.Material.from_table("gold", 0.35)
    image = pbrfit.render(truth, scene)
    geom = pixel_geometry(scene)
    idx = np.flatnonzero(geom.mask)
    target = image.reshape(-1, 3)[idx].astype(np.float64)
    inc = incidence(geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx], light_arrays(scene))

    def errors(p):
        f0 = 0.04 * (1 - p[3]) + np.asarray(p[:3]) * p[3]
        return float(np.abs(f0 - truth.f0).max()), float(abs(p[4] - truth.roughness))

    rows = []
    res, first_s, median_s, _ = timed(lambda: pbrfit.fit(image, scene), repeats)
    p = np.array([*res.material.albedo, res.material.metallic, res.material.roughness])
    rows.append(("pbrfit.fit", first_s, median_s, res.iterations, *errors(p)))

    def lm():
        out = _polish(jnp.asarray(START, jnp.float32), jnp.asarray(target, jnp.float32),
                      jnp.ones(len(idx), jnp.float32), inc, model="metallic", geometry="schlick-ggx",
                      scale="none", max_steps=256, rtol=np.float32(1e-5), atol=np.float32(1e-6))
        return [np.asarray(x) for x in out]
    out, first_s, median_s, _ = timed(lm, repeats)
    rows.append(("pbrfit LM", first_s, median_s, int(out[3]), *errors(out[0])))

    (x, nfev), first_s, median_s, _ = timed(lambda: scipy_fit(target, inc), max(1, repeats // 2))
    rows.append(("scipy trf (baseline)", first_s, median_s, nfev, *errors(x)))

    base = rows[-1][2]
    print(f"one fit, {size}x{size}, {len(idx)} sphere pixels, 3 point lights, gold roughness 0.35\n")
    print(f"{'contender':<22}{'first call s':>13}{'median s':>10}{'iters/nfev':>11}{'F0 err':>10}"
          f"{'rough err':>11}{'baseline/this':>15}")
    for name, first, med, it, e_f0, e_r in rows:
        print(f"{name:<22}{first:>13.2f}{med:>10.3f}{it:>11}{e_f0:>10.1e}{e_r:>11.1e}{base / med:>15.1f}")
    out_dir = REPO / "experiments" / "results"
    os.makedirs(out_dir, exist_ok=True)
    (out_dir / "benchmark.json").write_text(json.dumps(
        [dict(zip(("contender", "first_s", "median_s", "iterations", "f0_error", "roughness_error"), r))
         for r in rows], indent=1))


if __name__ == "__main__":
    main()
