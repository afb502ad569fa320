"""Spatially varying materials: the workflow's parameters fitted at every pixel of a dataset.

:func:`fit_maps` runs in three stages:

1. **One material for all pixels** (:func:`pbrfit.photos.fit_dataset`): the uniform fit, whose
   camera scale (exposure, white balance) every pixel then shares -- a per-pixel albedo and a
   per-pixel exposure would be the same unknown (metallic moves F0 anywhere, so no pixel pins
   the scale: the maps fit their images as well at another one). An unknown exposure is
   therefore the uniform fit's, which one material fitted to a painted object gets wrong (1.55
   for 1 on the painted height field, and held-out images predicted 7 times worse than with
   the true scale): calibrate the lights (``scale="none"``) for the maps of such objects.
2. **Every pixel on its own** (:func:`pbrfit.maps.solve.solve_pixels`): its values in all
   images, the profile start, Levenberg-Marquardt, standard errors from the Jacobian with the
   noise of its own residuals (never 0 for a free parameter; one no sample sees, every one
   clipped, is unknown: :data:`SE_CAP`, as unsure as any, so the fill takes its roughness).
3. **The fill** (:func:`fill`): a pixel none of whose images holds a highlight cannot tell its
   roughness well: where its standard error exceeds :data:`SURE`, its value becomes the
   inverse-variance mean of its own and a prior's: the mean and spread of the sure pixels
   around it (a Gaussian of :data:`FILL_SIGMA` of the object's size; the uniform fit's value
   and the sure pixels' spread where none is near), never surer than :data:`PRIOR_FLOOR`;
   then the pixel's other parameters are solved again with it held.
   The standard-error maps keep the data's own (stage 2) errors of those pixels, capped at
   the spread of a value that is anywhere in its box (:data:`SE_CAP`): large, where the
   images say little, so that they tell where the maps are unsure. ``filled`` says which.
   ``fill="none"`` keeps stage 2's values, ``fill="uniform"`` takes the uniform fit's value
   and the sure pixels' spread as the prior (experiments/maps_fill.py compares the three).
4. **Occam** (:func:`fit_maps`'s ``occam``): a pixel whose images the uniform material explains
   as well as its own values -- a cost at most ``log(n)`` times Takeuchi's penalty
   ``tr(H^-1 M)`` (at most ``4 P`` noise variances) above its own (Schwarz's criterion,
   ``log(n) P`` noise variances for ``n`` residuals, for noise that varies from sample to
   sample; Akaike's ``2 P`` left 8% of a uniform object's pixels with texture of their own)
   -- takes the uniform material: a uniform object gets no invented texture, and predicts
   held-out images as the uniform fit does.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from typing import NamedTuple

import jax
import numpy as np
from scipy import ndimage

from ..choices import check
from ..errors import InputError, InputWarning
from ..fitting.options import PARAMETRISATIONS
from ..fitting.schedule import serial_blas
from ..geometry import Incidence, incidence_views, views_lights
from ..photos import Dataset, fit_dataset, sphere_scene
from ..photos.joint import fitted_pixels, relative_rms
from ..result import FitResult
from ..scene import Scene
from .solve import render_pixels, solve_pixels

__all__ = ["FILLS", "FILL_SIGMA", "MAPS_WORSE", "Maps", "PRIOR_FLOOR", "SE_CAP", "SURE", "fill", "fit_maps",
           "map_samples", "view_incidence"]

#: How unsure pixels get their values: from sure neighbours, from the uniform fit, or as solved.
FILLS = ("spatial", "uniform", "none")
#: The standard error above which a parameter counts as not told by a pixel's images.
SURE = {"roughness": 0.05}
#: The width of the fill's Gaussian, as a fraction of the larger side of the object's bounding box.
FILL_SIGMA = 0.05
#: The least standard deviation of a fill's prior: neighbours never count as exact.
PRIOR_FLOOR = 0.02
#: The standard deviation of a value anywhere in [0, 1]: no standard error is reported above it.
SE_CAP = float(np.sqrt(1.0 / 12.0))
#: How much worse than the uniform fit the maps may predict the held-out images before a
#: warning says that they fit the images' noise.
MAPS_WORSE = 1.1


@dataclasses.dataclass(frozen=True)
class Maps:
    """Per-pixel parameters of a fit (:func:`fit_maps`). ``values``, ``stderr`` ``(H, W, P)``
    in the order of ``names`` (NaN off ``mask``); ``filled`` ``(H, W, P)``: True where the
    value came from the fill, not the pixel's images; ``residual`` ``(H, W)``: each pixel's
    relative RMS residual over its images; ``uniform``: the stage-1 fit."""

    model: str
    geometry: str
    names: tuple[str, ...]
    values: np.ndarray
    stderr: np.ndarray
    filled: np.ndarray
    mask: np.ndarray
    residual: np.ndarray
    uniform: FitResult
    fill: str
    seconds: float
    #: derived maps: ``f0`` and ``diffuse`` ``(H, W, 3)`` with their standard errors
    derived: dict
    #: with held-out images: their names, pixel count, and the relative RMS error of the maps'
    #: prediction of every fitted pixel of them beside the uniform fit's (``uniform_relative_rms``)
    holdout: dict | None = None
    #: ``(H, W)``: True where the pixel took the uniform fit's material (stage 4)
    shared: np.ndarray | None = None
    #: what the images record per channel relative to the maps' render (the uniform fit's)
    camera_scale: np.ndarray | None = None
    #: the relative RMS residual of every fitted pixel of every image the maps were fitted to
    relative_rms: float = float("nan")

    def __getitem__(self, name: str) -> np.ndarray:
        """One map by name: ``albedo``/``f0``/``diffuse`` ``(H, W, 3)``, ``metallic``/``roughness``
        ``(H, W)``; ``NAME_stderr`` its standard error."""
        base, se = (name[:-7], True) if name.endswith("_stderr") else (name, False)
        if base in self.derived:
            return self.derived[base][1 if se else 0]
        arr = self.stderr if se else self.values
        idx = [i for i, n in enumerate(self.names) if map_of(n) == base]
        if not idx:
            raise KeyError(f"no map {name!r}; maps: {', '.join(self.map_names())}")
        return arr[..., idx] if len(idx) == 3 else arr[..., idx[0]]

    def map_names(self) -> list[str]:
        """The maps there are, parameters first."""
        seen = dict.fromkeys(map_of(n) for n in self.names)
        return [*seen, *(k for k in self.derived if k not in seen)]


def map_of(name: str) -> str:
    """The map a parameter belongs to: an RGB channel's (``albedo_r`` -> ``albedo``), else its own."""
    return name.rsplit("_", 1)[0] if name[-2:] in ("_r", "_g", "_b") else name


