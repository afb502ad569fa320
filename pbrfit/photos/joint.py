"""One material fitted to all images of a photograph dataset jointly, and its held-out error.

Pixels farther than ``edge`` (default 0.95) of the radius from the centre are left out: their
normals (more than 72 degrees from the view) are the least certain. A fit uses at most
``max_samples`` pixel samples over all images, taken on a regular grid. The held-out images
are predicted by the renderer (:func:`pbrfit.shading.radiance_at`) at the same samples, beside
a Lambertian baseline fitted on the training samples.
"""

from __future__ import annotations

import math
import time
from typing import Any

import jax
import numpy as np

from ..errors import InputError
from ..fitting import Options, check_finite, check_lit, check_usable, coarse, solve, to_result
from ..geometry import incidence_kept, light_arrays, pixel_geometry
from ..result import FitResult
from ..scene import Light, Scene
from ..shading import radiance_at
from .layouts import Dataset

__all__ = ["fit_dataset", "lambertian", "relative_rms"]


def fit_dataset(dataset: Dataset, *, model: str = "metallic", geometry: str = "schlick-ggx",
                scale: str = "exposure", loss: str = "huber", holdout: float = 0.0, seed: int = 0,
                edge: float = 0.95, max_samples: int = 60000, max_steps: int = 256, rtol: float = 1e-4,
                atol: float = 1e-5, dtype: str = "float32") -> FitResult:
    """Fit one material to all images of ``dataset`` jointly.

    ``scale``: camera unknowns (``"exposure"`` by default: photographs rarely know their
    lights' absolute intensity; ``"white-balance"`` adds one factor per channel; ``"none"``
    trusts the lights). ``loss``: ``"huber"`` by default, robust to interreflections, dust and
    misregistered edges; ``"linear"`` or ``"cauchy"``. ``holdout``: the fraction of images left
    out of the fit (chosen with ``seed``) and predicted instead; the result's ``holdout`` then
    reports the relative RMS error on them beside a Lambertian fit's. ``max_steps``, ``rtol``,
    ``atol``, ``dtype``: as for :func:`pbrfit.fitting.fit`.
    """
    started = time.perf_counter()
    options = Options(model, geometry, scale, loss, max_steps, rtol, atol, dtype)
    n = len(dataset.views)
    if not 0.0 <= holdout < 1.0:
        raise InputError(f"--holdout must be in [0, 1), got {holdout:g}")
    if not 0.0 < edge <= 1.0:
        raise InputError(f"edge must be in (0, 1], got {edge:g}")
    test = []
    if holdout > 0:
        n_test = min(max(1, round(holdout * n)), n - 1)
        if n < 2:
            raise InputError("--holdout needs at least two images; add images or drop --holdout")
        test = sorted(np.random.default_rng(seed).permutation(n)[:n_test].tolist())
    train = [i for i in range(n) if i not in test]
    target, valid, inc, n_pix, clipped = _samples(dataset, train, edge, max_samples, options.dtype)
    check_usable(target, valid, "every image")
    sol = solve(target, valid, inc, coarse(len(target)), options)
    images = []
    for j, v in enumerate(train):
        sl = slice(j * n_pix, (j + 1) * n_pix)
        images.append(_image_stats(dataset.views[v].name, "fit", sol.residual[sl], target[sl], valid[sl],
                                   clipped[j]))
    holdout_info = None
    if test:
        t_target, t_valid, t_inc, t_pix, t_clipped = _samples(dataset, test, edge, max_samples, options.dtype)
        material = options.parametrisation.material(sol.p)
        pred = radiance_at(t_inc, material, geometry) * sol.k
        coef, _ = lambertian(target, valid, inc)
        _, t_basis = lambertian(t_target, t_valid, t_inc)
        lam = t_basis * coef
        for j, v in enumerate(test):
            sl = slice(j * t_pix, (j + 1) * t_pix)
            images.append(_image_stats(dataset.views[v].name, "held out", pred[sl] - t_target[sl],
                                       t_target[sl], t_valid[sl], t_clipped[j]))
        holdout_info = {"fraction": holdout, "seed": seed,
                        "test_images": [dataset.views[v].name for v in test],
                        "relative_rms": relative_rms(pred, t_target, t_valid),
                        "lambertian_relative_rms": relative_rms(lam, t_target, t_valid)}
    return to_result(sol, options, n_clipped=int(sum(clipped)), seconds=time.perf_counter() - started,
                     images=tuple(images), holdout=holdout_info)


