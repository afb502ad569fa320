"""The fitting API: :func:`fit` one image, :func:`fit_batch` many."""

from __future__ import annotations

import contextlib
import dataclasses
import time
from typing import Any

import jax
import numpy as np

from ..aot import padded_size
from ..errors import InputError
from ..imageio import Image
from ..result import FitFailure, FitResult, Stop
from ..scene import Scene
from .diagnosis import MODEL_ERROR_FACTOR, judge_fit, relative, workflow_hint
from .options import Options
from .pipeline import NON_FINITE, first_samples, solve, solve_batch, to_result
from .samples import coarse, image_samples, rgb_pixels, scene_samples
from .schedule import Lanes, chunk_size, in_threads, pad_samples, serial_blas

__all__ = ["diagnosed", "fit", "fit_batch"]


@serial_blas
def fit(image, scene: Scene, *, model: str = "metallic", geometry: str = "schlick-ggx",
        mask=None, scale: str = "none", loss: str = "linear", max_steps: int = 256,
        rtol: float = 1e-4, atol: float = 1e-5, dtype: str = "float32", fresnel: str = "schlick",
        supersample: int = 1, normals=None, depth=None, hold=None) -> FitResult:
    """Recover a material from an image of the scene's sphere (or of any surface whose
    ``normals`` are known).

    Parameters
    ----------
    image
        An :class:`~pbrfit.imageio.Image` from :func:`~pbrfit.imageio.read_image` (its clipped
        channels are left out, each pixel's other channels fitted) or an array ``(height, width,
        3)`` of **linear** radiance (where a channel piles up at exactly its maximum, as a clipped
        image's does, those channels are left out as clipped, with a warning:
        :func:`~pbrfit.fitting.samples.clipped_plateau`). The result's ``n_pixels`` counts the
        pixels with at least one channel fitted, ``n_clipped`` those with at least one clipped.
    scene
        The camera, sphere and lights the image was taken with.
    model
        ``"metallic"`` (albedo, metallic, roughness) or ``"specular"`` (F0, diffuse albedo,
        roughness).
    geometry
        ``"schlick-ggx"`` (the lecture's, default) or ``"smith-ggx"``.
    mask
        Optional boolean ``(height, width)`` array; False pixels are left out.
    scale
        Camera unknowns to solve for: ``"none"`` (the scene's lights and exposure are exact),
        ``"exposure"`` (one unknown factor) or ``"white-balance"`` (one per channel).
    loss
        ``"linear"`` least squares, or the robust ``"huber"`` / ``"cauchy"`` (iteratively
        reweighted) against outliers such as interreflections and dust.
    max_steps, rtol, atol
        Levenberg-Marquardt step limit and tolerances (RMS norm, on the parameters and on the
        residuals in units of the image's mean).
    dtype
        ``"float32"`` (default) or ``"float64"``, which needs JAX's 64-bit mode
        (``JAX_ENABLE_X64=1``). Float32 is enough for the sharpest highlights of the fit's
        roughness range (GGX's peak is summed from ``sin^2`` of the half vector:
        :func:`pbrfit.brdf.ndf_ggx`): the two agree to 1e-6 in roughness at 0.05 under noise.
    fresnel
        ``"schlick"`` (the lecture's, default), ``"f82"`` (F0 and Hoffman's F82 tint, RGB each)
        or ``"conductor"`` (the exact Fresnel of a complex index ``eta + i k`` per channel; the
        result's F0 is theirs); the latter two in the specular workflow.
    supersample
        Rays per pixel side: each pixel is rendered as the mean of ``S x S`` rays over its
        square (what a camera's pixel records: its area average), for highlights only a few
        pixels wide (GGX alpha about 0.05 on a sphere a few dozen pixels across), where a
        pixel-centre render differs from the image by several percent. Costs ``S^2`` times
        the samples; 1 (default) renders pixel centres.
    normals, depth
        A known surface instead of the sphere: an ``(H, W, 3)`` array of unit normals in
        camera coordinates (x right, y up, z towards the camera; zero or non-finite where
        there is none) or a :class:`~pbrfit.normals.NormalMap`, and optionally the world z of
        each pixel's surface point (for point lights; default 0, see :mod:`pbrfit.normals`).
    hold
        Parameters you know, held at their values and not fitted: ``{name: value}``, a name of
        the workflow's parameters (``"metallic"``, ``"roughness"``, ``"albedo_r"``, ...) or an
        RGB group (``"albedo"``, ``"f0"``, ``"diffuse"``: one value or three). A held
        parameter has no standard error; the others' are taken with it held. ``{"metallic":
        0}`` fits a dielectric in the metallic workflow, whose F0 is then 0.04.
    """
    started = time.perf_counter()
    options = Options(model, geometry, scale, loss, max_steps, rtol, atol, dtype, fresnel=fresnel,
                      supersample=supersample, hold=hold or {})
    seen = scene_samples(scene, options.dtype, options.supersample, normals, depth)
    samples = image_samples(image, scene, mask, options.dtype, seen)
    stops = stops_below(samples, options.scale)
    if stops:       # the scene's exposure moved to the image's, by whole stops (exact), and the result's back
        camera = dataclasses.replace(scene.camera, exposure=scene.camera.exposure - stops)
        seen = scene_samples(dataclasses.replace(scene, camera=camera), options.dtype, options.supersample, normals,
                             depth)
        samples = samples._replace(incidence=seen.incidence)
    sol = solve(samples.target, samples.weight, samples.incidence, coarse(len(samples.target)), options)
    result = to_result(sol, options, n_clipped=samples.n_clipped, seconds=time.perf_counter() - started,
                       incidence=samples.incidence)
    if stops:
        result = _exposure_moved(result, 2.0 ** -stops)
    return diagnosed(result, sol.residual, samples, seen, image, mask, sol.weight, options)


