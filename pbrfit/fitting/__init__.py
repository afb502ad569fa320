"""Least-squares recovery of a material from images of the sphere, and its public seam.

:func:`fit` and :func:`fit_batch` are the API most users need (also ``pbrfit.fit`` and
``pbrfit.fit_batch``). The names below them are the seam for inverse-rendering experiments
and for :mod:`pbrfit.photos`: each stage of the pipeline (:mod:`~pbrfit.fitting.pipeline`
tells them in order) can be called alone, on :class:`Samples` built from images or by hand.

Modules, in the order a fit runs through them: ``options`` (what to fit, and the layouts of
its unknowns), ``samples`` (images -> samples, with every input check), ``objective`` (the residuals),
``start`` (the roughness profile), ``lm`` and ``solver`` (Levenberg-Marquardt),
``active_set`` (bounds), ``schedule`` (lanes, devices, chunks, threads), ``robust`` (IRLS),
``uncertainty`` (standard errors), ``diagnosis`` (does the fit explain its images: the noise,
a poor fit and its likely cause), ``pipeline`` (the stages together), ``api``; and
``inverse``: the residual of a problem of the user's own (other unknowns, other solvers).
"""

from .active_set import BOUND_TOL, Round, next_round
from .api import fit, fit_batch
from .inverse import image_residuals, pixel_weights
from .lm import levenberg_marquardt
from .objective import evaluate, predict, residuals, scaled_residuals
from .options import CAMERA_SCALES, PARAMETRISATIONS, ROUGHNESS_MIN, CameraScale, Options, Parametrisation, check_dtype
from .pipeline import Solution, solve, solve_batch, to_result
from .robust import ROBUST_C, robust_weights
from .samples import (
                      MIN_PIXELS,
                      NOTHING_LIT,
                      Samples,
                      SceneSamples,
                      check_finite,
                      check_lit,
                      check_usable,
                      coarse,
                      image_samples,
                      scene_samples,
)
from .schedule import LANES, SEGMENT, Lanes, solve_bounded, start_batch
from .start import PROFILE_METALLIC, PROFILE_ROUGHNESS, coarse_start, profile_start
from .uncertainty import standard_errors

__all__ = ["BOUND_TOL", "CAMERA_SCALES", "LANES", "MIN_PIXELS", "NOTHING_LIT", "PARAMETRISATIONS",
           "PROFILE_METALLIC", "PROFILE_ROUGHNESS", "ROBUST_C", "ROUGHNESS_MIN", "SEGMENT", "CameraScale",
           "Lanes", "Options", "Parametrisation", "Round", "Samples", "SceneSamples", "Solution", "check_dtype",
           "check_finite", "check_lit", "check_usable", "coarse", "evaluate", "fit", "fit_batch", "image_residuals",
           "image_samples", "levenberg_marquardt", "next_round", "pixel_weights", "predict", "profile_start",
           "residuals", "robust_weights",
           "scaled_residuals", "scene_samples", "solve", "solve_batch", "solve_bounded", "standard_errors",
           "coarse_start", "start_batch", "to_result"]