def _samples(dataset: Dataset, view_ids, edge: float, max_samples: int, dtype: str):
    """Flat samples (pixel x view): targets, 0/1 validity, incidence, per-view bookkeeping."""
    scene = dataset.scene
    geom = pixel_geometry(scene, dtype)
    # distance from the sphere's centre in radii, as seen by the camera: |(n_x, n_y)|
    keep = geom.mask & (np.hypot(geom.normal[..., 0], geom.normal[..., 1]) <= edge)
    if dataset.mask is not None:
        keep &= dataset.mask
    n_pix = int(keep.sum())
    if n_pix == 0:
        raise InputError("no pixel of the sphere is left to fit (check the mask and the sphere's position)")
    stride = max(1, math.ceil(math.sqrt(n_pix * len(view_ids) / max_samples)))
    grid = np.zeros_like(keep)
    grid[::stride, ::stride] = True
    idx = np.flatnonzero(keep & grid)
    normal, position = geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx]
    n_lights = max(len(dataset.views[v].lights) for v in view_ids)
    dark = Light("directional", (0.0, 0.0, 0.0), direction=(0.0, 0.0, 1.0), irradiance=0.0)
    targets, valid, incs, clipped = [], [], [], []
    for v in view_ids:
        view = dataset.views[v]
        lights = light_arrays(Scene(scene.camera, scene.sphere,
                                    tuple(view.lights) + (dark,) * (n_lights - len(view.lights))))
        lights = lights._replace(**{k: np.asarray(x, dtype) for k, x in lights._asdict().items()})
        inc = incidence_kept(normal, position, lights)
        check_lit(inc, np.ones(len(idx)), lights.power,
                  f"{dataset.source}: no light of {view.name} reaches a visible pixel of the sphere (each is "
                  "behind it or has zero power): nothing to fit; fix its lights or leave the image out")
        t = view.image.pixels.reshape(-1, 3)[idx]
        check_finite(t, np.ones(len(idx), bool), f"image {view.name}")
        c = view.image.clipped.ravel()[idx]
        incs.append(inc)
        targets.append(t)
        valid.append((~c).astype(np.float32))
        clipped.append(int(c.sum()))
    inc = jax.tree_util.tree_map(lambda *a: np.concatenate([np.asarray(x) for x in a]), *incs)
    return np.concatenate(targets), np.concatenate(valid), inc, len(idx), clipped


def lambertian(target, valid, inc):
    """The baseline: Lambertian shading with a free RGB scale (albedo x exposure), in closed
    form. Returns the scale ``(3,)`` and the basis ``(N, 3)`` it multiplies."""
    basis = np.sum(np.asarray(inc.radiance) * np.asarray(inc.n_dot_l)[..., None], axis=-2) / np.pi
    w = valid[:, None]
    return np.sum(w * basis * target, 0) / np.maximum(np.sum(w * basis * basis, 0), 1e-30), basis


def relative_rms(pred, target, valid) -> float:
    """``sqrt(sum (pred - target)^2 / sum target^2)`` over the valid samples."""
    w = valid[:, None] > 0
    den = float(np.sum(np.square(target) * w))
    return float(np.sqrt(np.sum(np.square(pred - target) * w) / den)) if den > 0 else float("nan")


def _image_stats(name, role, residual, target, valid, n_clipped) -> dict[str, Any]:
    w = valid > 0
    return {"file": name, "role": role, "pixels": int(w.sum()), "clipped": n_clipped,
            "rms": float(np.sqrt(np.mean(np.square(residual[w])))) if w.any() else None,
            "relative_rms": relative_rms(residual + target, target, valid)}
