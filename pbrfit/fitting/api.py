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
from ..result import FitFailure, FitResult
from ..scene import Scene
from .diagnosis import judge_fit, workflow_hint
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
    sol = solve(samples.target, samples.weight, samples.incidence, coarse(len(samples.target)), options)
    result = to_result(sol, options, n_clipped=samples.n_clipped, seconds=time.perf_counter() - started,
                       incidence=samples.incidence)
    return diagnosed(result, sol.residual, samples, seen, image, mask, sol.weight)


def diagnosed(result: FitResult, residual, samples, seen, image, mask, weight=None) -> FitResult:
    """``result``, marked as a poor fit (with its likely cause) when its residual is beyond
    what the image's own noise allows (:mod:`pbrfit.fitting.diagnosis`), whether or not its
    solver converged (wrong lights are where a solver wanders), and with its residual against
    that noise (``noise_ratio``). The residual is weighed by the fit's final ``weight`` (a
    robust loss's, which leaves its outliers out of the judgement as out of the fit; the
    samples' own when None)."""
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

    cause, ratio = judge_fit(residual, samples.target, weight, [pixels], [usable], normal,
                             n_clipped=samples.n_clipped, encoding=getattr(image, "encoding", None))
    result = dataclasses.replace(result, noise_ratio=ratio)
    return result if cause is None else result.diagnosed(cause + workflow_hint(result.material))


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
    return diagnosed(result, sol.residual, samples, seen, image, mask, sol.weight)
