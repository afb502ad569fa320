"""The residual of any inverse-rendering problem, for solvers the user picks.

:func:`pbrfit.fit` solves for the material alone, on shading terms computed once. A user who
wants other unknowns (the lights, the exposure, the sphere) or another loss writes a function of
their own parameters that builds a :class:`~pbrfit.material.Material` and a
:class:`~pbrfit.scene.Scene` (pytrees, so traced values pass through) and returns
:func:`image_residuals`; optimistix (``optx.least_squares``) or optax then solve it::

    weight = pixel_weights(image, scene)

    def residuals(params, args):
        material = Material.metallic_workflow(jax.nn.sigmoid(params["u"][:3]), ...)
        lights = tuple(dataclasses.replace(l, position=p) for l, p in zip(scene.lights, params["lights"]))
        return image_residuals(material, dataclasses.replace(scene, lights=lights), image, weight)

    solution = optx.least_squares(residuals, optx.LevenbergMarquardt(rtol=1e-8, atol=1e-8), params0)

``experiments/inverse_rendering.py`` runs exactly this, and the same with optax's Adam.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..geometry import pixel_geometry, traced_geometry
from ..imageio import Image
from ..scene import Scene
from ..shading import render
from ..tracing import is_traced

__all__ = ["image_residuals", "pixel_weights"]


def pixel_weights(image, scene: Scene, mask=None) -> np.ndarray:
    """``(height, width)`` float32: 1 on the pixels a fit may use (on the scene's sphere, not
    clipped nor outside its file's data window when ``image`` is an :class:`~pbrfit.imageio.Image`
    (its ``usable``), inside ``mask`` when given), 0 elsewhere. One weight per pixel: a pixel with
    any channel clipped is 0 (where :func:`pbrfit.fit` keeps its other channels; pass ``weight`` of
    your own to do the same)."""
    weight = pixel_geometry(scene).mask.copy()
    if isinstance(image, Image):
        weight &= image.usable
    if mask is not None:
        weight &= np.asarray(mask, bool)
    return weight.astype(np.float32)


def image_residuals(material, scene: Scene, image, weight=None, *, geometry: str = "schlick-ggx"):
    """``weight * (render(material, scene) - image)``, flattened: the residual vector of a
    least-squares problem, pure JAX in ``material`` and ``scene`` (differentiable in every
    number of them, :func:`pbrfit.render`). ``image`` is linear radiance ``(height, width, 3)``
    or an :class:`~pbrfit.imageio.Image`; ``weight`` ``(height, width)`` defaults to
    :func:`pixel_weights` (of the traced sphere where the scene is traced: its pixels at the
    value traced, no gradient through which pixels they are)."""
    pixels = image.pixels if isinstance(image, Image) else image
    if weight is None and is_traced(scene):
        weight = traced_geometry(scene).mask
        if isinstance(image, Image):
            weight = weight & jnp.asarray(image.usable)
        weight = weight.astype(jnp.float32)
    elif weight is None:
        weight = pixel_weights(image, scene)
    return (jnp.asarray(weight)[..., None] * (render(material, scene, geometry=geometry) - pixels)).reshape(-1)
