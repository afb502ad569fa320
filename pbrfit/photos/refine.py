"""The sphere refined by the images: its centre and radius in pixels, with the material held.

A circle fitted to a mask is good to about a tenth of a pixel; at a shiny sphere's rim, where
the normal turns fastest, that is enough to put the held-out error well above the noise of a
16-bit image. Given a fitted material and camera scale, :func:`refine_sphere` moves the sphere
by Gauss-Newton steps on the residual of the training images (its derivative in the centre and
radius by central differences), on the pixels inside 0.9 of the first sphere's radius so that
the same pixels are compared at every step. A refined sphere that does not lower the residual
is not taken, and neither is one that moves more than :data:`MAX_TOTAL` pixels: a mask is not
that far off, so the images then disagree with the model rather than with the mask (on the
real CSE 455 grey sphere such a move of 6 px worsened the held-out error from 0.052 to 0.071).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..aot import kept, padded_rows, padded_size
from ..geometry import incidence, pixel_geometry, traced_geometry, views_lights
from ..scene import Scene
from ..shading import outgoing_radiance
from .sphere import sphere_scene, sphere_world

__all__ = ["STEPS", "refine_sphere", "sphere_in_pixels"]

#: Gauss-Newton steps of the refinement, and the largest move of one step, in pixels.
STEPS, MAX_MOVE = 3, 2.0
#: The central-difference step, in pixels.
DELTA = 0.05
#: The farthest the refined sphere may be from the first (centre and radius), in pixels.
MAX_TOTAL = 1.0


def sphere_in_pixels(scene: Scene) -> tuple[float, float, float]:
    """``(cx, cy, radius)`` in pixels (x right, y down) of a :func:`sphere_scene` scene."""
    cam, sph = scene.camera, scene.sphere
    r = sph.radius / cam.pixel_size
    return cam.width / 2 + sph.center[0] * r / sph.radius, cam.height / 2 - sph.center[1] * r / sph.radius, r


@functools.partial(jax.jit, static_argnames=("geometry", "fresnel_kind"))
def _sphere_sums(c, scene, idx, lights, target, valid, scale, f0, diffuse, roughness, fresnel_params, *, geometry,
                 fresnel_kind):
    """At the sphere ``c = (cx, cy, radius)`` in pixels: each view's sum of squared residuals
    ``(V,)`` and ``J^T J``, ``J^T r`` ``(3, 3)``, ``(3,)`` of the residuals in ``c`` (by central
    differences of :data:`DELTA`), the residuals being ``(render * scale - target) * valid`` at
    the pixels ``idx`` of every view (``target`` ``(V, N, 3)`` already times ``valid`` ``(V, N,
    3)``, 0 at a clipped channel: the pixel's others count), each view's render the lecture's
    light loop under its ``lights``
    (:func:`~pbrfit.geometry.views_lights`). ``scene`` is :func:`sphere_scene`'s at any sphere:
    its camera and sphere follow ``c`` here. The seven evaluations are one loop's body (unrolled,
    they compiled 0.3 s slower and ran as fast; forward differentiation of the loop ran 0.47 s
    where the seven take 0.1 s, 96 views of 15 k pixels), and each sum is taken channel by
    channel (XLA's CPU reduction over a minor axis of 3 is not vectorised: 0.28 s)."""
    w, h = scene.camera.width, scene.camera.height

    def channels(c):        # the residuals (V, N) of each channel
        extent, (x, y) = sphere_world(w, h, (c[0], c[1]), c[2])
        camera = dataclasses.replace(scene.camera, extent=extent)
        sphere = dataclasses.replace(scene.sphere, center=jnp.stack([x, y, jnp.zeros_like(x)]))
        g = traced_geometry(dataclasses.replace(scene, camera=camera, sphere=sphere))
        normal, position = g.normal.reshape(-1, 3)[idx], g.position.reshape(-1, 3)[idx]
        inc = jax.vmap(incidence, in_axes=(None, None, 0))(normal, position, lights)               # (V, N, L)
        r = outgoing_radiance(inc, f0, diffuse, roughness, geometry, fresnel_kind, fresnel_params) * scale * valid
        return [r[..., i] - target[..., i] for i in range(3)]

    eye = DELTA * jnp.eye(3, dtype=c.dtype)
    each = jax.lax.map(channels, jnp.concatenate([c[None], c + eye, c - eye]))     # [channel] (7, V, N)
    r = [x[0] for x in each]
    jac = [[(x[1 + i] - x[4 + i]) / (2 * DELTA) for x in each] for i in range(3)]   # [axis][channel]
    jtj = jnp.stack([jnp.stack([sum(jnp.sum(a * b) for a, b in zip(jac[i], jac[k])) for k in range(3)])
                     for i in range(3)])
    jtr = jnp.stack([sum(jnp.sum(a * b) for a, b in zip(jac[i], r)) for i in range(3)])
    return sum(jnp.sum(jnp.square(x), axis=1) for x in r), jtj, jtr


_sphere_sums_kept = kept(_sphere_sums, "photos.refine_sphere")


def refine_sphere(dataset, view_ids, material, camera_scale, geometry: str) -> tuple[Scene | None, float]:
    """The dataset's scene with the sphere that best explains the views ``view_ids`` rendered
    with ``material`` times ``camera_scale`` (None when the first sphere stays), and how far
    the images put that sphere from the first (the largest move of its centre's coordinates or
    radius, in pixels: above :data:`MAX_TOTAL`, the first stays)."""
    cam = dataset.scene.camera
    start = np.array(sphere_in_pixels(dataset.scene))
    geom = pixel_geometry(dataset.scene)
    keep = geom.mask & (np.hypot(geom.normal[..., 0], geom.normal[..., 1]) <= 0.9)
    if dataset.mask is not None:
        keep &= dataset.mask
    idx = np.flatnonzero(keep)
    views = [dataset.views[v] for v in view_ids]
    # one program per step: the render of every view, its central differences and their sums on
    # the device (the pixels and the views padded to counts a program is compiled for), where the
    # residuals of each sphere, 3.8 M numbers for 96 images of 16 k pixels, and their differences
    # came to the host: 4.4 s of a dense set's fit
    size, count = padded_size(len(idx)), padded_size(len(views), least=1)
    valid = np.zeros((count, size, 3), np.float32)
    target = np.zeros((count, size, 3), np.float32)
    for v, view in enumerate(views):
        valid[v, :len(idx)] = ~view.image.clipped_channels.reshape(-1, 3)[idx]
        target[v, :len(idx)] = view.image.pixels.reshape(-1, 3)[idx] * valid[v, :len(idx)]
    scene = sphere_scene(cam.width, cam.height, tuple(start[:2]), start[2])
    lights = jax.tree_util.tree_map(lambda x: padded_rows(x, count), views_lights(scene, [v.lights for v in views]))
    fixed = (scene, padded_rows(idx, size), lights, target, valid, np.asarray(camera_scale, np.float32),
             *material.shading_params(), material.fresnel_params())

    def sums(c):
        cost, jtj, jtr = _sphere_sums_kept(c.astype(np.float32), *fixed, geometry=geometry,
                                           fresnel_kind=material.fresnel)
        return float(np.sum(np.asarray(cost, np.float64))), np.asarray(jtj, np.float64), np.asarray(jtr, np.float64)

    c = start.copy()
    best, (best_cost, jtj, jtr) = c.copy(), sums(c)
    for _ in range(STEPS):
        step, *_ = np.linalg.lstsq(jtj, -jtr, rcond=None)
        step *= min(1.0, MAX_MOVE / max(np.abs(step).max(), 1e-12))
        c = c + step
        cost, jtj, jtr = sums(c)
        if cost >= best_cost:
            break
        best, best_cost = c.copy(), cost
    moved = float(np.abs(best - start).max())
    if moved > MAX_TOTAL or moved == 0.0:
        return None, moved
    return sphere_scene(cam.width, cam.height, (best[0], best[1]), best[2]), moved