class MapSamples(NamedTuple):
    """The pixels of a dataset as per-pixel problems."""

    #: flat pixel indices of the fitted pixels
    index: np.ndarray
    #: ``(B, 3, V)`` their values in each of the ``V`` images
    target: np.ndarray
    #: ``(B, V)`` 0 where clipped: one weight per pixel, a pixel with any channel clipped left out
    #: of its image whole (unlike the uniform fit, which keeps its other channels: simpler here,
    #: and a pixel's images are many)
    weight: np.ndarray
    #: the :class:`~pbrfit.geometry.Incidence` of ``(B, V, L)``
    incidence: Incidence
    #: the image's ``(H, W)``
    shape: tuple


def map_samples(dataset: Dataset, k=(1.0, 1.0, 1.0), edge: float = 0.95, dtype: str = "float32") -> MapSamples:
    """Every fitted pixel's values in all images (divided by the camera scale ``k``) and the
    incidence of each image's lights there."""
    scene = dataset.scene
    geom, idx = fitted_pixels(dataset, edge, dtype)
    normal, position = geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx]
    inc = view_incidence(scene, normal, position, [v.lights for v in dataset.views], dtype)
    target = np.stack([v.image.pixels.reshape(-1, 3)[idx] for v in dataset.views], 2) / np.asarray(k)[:, None]
    weight = np.stack([~v.image.clipped.ravel()[idx] for v in dataset.views], 1)
    if not np.isfinite(target).all():
        raise InputError(f"{dataset.source}: the images are not finite on the object's pixels; fix or mask them")
    return MapSamples(idx, target.astype(dtype), weight.astype(dtype), inc, geom.mask.shape)


