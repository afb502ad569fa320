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

import numpy as np

from ..geometry import incidence_host, light_arrays, pixel_geometry
from ..scene import Light, Scene
from ..shading import radiance_at
from .sphere import sphere_scene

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


def refine_sphere(dataset, view_ids, material, camera_scale, geometry: str) -> Scene | None:
    """The dataset's scene with the sphere that best explains the views ``view_ids`` rendered
    with ``material`` times ``camera_scale``; None when the first sphere stays."""
    cam = dataset.scene.camera
    start = np.array(sphere_in_pixels(dataset.scene))
    geom = pixel_geometry(dataset.scene)
    keep = geom.mask & (np.hypot(geom.normal[..., 0], geom.normal[..., 1]) <= 0.9)
    if dataset.mask is not None:
        keep &= dataset.mask
    idx = np.flatnonzero(keep)
    views = [dataset.views[v] for v in view_ids]
    target = np.concatenate([v.image.pixels.reshape(-1, 3)[idx] for v in views]).astype(np.float64)
    valid = np.concatenate([~v.image.clipped.ravel()[idx] for v in views])
    scale = np.asarray(camera_scale, np.float64)

    def residual(c):
        scene = sphere_scene(cam.width, cam.height, (c[0], c[1]), c[2])
        g = pixel_geometry(scene)
        normal, position = g.normal.reshape(-1, 3)[idx], g.position.reshape(-1, 3)[idx]
        out = []
        for view in views:
            lights = light_arrays(Scene(scene.camera, scene.sphere, tuple(view.lights) or (
                Light("directional", (0.0, 0.0, 0.0), direction=(0.0, 0.0, 1.0), irradiance=0.0),)))
            out.append(radiance_at(incidence_host(normal, position, lights), material, geometry))
        return ((np.concatenate(out) * scale - target) * valid[:, None]).ravel()

    c = start.copy()
    r0 = residual(c)
    best, best_cost = c.copy(), float(r0 @ r0)
    for _ in range(STEPS):
        jac = np.stack([(residual(c + DELTA * e) - residual(c - DELTA * e)) / (2 * DELTA) for e in np.eye(3)], 1)
        step, *_ = np.linalg.lstsq(jac, -r0, rcond=None)
        step *= min(1.0, MAX_MOVE / max(np.abs(step).max(), 1e-12))
        c = c + step
        r0 = residual(c)
        cost = float(r0 @ r0)
        if cost >= best_cost:
            break
        best, best_cost = c.copy(), cost
    if np.abs(best - start).max() > MAX_TOTAL or np.array_equal(best, start):
        return None
    return sphere_scene(cam.width, cam.height, (best[0], best[1]), best[2])
