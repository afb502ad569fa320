"""One material fitted to all images of a photograph dataset jointly, and its held-out error.

Every usable pixel is fitted: the sphere's pixels in the mask within ``edge``
(default 0.95) of the radius from the centre, each channel that is not clipped (a pixel's
clipped channel is left out, its others fitted) (farther out the normals, more than 72 degrees
from the view, are the least certain). ``max_samples`` subsamples on request, keeping every
pixel near a specular peak (:func:`_subsample`). Held-out images are predicted on every such
pixel by the renderer (:func:`pbrfit.shading.radiance_at`), beside two references fitted on
the same training samples: a Lambertian sphere, and the best isotropic BRDF
(:mod:`pbrfit.photos.limit`).

Under an unknown exposure (or white balance) the specular workflow's F0 and diffuse colour
can trade against the camera scale: only the Fresnel term's rise at grazing angles tells them
apart, and a fit walks along that valley into a bound. So the scale is set first by the
metallic workflow, whose dielectric F0 is the fixed 0.04, and the specular workflow is then
fitted with that scale known (the result says so). ``model="auto"`` fits both and keeps the
one that predicts the held-out images better (without held-out images: the lower BIC).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, NamedTuple

import numpy as np

from ..choices import MODELS, check
from ..errors import InputError
from ..fitting import Options, check_finite, check_lit, check_usable, solve, to_result
from ..fitting.diagnosis import judge_fit, noise_ratio, weighted_squares
from ..fitting.schedule import serial_blas
from ..fitting.uncertainty import TRADE_OFF_SE
from ..geometry import Incidence, incidence_views, pixel_geometry, surface_geometry, views_lights
from ..result import FitResult
from ..shading import radiance_at
from .layouts import Dataset
from .limit import fit_binned
from .refine import MAX_TOTAL, refine_sphere, sphere_in_pixels

__all__ = ["DatasetSamples", "dataset_samples", "fit_dataset", "fitted_pixels", "lambertian",
           "relative_rms", "split_views"]

#: Samples brighter than this quantile of their image are all kept by ``max_samples``.
PEAK_QUANTILE = 0.9
#: How much better the specular workflow must predict held-out images to be chosen over the
#: metallic one (relative).
SIMPLER_WINS = 0.01
#: The profile start looks at about this many samples (the brightest among them).
START_SAMPLES = 4096


class DatasetSamples(NamedTuple):
    """Flat samples over (view, pixel): ``target`` ``(N, 3)``, ``weight`` ``(N, 3)`` per channel
    (0 for a clipped channel; a subsample's weight counts the pixels it stands for), ``incidence`` of
    ``(N, L)``, the surface's ``normal`` and world ``position`` ``(N, 3)`` there, and per view
    its name, its slice of the samples and its clipped pixels (those with a clipped channel, of
    all its pixels, not only the subsample's); ``view`` ``(N, 3)`` the
    directions towards a pinhole camera (None: orthographic, ``(0, 0, 1)``)."""

    target: np.ndarray
    weight: np.ndarray
    incidence: Incidence
    normal: np.ndarray
    views: tuple[str, ...]
    slices: tuple[slice, ...]
    clipped: tuple[int, ...]
    position: np.ndarray | None = None
    view: np.ndarray | None = None


@serial_blas
def fit_dataset(dataset: Dataset, *, model: str = "auto", geometry: str = "schlick-ggx",
                scale: str = "exposure", loss: str = "huber", holdout: float = 0.0, seed: int = 0,
                edge: float = 0.95, max_samples: int | None = None, max_steps: int = 256, rtol: float = 1e-4,
                atol: float = 1e-5, dtype: str = "float32", refine: bool = True,
                fresnel: str = "schlick", hold=None) -> FitResult:
    """Fit one material to all images of ``dataset`` jointly.

    ``model``: ``"auto"`` (both workflows, the better kept; the result's ``model_choice``
    says which and why), ``"metallic"`` or ``"specular"``. ``scale``: camera unknowns
    (``"exposure"`` by default: photographs rarely know their lights' absolute intensity;
    ``"white-balance"`` adds one factor per channel; ``"none"`` trusts the lights). ``loss``:
    ``"huber"`` by default, robust to interreflections, dust and misregistered edges;
    ``"linear"`` or ``"cauchy"``. ``holdout``: the fraction of images left out of the fit
    (chosen with ``seed``) and predicted instead; the result's ``holdout`` then reports the
    relative RMS error on every usable pixel of them, beside a Lambertian fit's and the best
    isotropic BRDF's. ``max_samples``: at most this many training samples (None: all).
    ``max_steps``, ``rtol``, ``atol``, ``dtype``: as for :func:`pbrfit.fitting.fit`. ``refine``:
    when the dataset did not give the sphere (it was found from the mask or the images), refine
    its centre and radius by the images first (:mod:`pbrfit.photos.refine`); the result's
    ``sphere_px`` then holds them. ``fresnel``: as for :func:`pbrfit.fitting.fit` (a curve other
    than Schlick's fits the specular workflow: ``"auto"`` then means ``"specular"``; the
    metallic fits the camera scale comes from keep Schlick's). ``hold``: parameters held at known
    values, as for :func:`pbrfit.fitting.fit` (names of one workflow: ``model`` is then not
    ``"auto"``; the metallic fit a specular one takes its camera scale from holds none).
    """
    started = time.perf_counter()
    if model != "auto":
        check("model", model)
    n = len(dataset.views)
    if not 0.0 <= holdout < 1.0:
        raise InputError(f"--holdout must be in [0, 1), got {holdout:g}")
    if not 0.0 < edge <= 1.0:
        raise InputError(f"edge must be in (0, 1], got {edge:g}")
    if max_samples is not None and max_samples < 1000:
        raise InputError(f"--max-samples must be at least 1000, got {max_samples}")
    if holdout > 0 and n < 2:
        raise InputError("--holdout needs at least two images; add images or drop --holdout")
    train_ids, test = split_views(n, holdout, seed)
    if hold and model == "auto":
        raise InputError("--hold names the parameters of one workflow: pass --model metallic or --model specular "
                         "with it")
    base = dict(geometry=geometry, scale=scale, loss=loss, max_steps=max_steps, rtol=rtol, atol=atol, dtype=dtype,
                fresnel=fresnel, hold=hold or {})
    if fresnel != "schlick" and model == "auto":
        model = "specular"
    Options(model="metallic" if model == "auto" else model, **base)   # every option checked before the images are read
    train = dataset_samples(dataset, train_ids, edge, max_samples, dtype)
    check_usable(train.target, train.weight, "every image")
    start = _start_samples(train)
    held = dataset_samples(dataset, test, edge, None, dtype) if test else None
    refined = None
    candidates, caveats = {}, []
    if not dataset.sphere_given and refine and dataset.normals is None:
        # (for a specular fit, only the sphere and the camera scale come from it: it holds nothing)
        first = _fit_model("metallic", train, held, start, base if model != "specular" else {**base, "hold": {}}, None)
        scene = None
        if first.fit.converged:
            scene, moved = refine_sphere(dataset, train_ids, first.fit.material, first.fit.camera_scale, geometry)
            if moved > MAX_TOTAL:
                caveats.append(f"the images put the sphere {moved:.1f} px from the circle of the mask (its centre or "
                               f"radius), further than the {MAX_TOTAL:g} px a mask is off: it stays where the mask "
                               "puts it, and the images may disagree with it; check the mask (or the lights)")
        if scene is None:               # the sphere stays: this metallic fit is the candidate
            candidates["metallic"] = first
        else:
            dataset = dataclasses.replace(dataset, scene=scene)
            refined = [float(v) for v in sphere_in_pixels(dataset.scene)]
            train = dataset_samples(dataset, train_ids, edge, max_samples, dtype)
            held = dataset_samples(dataset, test, edge, None, dtype) if test else None
    for name in (MODELS if model == "auto" else (model,)):
        if name in candidates:
            continue
        candidates[name] = _fit_model(name, train, held, start, base, candidates.get("metallic"))
    if model != "auto":
        candidates = {model: candidates[model]}
    chosen, why = _choose(candidates, held is not None, model)
    result = candidates[chosen]
    extra = {"images": tuple(_image_rows(train, result.extra["train_sums"], "fit")), "holdout": None,
             "samples": _pixels(train.weight)}
    noise = _usable(dataset)        # (the sphere refined, if it was)
    if held is not None:
        refs = {key: _image_sums(held, pred - held.target) for key, pred in result.extra["references"].items()}
        extra["images"] += tuple(_image_rows(held, _image_sums(held, result.extra["held_residual"]), "held out",
                                             refs))
        extra["holdout"] = _holdout_report(held, result, holdout, seed, _noise_images(noise, test))
    if len(candidates) > 1 or model == "auto":
        extra["model_choice"] = {"chosen": chosen, "why": why,
                                 "candidates": {k: v.score for k, v in candidates.items()}}
    if refined is not None:
        extra["sphere_px"] = refined
    if dataset.left_out:
        extra["left_out"] = dict(dataset.left_out)
    cause, extra["noise_ratio"] = _diagnose(dataset, train_ids, train, result, _noise_images(noise, train_ids))
    return dataclasses.replace(result.fit, seconds=time.perf_counter() - started, warnings=result.fit.warnings
                               + tuple(caveats), **extra).diagnosed(cause)


def _diagnose(dataset: Dataset, view_ids, train: DatasetSamples, result, noise) -> tuple[str | None, float | None]:
    """``(cause, noise ratio)``: the likely cause when the fit does not explain its training
    images, else None (:mod:`pbrfit.fitting.diagnosis`), and its residual against the images'
    own noise (:func:`~pbrfit.fitting.diagnosis.noise_ratio`, weighed as the fit weighed it: a
    robust loss's outliers, dust or specks, left out; None where not measured). A fit whose
    solver did not converge is diagnosed too: wrong lights are where a solver wanders. The
    cause is judged on the residual as sampled, not as the robust loss (Huber by default)
    weighed it: the error of lights 5 degrees off sits in the few pixels of the highlights,
    which the loss sets aside as it does specks (2 % of the samples down-weighted below half
    in both), and weighed so it was no poor fit."""
    return judge_fit(result.extra["train_residual"], train.target, result.extra["train_weight"],
                     *noise, train.normal, as_sampled=train.weight,
                     n_clipped=int(sum(train.clipped)), encoding=dataset.views[view_ids[0]].image.encoding,
                     slices=train.slices, names=train.views,
                     encodings=[dataset.views[v].image.encoding if dataset.views[v].image.bits < 32 else None
                                for v in view_ids], normal_map=dataset.normals is not None)


def _usable(dataset: Dataset) -> tuple[list, list]:
    """The pixels of every view and where each is usable (on the sphere and the mask, not
    clipped), for the noise of :mod:`pbrfit.fitting.diagnosis`."""
    on = pixel_geometry(dataset.scene).mask
    if dataset.mask is not None:
        on = on & dataset.mask
    return [v.image.pixels for v in dataset.views], [on & ~v.image.clipped for v in dataset.views]


def _noise_images(noise: tuple[list, list], view_ids) -> tuple[list, list]:
    """:func:`_usable`'s pixels and masks of the views ``view_ids``."""
    return [noise[0][v] for v in view_ids], [noise[1][v] for v in view_ids]


class _Candidate(NamedTuple):
    fit: FitResult
    score: dict[str, float]
    extra: dict[str, Any]


def _fit_model(model, train, held, start, base, metallic) -> _Candidate:
    """One workflow's fit, its held-out prediction and its scores. The specular workflow under
    an unknown scale takes the scale of the metallic fit (see the module docstring)."""
    base = base if model == "specular" else {**base, "fresnel": "schlick"}
    options = Options(model, **base)
    target = train.target
    fixed_k = None
    if model == "specular" and options.scale != "none":
        if metallic is None:
            metallic = _fit_model("metallic", train, held, start, {**base, "hold": {}}, None)
        fixed_k = metallic.fit.camera_scale
        options = Options(model, **{**base, "scale": "none"})
        target = target / fixed_k
    sol = solve(target, train.weight, train.incidence, start, options, _narrower(options, metallic))
    if fixed_k is not None:         # the residuals of the images, not of the images divided by the scale taken
        sol = sol._replace(residual=sol.residual * fixed_k)
    # the pixels looked at: the clipped ones and those every channel of which is fitted, each standing for
    # the square of its weight (a subsample's weight is the square root of the pixels it stands for)
    whole = (train.weight > 0).all(-1)
    n_clipped = int(sum(train.clipped))
    fit = to_result(sol, options, n_clipped=n_clipped, seconds=0.0, incidence=train.incidence,
                    n_seen=n_clipped + int(round(float(np.square(train.weight[whole, 0], dtype=np.float64).sum()))))
    k = sol.k if fixed_k is None else fixed_k
    if fixed_k is not None:
        exposure, wb = Options(model, **base).camera_scale.report(fixed_k)
        fit = dataclasses.replace(fit, exposure=exposure, white_balance=wb, scale_from="metallic fit",
                                  stderr={**fit.stderr, "exposure": None},
                                  warnings=fit.warnings + _inherited(metallic.fit))
    sums = _image_sums(train, sol.residual)
    n_res = int(sums.channels.sum())
    rss = float(sums.weighted.sum())
    n_par = options.parametrisation.size + Options(model, **base).camera_scale.size
    score = {"bic": n_res * math.log(max(rss, 1e-300) / max(n_res, 1)) + n_par * math.log(max(n_res, 1))}
    extra = {"train_residual": sol.residual, "train_weight": sol.weight, "train_sums": sums}
    if held is not None:
        pred = radiance_at(held.incidence, fit.material, fit.geometry) * k
        extra["held_residual"] = pred - held.target
        score["held_out_relative_rms"] = relative_rms(pred, held.target, held.weight)
        coef, _ = lambertian(train.target, train.weight, train.incidence)
        _, basis = lambertian(held.target, held.weight, held.incidence)
        limit = fit_binned(train.target, train.weight, train.incidence)
        extra["references"] = {"lambertian": basis * coef, "limit": limit.predict(held.incidence)}
    return _Candidate(fit, score, extra)


def _narrower(options: Options, metallic: _Candidate | None) -> np.ndarray | None:
    """The specular fit's start where the metallic fit is a point of it: that fit's F0, diffuse
    colour and roughness (under its camera scale, which the specular fit takes), unless a hold
    names a value of its own. The metallic workflow is the specular one with F0 tied to the albedo, so
    from there the cost can only go down; from the profile start the CSE 455 grey sphere's
    specular fit settled on F0 1 with no diffuse colour at all, a held-out error of 0.0645 (a
    Lambertian sphere's 0.0646) against the metallic fit's 0.0524. None: the profile start."""
    if metallic is None or options.layout != "specular" or not metallic.fit.converged or options.pinned[0].any():
        return None
    m = metallic.fit.material
    return np.array([*m.f0, *m.diffuse, m.roughness])


def _inherited(metallic: FitResult) -> tuple[str, ...]:
    """The warning a fit that took the metallic fit's camera scale inherits when the images
    leave that scale uncertain (a metal under an unknown exposure: only exposure x F0 is seen)."""
    e, se = metallic.exposure, metallic.stderr.get("exposure")
    if e and se is not None and se / e <= TRADE_OFF_SE:
        return ()
    spread = "unknown" if se is None else f"± {100 * se / e:.0f}%"
    return (f"the camera scale is the metallic fit's, which the images leave uncertain (exposure {e:.3g}, "
            f"{spread}): F0 and the diffuse colour are known only up to a common factor; give the lights' "
            "intensities and --scale none, or a sphere of known albedo",)


def _choose(candidates, have_holdout: bool, model: str) -> tuple[str, str]:
    if len(candidates) == 1:
        return next(iter(candidates)), f"--model {model}"
    key = "held_out_relative_rms" if have_holdout else "bic"
    scores = {k: v.score[key] for k, v in candidates.items()}
    # the specular workflow has two more parameters: it must predict better by more than
    # SIMPLER_WINS (held out), or lower the BIC, whose penalty already counts them
    better = (scores["specular"] < scores["metallic"] * (1 - SIMPLER_WINS) if have_holdout
              else scores["specular"] < scores["metallic"])
    best = "specular" if better else "metallic"
    what = "held-out relative RMS" if have_holdout else "BIC (no held-out images)"
    verdict = "lower" if better or scores["metallic"] <= scores["specular"] else "within 1% (the simpler kept)"
    return best, f"{verdict} {what}: " + ", ".join(f"{k} {v:.4g}" for k, v in scores.items())


def _holdout_report(held, result, fraction, seed, noise_images) -> dict:
    """The held-out figures: this fit's relative RMS error on every usable pixel of the held-out
    images, a Lambertian fit's and the best isotropic BRDF's, and this fit's error over the
    images' own noise (:func:`~pbrfit.fitting.diagnosis.noise_ratio`; ``noise_images`` their
    pixels and usable masks)."""
    refs = result.extra["references"]
    pred = result.extra["held_residual"] + held.target
    return {"fraction": fraction, "seed": seed, "test_images": list(held.views),
            "pixels": _pixels(held.weight),
            "relative_rms": relative_rms(pred, held.target, held.weight),
            "lambertian_relative_rms": relative_rms(refs["lambertian"], held.target, held.weight),
            "limit_relative_rms": relative_rms(refs["limit"], held.target, held.weight),
            "noise_ratio": noise_ratio(result.extra["held_residual"], held.weight, *noise_images, held.target)}


def fitted_pixels(dataset: Dataset, edge: float = 0.95, dtype: str = "float32"):
    """``(geometry, idx)``: the dataset's surface (the sphere, or its normal map) and the flat
    indices of the pixels a fit uses: on it, in the mask, and whose normal is within ``edge``
    of the view axis as the camera sees it (``|(n_x, n_y)| <= edge``: on a sphere, the distance
    from its centre in radii)."""
    geom = pixel_geometry(dataset.scene, dtype) if dataset.normals is None else surface_geometry(
        dataset.scene, dataset.normals, dataset.depth, dtype)
    keep = geom.mask & (np.hypot(geom.normal[..., 0], geom.normal[..., 1]) <= edge)
    if dataset.mask is not None:
        keep &= dataset.mask
    idx = np.flatnonzero(keep)
    if len(idx) == 0:
        raise InputError(f"no pixel of the surface is left to fit (check the mask, the sphere's position or "
                         f"the normal map, and --edge {edge:g}: a pixel is kept where |(n_x, n_y)| <= edge)")
    return geom, idx


def split_views(n: int, holdout: float, seed: int) -> tuple[list[int], list[int]]:
    """The training and held-out images of :func:`fit_dataset`'s choice: ``round(holdout * n)``
    of the ``n`` images (at least one, at most ``n - 1``) drawn by ``seed``."""
    if holdout <= 0 or n < 2:
        return list(range(n)), []
    n_test = min(max(1, round(holdout * n)), n - 1)
    test = sorted(np.random.default_rng(seed).permutation(n)[:n_test].tolist())
    return [i for i in range(n) if i not in test], test


def dataset_samples(dataset: Dataset, view_ids, edge: float = 0.95, max_samples: int | None = None,
                    dtype: str = "float32") -> DatasetSamples:
    """The :class:`DatasetSamples` of the views ``view_ids``: every usable pixel, or with
    ``max_samples`` a subsample that keeps each image's brightest pixels. The incidence of all
    views comes from one program call (:func:`~pbrfit.geometry.incidence_views`) and the
    pixels are copied once, into the arrays returned (a call and copies per view took 0.24 s
    of a dense fit's 96 images)."""
    scene = dataset.scene
    geom, idx = fitted_pixels(dataset, edge, dtype)
    normal, position = geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx]
    view_dir = None if geom.view is None else geom.view.reshape(-1, 3)[idx]     # a pinhole camera's
    views = [dataset.views[v] for v in view_ids]
    per_view = None if max_samples is None else max(1, max_samples // len(view_ids))
    picks, clipped = [], []         # each view's rows of idx (None: all) and their weights
    for view in views:
        c = np.take(view.image.clipped_channels.reshape(-1, 3), idx, axis=0)
        w = (~c).astype(np.float32)
        rows = None
        if per_view is not None and per_view < len(idx):
            t = np.take(view.image.pixels.reshape(-1, 3), idx, axis=0)
            check_finite(t, np.ones(len(idx), bool), f"image {view.name}")
            rows, w = _subsample(t, w, per_view)
        picks.append((rows, w))
        clipped.append(int(c.any(-1).sum()))
    counts = [len(idx) if rows is None else len(rows) for rows, _ in picks]
    ends = np.cumsum(counts)
    slices = tuple(slice(int(e - n), int(e)) for e, n in zip(ends, counts))
    target = np.empty((int(ends[-1]), 3), np.result_type(*(view.image.pixels for view in views)))
    for view, (rows, _), sl in zip(views, picks, slices):
        np.take(view.image.pixels.reshape(-1, 3), idx if rows is None else idx[rows], axis=0, out=target[sl])
        if rows is None:
            check_finite(target[sl], np.ones(len(idx), bool), f"image {view.name}")
    lights = views_lights(scene, [view.lights for view in views], dtype)
    every = all(rows is None for rows, _ in picks)
    inc = incidence_views(normal, position, lights, view_dir, None if every else [rows for rows, _ in picks])
    for v, view in enumerate(views):
        check_lit(Incidence(*(x[v, :counts[v]] for x in inc)), np.ones(counts[v]), lights.power[v],
                  f"{dataset.source}: no light of {view.name} reaches a visible pixel of the sphere (each is "
                  "behind it or has zero power): nothing to fit; fix its lights or leave the image out")
    if every:       # (V, N, L) as the samples' (V N, L)
        inc = Incidence(*(x.reshape((-1,) + x.shape[2:]) for x in inc))

        def per_sample(x):      # the points' values for every view's samples
            return None if x is None else np.tile(x, (len(views), 1))
    else:
        inc = Incidence(*(np.concatenate([x[v, :n] for v, n in enumerate(counts)]) for x in inc))
        rows = np.concatenate([rows for rows, _ in picks])

        def per_sample(x):
            return None if x is None else x[rows]
    weight = np.concatenate([w for _, w in picks])
    names = tuple(view.name for view in views)
    return DatasetSamples(target, weight, inc, per_sample(normal), names, slices, tuple(clipped),
                          per_sample(position), per_sample(view_dir))


def _subsample(target, weight, count):
    """Rows of one image's samples, about ``count`` of them: its brightest pixels (where the
    specular peaks are; those above the :data:`PEAK_QUANTILE` of brightness, at most half of
    ``count``), and a regular subset of the rest whose weights stand for the pixels between
    them (a weight multiplies a residual, so ``sqrt`` of the pixels each stands for)."""
    brightness = _brightness(target, weight)
    n_peak = min(count // 2, int(np.ceil((1 - PEAK_QUANTILE) * _pixels(weight))))
    ranked = np.argsort(brightness)
    peak = np.zeros(len(target), bool)
    peak[ranked[len(ranked) - n_peak:]] = True
    rest = np.flatnonzero(~peak)
    step = max(1, math.ceil(len(rest) / max(count - n_peak, 1)))
    rows = np.concatenate([np.flatnonzero(peak), rest[::step]])
    w = weight[rows].astype(np.float32)
    w[n_peak:] *= np.float32(math.sqrt(step))
    order = np.argsort(rows)
    return rows[order], w[order]


def _brightness(target, weight):
    """Each sample's mean over the colour channels, -inf where no channel's weight ``(N, 3)`` is
    above 0, in the target's dtype (NumPy's mean over a last axis of 3 took 46 ms of 1.57 M samples;
    a matrix-vector product takes 4)."""
    return np.where(weight @ np.ones(3, weight.dtype) > 0, target @ np.full(3, 1 / 3, target.dtype),
                    target.dtype.type(-np.inf))


def _pixels(weight) -> int:
    """The pixels with at least one channel of ``weight`` ``(N, 3)`` fitted."""
    return int(np.count_nonzero(weight @ np.ones(3, weight.dtype)))


def _start_samples(train: DatasetSamples) -> np.ndarray:
    """Where the profile start looks: a regular subset of the samples and the brightest ones
    (a shiny sphere's highlights are a few pixels wide: a regular subset alone misses them)."""
    n = len(train.target)
    brightness = _brightness(train.target, train.weight)
    count = min(START_SAMPLES // 4, n)
    brightest = np.argpartition(brightness, n - count)[n - count:]
    grid = np.arange(0, n, max(1, n // (START_SAMPLES - len(brightest))))
    return np.unique(np.concatenate([grid, brightest]))


def lambertian(target, valid, inc):
    """The baseline: Lambertian shading with a free RGB scale (albedo x exposure), in closed
    form, weighted by ``valid`` ``(N, 3)`` per channel. Returns the scale ``(3,)`` and the basis
    ``(N, 3)`` it multiplies."""
    basis = np.sum(np.asarray(inc.radiance) * np.asarray(inc.n_dot_l)[..., None], axis=-2) / np.pi
    w = np.square(np.asarray(valid, np.float64))
    return np.sum(w * basis * target, 0) / np.maximum(np.sum(w * basis * basis, 0), 1e-30), basis


def relative_rms(pred, target, valid) -> float:
    """``sqrt(sum (pred - target)^2 / sum target^2)`` over the channels of nonzero ``valid``
    ``(N, 3)``, or the pixels of nonzero ``valid`` ``(N,)`` (the maps'), weighted by ``valid^2``."""
    w = np.square(np.asarray(valid, np.float64))
    w = w[:, None] if w.ndim == 1 else w
    den = float(np.sum(np.square(target) * w))
    return float(np.sqrt(np.sum(np.square(pred - target) * w) / den)) if den > 0 else float("nan")


class _Sums(NamedTuple):
    """Sums over each image's samples (float64, one entry per image), for its report row."""
    count: np.ndarray       # used samples (a channel's weight > 0)
    channels: np.ndarray    # used channels (weight > 0)
    used: np.ndarray        # residual^2 over them
    weighted: np.ndarray    # weight^2 residual^2
    target: np.ndarray      # weight^2 target^2


def _image_sums(samples: DatasetSamples, residual) -> _Sums:
    """The :class:`_Sums` of ``residual`` ``(N, 3)`` over each image's slice of ``samples``
    (:func:`~pbrfit.fitting.diagnosis.weighted_squares`; each image's einsum over float64
    copies took 30-46 ms of a dense fit's report)."""
    used = (samples.weight > 0).astype(np.float64)
    w2 = np.square(samples.weight, dtype=np.float64)
    weighted = weighted_squares(residual, w2, samples.slices)
    same = np.array_equal(used, w2)     # weights of 0 and 1: one sum serves both
    per_pixel = used @ np.ones(3)
    count = np.array([np.count_nonzero(per_pixel[sl]) for sl in samples.slices], np.float64)
    channels = np.array([per_pixel[sl].sum() for sl in samples.slices], np.float64)
    return _Sums(count, channels, weighted if same else weighted_squares(residual, used, samples.slices), weighted,
                 weighted_squares(samples.target, w2, samples.slices))


def _image_rows(samples: DatasetSamples, sums: _Sums, role, references=None) -> list[dict[str, Any]]:
    """One row per image: its pixels (with a channel fitted), clipped pixels (with a channel
    clipped), RMS residual (over the channels fitted) and relative RMS residual (as
    :func:`relative_rms`), from its :class:`_Sums` (and each reference's relative RMS)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        rms = np.sqrt(sums.used / sums.channels)
        columns = {"relative_rms": np.where(sums.target > 0, np.sqrt(sums.weighted / sums.target), np.nan)}
        for key, ref in (references or {}).items():
            columns[f"{key}_relative_rms"] = np.where(ref.target > 0, np.sqrt(ref.weighted / ref.target), np.nan)
    return [{"file": name, "role": role, "pixels": int(sums.count[k]), "clipped": n_clipped,
             "rms": float(rms[k]) if sums.count[k] else None,
             **{c: float(v[k]) if np.isfinite(v[k]) else None for c, v in columns.items()}}   # (None: a black image)
            for k, (name, n_clipped) in enumerate(zip(samples.views, samples.clipped))]