def view_incidence(scene: Scene, normal, position, lights_per_view, dtype: str = "float32") -> Incidence:
    """The :class:`~pbrfit.geometry.Incidence` ``(B, V, L)`` of each view's lights (padded with
    dark ones to the most any view has) at the surface points ``normal``, ``position`` ``(B, 3)``."""
    lights = views_lights(scene, lights_per_view, dtype)
    return Incidence(*(np.ascontiguousarray(np.moveaxis(x, 0, 1)) for x in incidence_views(normal, position, lights)))


@serial_blas
def fit_maps(dataset: Dataset, *, model: str = "metallic", geometry: str = "schlick-ggx", scale: str = "exposure",
             fill: str = "spatial", edge: float = 0.95, dtype: str = "float32", uniform: FitResult | None = None,
             chunk: int = 2048, devices=None, holdout: float = 0.0, seed: int = 0, occam: bool = True) -> Maps:
    """Fit the workflow's parameters at every pixel of ``dataset`` (a sphere, or any object
    with a normal map: :meth:`~pbrfit.photos.Dataset.with_normals`), from all its images
    jointly; see the module docstring for the stages. ``model``: ``"metallic"`` or
    ``"specular"`` (Schlick's Fresnel). ``scale``: the camera unknowns of the uniform fit
    (shared by all pixels). ``fill``: one of :data:`FILLS`. ``uniform``: a uniform fit already
    made (its camera scale is used, and its held-out images are left out of the maps too).
    ``holdout``, ``seed``: images left out of both fits and predicted (as
    :func:`~pbrfit.photos.fit_dataset`); the result's ``holdout`` compares the maps' prediction
    with the uniform fit's. ``occam``: pixels the uniform material explains as well (stage 4)
    take its values (``shared`` says which). ``chunk`` pixels are solved per call, split over
    ``devices`` (all of JAX's by default: one SPMD program). Returns :class:`Maps`."""
    started = time.perf_counter()
    check("model", model)
    check("geometry", geometry)
    if fill not in FILLS:
        raise InputError(f"fill must be one of {', '.join(FILLS)}, got {fill!r}")
    if uniform is None:
        uniform = fit_dataset(dataset, model=model, geometry=geometry, scale=scale, edge=edge, dtype=dtype,
                              holdout=holdout, seed=seed)
    if uniform.sphere_px is not None:   # the sphere the uniform fit refined from the images, not the mask's
        cam = dataset.scene.camera
        dataset = dataclasses.replace(dataset, scene=sphere_scene(cam.width, cam.height, tuple(uniform.sphere_px[:2]),
                                                                  uniform.sphere_px[2]))
    held_names = set(uniform.holdout["test_images"]) if uniform.holdout else set()
    held = dataclasses.replace(dataset, views=tuple(v for v in dataset.views if v.name in held_names))
    dataset = dataclasses.replace(dataset, views=tuple(v for v in dataset.views if v.name not in held_names))
    samples = map_samples(dataset, uniform.camera_scale, edge, dtype)
    par = PARAMETRISATIONS[model]
    n, n_p = len(samples.index), par.size
    p_uniform = par.vector(uniform.material) if uniform.model == model else np.full(n_p, 0.5)
    free = np.ones((n, n_p), bool)
    if uniform.held and uniform.model == model:     # what the user held, every pixel holds (at the start's value)
        free[:, [par.names.index(name) for name in uniform.held]] = False
    opts = dict(model=model, geometry=geometry, chunk=chunk, devices=devices)
    first = solve_pixels(samples.target, samples.weight, samples.incidence, np.tile(p_uniform, (n, 1)), free, **opts)
    k = np.asarray(uniform.camera_scale, np.float64)
    se = np.minimum(np.sqrt(np.clip(np.diagonal(first.cov, 0, 1, 2), 0.0, None)), SE_CAP)
    se = np.where(np.isfinite(se), se, SE_CAP)
    p, filled = first.p.copy(), np.zeros((n, n_p), bool)
    pred = first.pred
    if fill != "none":
        p, filled = _filled(first.p, se, samples, par, p_uniform, fill)
        redo = np.flatnonzero(filled.any(1))
        if len(redo):
            again = solve_pixels(samples.target[redo], samples.weight[redo],
                                 jax.tree_util.tree_map(lambda x: x[redo], samples.incidence), p[redo],
                                 free[redo] & ~filled[redo], start=False, **opts)
            p[redo] = again.p
            pred = pred.copy()
            pred[redo] = again.pred
    shared = np.zeros(n, bool)
    if occam and uniform.model == model:
        p, pred, shared = _occam(p, pred, first.penalty, samples, p_uniform, model, geometry, devices)
    w = samples.weight[:, None, :]
    rel = np.sqrt(np.sum(w * (pred - samples.target) ** 2, (1, 2)) / np.maximum(np.sum(w * samples.target ** 2,
                                                                                      (1, 2)), 1e-30))
    derived = _derived(p, first.cov, par, samples)
    report = None
    if held.views:          # every fitted pixel of the held-out images, predicted by the maps
        test = map_samples(held, (1.0, 1.0, 1.0), edge, dtype)
        guess = render_pixels(p, test.incidence, model=model, geometry=geometry) * k[None, :, None]
        flat = lambda x: np.transpose(x, (0, 2, 1)).reshape(-1, 3)
        report = {"test_images": [v.name for v in held.views], "pixels": int(np.count_nonzero(test.weight)),
                  "relative_rms": relative_rms(flat(guess), flat(test.target), test.weight.reshape(-1)),
                  "uniform_relative_rms": uniform.holdout["relative_rms"]}
        if report["relative_rms"] > MAPS_WORSE * report["uniform_relative_rms"]:
            warnings.warn(InputWarning("the maps predict the held-out images worse than the uniform fit: the "
                                       "per-pixel values fit the images' noise; the material may be uniform (take "
                                       "the uniform fit, or --fill uniform)"), stacklevel=2)
    maps = [_image(samples, x) for x in (p, se, filled)]
    return Maps(model, geometry, par.names, *maps, _mask(samples), _image(samples, rel), uniform, fill,
                time.perf_counter() - started, derived, report, _image(samples, shared), k,
                float(np.sqrt(np.sum(w * (pred - samples.target) ** 2) / max(np.sum(w * samples.target ** 2), 1e-30))))