#: An image darker than a white sphere under its lights by more than this many stops (a
#: million times) is beyond what the solver's float32 sums hold in the units of its mean (the
#: render's squares, a million times the image's, overflow: ``np.linalg.LinAlgError`` from red
#: plastic at 1e-9 of its render, exit 1): under a fitted exposure the scene's exposure is moved
#: to it by whole stops first (and the fitted one back), under the scene's own it is refused.
DARK_STOPS = 20
#: The most stops the scene's exposure is moved (a camera's exposure is refused beyond 64).
MOVABLE_STOPS = 60


def stops_below(samples, scale: str) -> int:
    """The whole stops by which an image's samples are darker than a white Lambertian sphere
    under their lights, where more than :data:`DARK_STOPS` and the exposure is fitted (0 when not
    as dark); refused under ``scale="none"``, naming how far."""
    every = slice(None, None, max(1, len(samples.target) // 1024))    # (2^20 apart: a thousand samples say it)
    inc = samples.incidence
    white = np.einsum("nl,nlc->nc", inc.n_dot_l[every], inc.radiance[every])
    image, render = float(np.mean(samples.target[every], dtype=np.float64)), float(np.mean(white)) / np.pi
    if not (image > 0 and render > 0) or np.log2(image / render) >= -DARK_STOPS:
        return 0
    stops = int(round(-np.log2(image / render)))
    if scale == "none" or stops > MOVABLE_STOPS:
        raise InputError(f"the image is {render / image:.3g} times darker than a white sphere under these lights "
                         f"(its mean {image:.3g}), beyond what float32 fits; check camera.exposure "
                         "(in stops, 2**exposure) and the lights' intensities, or fit the exposure (--scale exposure; "
                         "scale='exposure' from Python)")
    return stops


def _exposure_moved(result: FitResult, factor: float) -> FitResult:
    """``result`` of a scene whose exposure was moved by ``factor`` (a power of two), its
    fitted exposure (and the standard error of it) in the scene's own."""
    stderr = dict(result.stderr)
    if stderr.get("exposure") is not None:
        stderr["exposure"] = stderr["exposure"] * factor
    return dataclasses.replace(result, exposure=result.exposure * factor, stderr=stderr)


#: An image fitted under the scene's exposure (``scale="none"``) that a fitted exposure explains
#: with at most this share of the sum of squares, down to its noise (within
#: :data:`~pbrfit.fitting.diagnosis.MODEL_ERROR_FACTOR`; sRGB gold read as linear, or a mirror
#: reflecting its room, fit closer under an exposure too, but not to their noise: their causes
#: are others), and at least :data:`EXPOSURE_STOPS` stops from 1, is said to be that much
#: brighter or darker than its lights predict: red plastic rendered twice too bright ended "not
#: converged" at roughness 0.03 (a relative RMS of 2.4, worse than a black render) and was called
#: "9.2 times darker" (the scale of that broken render); half as bright, it was "converged" at
#: roughness 0.50 for 0.4 with nothing said but its residual of 4 times the noise. Looked at only
#: where the fit is poor or beyond :data:`~pbrfit.fitting.diagnosis.MODEL_ERROR_FACTOR` times the
#: noise (it costs a fit).
EXPOSURE_EXPLAINS, EXPOSURE_STOPS = 0.5, 0.1
#: The relative RMS residual under which an image with no noise to measure counts as explained.
EXACT = 1e-3


def diagnosed(result: FitResult, residual, samples, seen, image, mask, weight=None, options=None) -> FitResult:
    """``result``, marked as a poor fit (with its likely cause) when its residual is beyond
    what the image's own noise allows (:mod:`pbrfit.fitting.diagnosis`), whether or not its
    solver converged (wrong lights are where a solver wanders), and with its residual against
    that noise (``noise_ratio``). The residual is weighed by the fit's final ``weight`` (a
    robust loss's, which leaves its outliers out of the judgement as out of the fit; the
    samples' own when None). With the fit's ``options`` (a fit under the scene's exposure), an
    exposure that explains the image (:data:`EXPOSURE_EXPLAINS`) is named: the cause of a poor
    fit, or a warning."""
    m = len(samples.target)
    residual = residual[:m]
    weight = samples.weight if weight is None else np.asarray(weight)[:m]
    pixels = image.pixels if isinstance(image, Image) else rgb_pixels(image)
    usable = seen.geometry.mask.copy()
    if mask is not None:
        usable &= np.asarray(mask, bool)
    if isinstance(image, Image):
        usable &= image.usable

    def normal():
        return np.asarray(seen.geometry.normal).reshape(-1, 3)[np.flatnonzero(seen.geometry.mask)]

    def judge(res, w):
        return judge_fit(res, samples.target, w, [pixels], [usable], normal, n_clipped=samples.n_clipped,
                         encoding=getattr(image, "encoding", None))

    cause, ratio = judge(residual, weight)
    result = dataclasses.replace(result, noise_ratio=ratio)
    if options is not None and options.scale == "none" and (cause is not None or (ratio or 0) > MODEL_ERROR_FACTOR):
        exposure = _exposure_explains(residual, weight, samples, options, judge)
        if exposure is not None and cause is not None:
            cause = f"relative RMS residual {relative(residual, samples.target, weight):.3f}: {exposure}"
        elif exposure is not None:
            said = exposure + workflow_hint(result.material)
            result = dataclasses.replace(result, warnings=result.warnings + (said,))
    return result if cause is None else result.diagnosed(cause + workflow_hint(result.material))


def _exposure_explains(residual, weight, samples, options: Options, judge) -> str | None:
    """The sentence saying how much brighter or darker than its lights predict an image is,
    where a fit of its exposure explains it (:data:`EXPOSURE_EXPLAINS`), else None."""
    with_exposure = dataclasses.replace(options, scale="exposure")
    sol = solve(samples.target, samples.weight, samples.incidence, coarse(len(samples.target)), with_exposure)
    m = len(samples.target)
    w = np.asarray(sol.weight)[:m]
    k = with_exposure.camera_scale.report(sol.k)[0]
    rel, rel_k = relative(residual, samples.target, weight), relative(sol.residual[:m], samples.target, w)
    if not (sol.result == Stop.CONVERGED and k and abs(np.log2(k)) >= EXPOSURE_STOPS
            and rel_k**2 <= EXPOSURE_EXPLAINS * rel**2):
        return None
    cause, ratio = judge(sol.residual[:m], w)
    # it must explain the image to its noise (an image without measurable noise, a render: almost exactly)
    if cause is not None or (rel_k > EXACT if ratio is None else ratio > MODEL_ERROR_FACTOR):
        return None
    how = f"{k:.3g} times brighter" if k > 1 else f"{1 / k:.3g} times darker"
    return (f"the image is {how} than these lights predict: with the exposure fitted (--scale exposure; "
            f"scale='exposure' from Python) the relative RMS residual is {rel_k:.3g} where this fit's is {rel:.3g} "
            f"(exposure {k:.3g}, {np.log2(k):+.2f} stops); check camera.exposure (in stops, 2**exposure) and the "
            "lights' intensities")


@serial_blas
def fit_batch(images, scenes, *, model: str = "metallic", geometry: str = "schlick-ggx",
              masks=None, scale: str = "none", loss: str = "linear", max_steps: int = 256,
              rtol: float = 1e-4, atol: float = 1e-5, chunk_size: int = 256,
              memory_budget: float = 512e6, devices=None, dtype: str = "float32",
              threads: int | None = None, fresnel: str = "schlick", supersample: int = 1, normals=None,
              depth=None, hold=None) -> list:
    """:func:`fit` over many images at once: vmapped, sharded over ``devices`` (all of JAX's
    devices by default, every host's in a multi-host run) with :mod:`jax.sharding`, in chunks
    so that memory stays bounded for any number of images.

    ``images`` is a sequence of images (arrays or :class:`~pbrfit.imageio.Image`) or one array
    ``(B, H, W, 3)``; ``scenes`` one :class:`~pbrfit.scene.Scene` for all or one per image;
    ``masks`` None or one per image. Returns one entry per image, in order: a
    :class:`~pbrfit.result.FitResult` (check ``converged``) or a
    :class:`~pbrfit.result.FitFailure` for an image that cannot be fitted -- one bad image
    never fails the others. The results are :func:`fit`'s image by image. Images with the
    same number of lights share one compiled solver (sample counts are padded up to one of
    eight sizes per octave, at least 256: :func:`pbrfit.aot.padded_size`). ``chunk_size``
    bounds the images held prepared at once, and ``memory_budget`` (bytes) lowers it for large
    images. Each chunk is solved in the lanes of
    :mod:`pbrfit.fitting.schedule`, split between ``threads`` lane schedulers (2 by default;
    1 in a multi-host run, whose processes must issue their programs in the same order).
    ``normals`` and ``depth`` are :func:`fit`'s known surface: None (the sphere), one for all
    images, or a list of one per image (None in it: that image's sphere); ``hold`` is
    :func:`fit`'s, for every image.
    """
    options = Options(model, geometry, scale, loss, max_steps, rtol, atol, dtype, fresnel=fresnel,
                      supersample=supersample, hold=hold or {})
    images = list(images)
    n = len(images)
    scenes = list(scenes) if isinstance(scenes, (list, tuple)) else [scenes] * n
    if len(scenes) != n:
        raise InputError(f"fit_batch got {n} images but {len(scenes)} scenes; pass one scene for all images "
                         "or one per image")
    masks = [None] * n if masks is None else list(masks)
    if len(masks) != n:
        raise InputError(f"fit_batch got {n} images but {len(masks)} masks; pass one mask per image (None: "
                         "no mask)")
    surfaces = []
    for name, given in (("normals", normals), ("depth", depth)):
        each = list(given) if type(given) in (list, tuple) else [given] * n     # (a NormalMap is a tuple too)
        if len(each) != n:
            raise InputError(f"fit_batch got {n} images but {len(each)} {name}; pass one {name} map for all "
                             "images or one per image")
        surfaces.append(each)
    devices = list(jax.devices() if devices is None else devices)
    lanes = Lanes.over(devices)
    workers = (1 if jax.process_count() > 1 else 2) if threads is None else int(threads)
    if workers < 1:
        raise InputError(f"fit_batch got threads={threads}; pass 1 or more (or None for the default)")
    out: list = [None] * n
    groups: dict[int, list] = {}
    seen: dict[tuple, Any] = {}    # one scene (and surface) for many images: its samples computed once
    key = [(id(scenes[i]), id(surfaces[0][i]), id(surfaces[1][i])) for i in range(n)]
    for i in range(n):
        try:
            if key[i] not in seen:
                seen[key[i]] = scene_samples(scenes[i], options.dtype, options.supersample, surfaces[0][i],
                                             surfaces[1][i])
            samples = image_samples(images[i], scenes[i], masks[i], options.dtype, seen[key[i]])
            if stops_below(samples, options.scale):     # fitted alone: fit() moves its scene's exposure to it
                out[i] = fit(images[i], scenes[i], model=model, geometry=geometry, mask=masks[i], scale=scale,
                             loss=loss, max_steps=max_steps, rtol=rtol, atol=atol, dtype=dtype, fresnel=fresnel,
                             supersample=supersample, normals=surfaces[0][i], depth=surfaces[1][i], hold=hold)
                continue
        except InputError as e:
            out[i] = FitFailure(str(e))
            continue
        groups.setdefault(samples.incidence.n_dot_l.shape[-1], []).append((i, samples))
    check = {i: (seen[key[i]], images[i], masks[i]) for items in groups.values() for i, _ in items}
    for items in groups.values():
        n_samples = padded_size(max(len(s.target) for _, s in items))
        size = min(chunk_size, _chunk_limit(n_samples, options, memory_budget), len(items))
        for first in range(0, len(items), size):
            chunk = items[first:first + size]
            t0 = time.perf_counter()
            lane_count = min(-(-size // workers), lanes.count)

            def run(part):
                with jax.default_device(devices[0]) if len(devices) == 1 else contextlib.nullcontext():
                    batch = pad_samples([(s.target, s.weight, s.incidence) for _, s in part], n_samples, lane_count)
                    solved = solve_batch(*batch, coarse(n_samples), options, lanes)[:len(part)]
                return [(i, _result(sol, s, options, check[i])) for (i, s), sol in zip(part, solved)]

            done = in_threads(chunk, workers, run)
            seconds = (time.perf_counter() - t0) / len(chunk)
            for i, result in done:
                out[i] = dataclasses.replace(result, seconds=seconds) if isinstance(result, FitResult) else result
    return out


def _chunk_limit(n_samples: int, options: Options, budget: float) -> int:
    return chunk_size(n_samples, options.parametrisation.size, budget)


def _result(sol, samples, options: Options, check):
    """One element of a batch: its solution cut back to its own samples, as a result."""
    if not np.all(np.isfinite(sol.p)):
        return FitFailure(NON_FINITE)
    sol = first_samples(sol, len(samples.target))
    seen, image, mask = check
    result = to_result(sol, options, n_clipped=samples.n_clipped, seconds=0.0, incidence=samples.incidence)
    return diagnosed(result, sol.residual, samples, seen, image, mask, sol.weight, options)