def _occam(p, pred, penalty, samples: MapSamples, p_uniform, model, geometry, devices):
    """Stage 4: the pixels whose images the uniform material explains as well as their own
    values (Schwarz's criterion with Takeuchi's penalty: a cost at most ``log(n) penalty``
    above theirs, ``n`` their residuals) take it."""
    w = samples.weight[:, None, :]
    cost = np.sum(w * np.square(pred - samples.target), (1, 2))
    pred_u = render_pixels(np.tile(p_uniform, (len(p), 1)).astype(np.float32), samples.incidence, model=model,
                           geometry=geometry, devices=devices)
    cost_u = np.sum(w * np.square(pred_u - samples.target), (1, 2))
    shared = cost_u <= cost + np.log(np.maximum(3.0 * samples.weight.sum(1), 2.0)) * penalty
    return np.where(shared[:, None], p_uniform, p), np.where(shared[:, None, None], pred_u, pred), shared


def _mask(samples: MapSamples) -> np.ndarray:
    out = np.zeros(int(np.prod(samples.shape)), bool)
    out[samples.index] = True
    return out.reshape(samples.shape)


def _image(samples: MapSamples, values) -> np.ndarray:
    """Per-pixel values ``(B, ...)`` as an image ``(H, W, ...)``: NaN (False) off the fitted pixels."""
    values = np.asarray(values)
    out = np.full((int(np.prod(samples.shape)),) + values.shape[1:], False if values.dtype == bool else np.nan,
                  values.dtype if values.dtype == bool else np.float64)
    out[samples.index] = values
    return out.reshape(*samples.shape, *values.shape[1:])


def _fill_groups(par) -> dict[str, list[int]]:
    """The parameters the fill may take from neighbours, by :data:`SURE`'s names."""
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(par.names):
        base = map_of(name)
        if base in SURE:
            groups.setdefault(base, []).append(i)
    return groups


def fill(values, sure, shape, index, fallback):
    """The neighbourhood of one parameter: at every pixel, the mean and variance of the
    ``sure`` pixels' ``values`` (``(B,)`` each, at flat pixel ``index`` of an image of
    ``shape``) under a Gaussian of :data:`FILL_SIGMA` of the object's size; ``fallback``
    ``(mean, variance)`` where no sure pixel is within reach."""
    rows, cols = np.unravel_index(index, shape)
    sigma = FILL_SIGMA * max(np.ptp(rows) + 1, np.ptp(cols) + 1)
    sums = []
    for x in (sure * values, sure * values * values, sure.astype(float)):
        img = np.zeros(shape)
        img.flat[index] = x
        sums.append(ndimage.gaussian_filter(img, sigma, truncate=3.0).flat[index])
    num, num2, den = sums
    near = den > 1e-3
    safe = np.where(near, den, 1.0)
    mean = np.where(near, num / safe, fallback[0])
    var = np.where(near, np.clip(num2 / safe - (num / safe) ** 2, 0.0, None), fallback[1])
    return mean, var


def _filled(p, se, samples: MapSamples, par, p_uniform, how: str):
    """Stage 3's values and ``filled`` mask (see the module docstring): an unsure pixel's value
    is its own and its prior's (the neighbourhood's, or the uniform fit's with the spread of
    the sure pixels) weighted by their inverse variances."""
    p, filled = p.copy(), np.zeros(p.shape, bool)
    for name, cols in _fill_groups(par).items():
        unsure = (se[:, cols] > SURE[name]).any(1)
        if not unsure.any() or unsure.all():
            continue
        for c in cols:
            spread = float(np.var(p[~unsure, c])) + PRIOR_FLOOR ** 2
            if how == "uniform":
                mean, var = np.full(len(p), p_uniform[c]), np.full(len(p), spread)
            else:
                mean, var = fill(p[:, c], (~unsure).astype(float), samples.shape, samples.index,
                                 (p_uniform[c], spread))
                var = var + PRIOR_FLOOR ** 2
            w_own, w_prior = 1.0 / np.maximum(se[:, c], 1e-6) ** 2, 1.0 / var
            value = (w_own * p[:, c] + w_prior * mean) / (w_own + w_prior)
            p[unsure, c] = value[unsure]
            filled[unsure, c] = True
    return p, filled


def _derived(p, cov, par, samples: MapSamples) -> dict:
    """F0 and the diffuse colour per pixel with standard errors (their Jacobians in the parameters)."""
    import jax.numpy as jnp

    def shade(q):
        f0, diffuse, _ = par.shading(q)
        return jnp.concatenate([f0, diffuse])

    jac = np.asarray(jax.vmap(jax.jacfwd(shade))(jnp.asarray(p, jnp.float32)), np.float64)      # (B, 6, P)
    values = np.asarray(jax.vmap(shade)(jnp.asarray(p, jnp.float32)), np.float64)
    var = np.einsum("bij,bjk,bik->bi", jac, cov, jac)
    se = np.minimum(np.sqrt(np.clip(var, 0.0, None)), SE_CAP)
    se = np.where(np.isfinite(se), se, SE_CAP)      # unknown (a parameter no sample sees): as unsure as any
    return {"f0": (_image(samples, values[:, :3]), _image(samples, se[:, :3])),
            "diffuse": (_image(samples, values[:, 3:]), _image(samples, se[:, 3:]))}

