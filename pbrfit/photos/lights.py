"""Lights refined with the material (``pbrfit fit DIR --refine-lights``).

A chrome-ball calibration is good to a degree or two; on a shiny sphere that moves a highlight
by pixels and biases roughness. Here each image's light is solved for jointly with the
material, from the directions (or positions) and powers the dataset gives:

* **Unknowns.** The material's F0, diffuse colour and roughness (each through a logistic map
  into its box), and per image two angles and a log power: the direction is
  ``normalize(d0 + a e1 + b e2)`` (``e1``, ``e2`` across the given ``d0``: ``a``, ``b`` are the
  tangents of the turn about them) and the power ``power0 * exp(q)`` (``q`` one number, or one
  per channel under ``--scale white-balance``: RGB powers). A point light (an LED) turns about
  :func:`pivot` (the sphere's centre) at its given distance, keeping its axis and fall-off: its
  direction is the one from the pivot; its distance is the rig's, not solved (it trades against
  the power unless the light is very near).
* **The camera.** Orthographic or a pinhole: every sample keeps its surface point and its view
  direction (:class:`~pbrfit.photos.joint.DatasetSamples`), so the incidence is
  :func:`~pbrfit.geometry.incidence`'s.
* **The gauge.** The material's overall scale and the lights' common power are one unknown:
  the log powers of the images solved together sum to 0 (the lights keep their mean power,
  the material's colours carry the scale), and the camera scale stays the first fit's.
* **The sphere.** When the dataset did not give it (orthographic), the first fit's refined sphere (found
  under the given lights, so biased by their errors: 0.3 px for 5-degree errors) is solved
  again with them: its centre and radius as three more unknowns, each pixel's normal following.
* **The Jacobian.** A sample depends on the material, its own view's light and the sphere
  (13-15 unknowns) but a forward Jacobian pushes every unknown (a hundred for 32 images)
  through every sample: the residual's JVP is written from the samples' own columns (one
  linearised pass each, then gathered), 3.7x cheaper at 16 images (0.20 s against 0.76 s).
* **The solve.** pbrfit's Levenberg-Marquardt (optimistix's, :mod:`pbrfit.fitting.solver`)
  over at most :data:`MAX_SAMPLES` samples (every image's brightest pixels and a regular
  subset, as the dataset fit's start takes them), least squares on the pixels with no channel clipped (one
  weight per pixel: a pixel with a clipped channel is left out whole);
  standard errors from the Jacobian at the solution, scaled by the residual variance.
  Held-out images are refined one by one with the material held (three numbers from each
  image's own pixels), so that they can be predicted.

The material of the result is then fitted again, by the dataset fit, under the refined lights.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InputError
from ..fitting.schedule import serial_blas
from ..geometry import ISOTROPIC_AXIS, LightArrays, incidence, safe_normalize
from ..material import Material
from ..scene import Scene, Sphere
from ..shading import outgoing_radiance
from .joint import dataset_samples, fit_dataset, split_views
from .layouts import Dataset
from .refine import sphere_in_pixels
from .sphere import sphere_scene

__all__ = ["MAX_SAMPLES", "RefinedLights", "fit_refining_lights", "light_rows", "refine_lights", "with_lights"]

#: The most samples the joint solve takes (its Jacobian has a column per image and angle).
MAX_SAMPLES = 20000


class RefinedLights(NamedTuple):
    """Per refined image: the unit ``direction`` ``(V, 3)`` (camera coordinates; a point
    light's from :func:`pivot` towards it), its ``correction_deg`` from the given one, the
    ``power`` factor on the given power, the standard errors of the direction (degrees, both
    angles together) and of the power factor, and ``position`` ``(V, 3)`` of the point lights
    (NaN for directional ones)."""

    views: tuple[int, ...]
    direction: np.ndarray
    correction_deg: np.ndarray
    power: np.ndarray
    stderr_deg: np.ndarray
    stderr_power: np.ndarray
    position: np.ndarray | None = None


def check_refinable(dataset: Dataset, fresnel: str) -> None:
    """Refuse what the refinement does not model, naming it."""
    if fresnel != "schlick":
        raise InputError("--refine-lights fits Schlick's Fresnel curve; drop --fresnel or --refine-lights")
    for view in dataset.views:
        if len(view.lights) != 1:
            raise InputError(f"--refine-lights refines one light per image; {view.name} has {len(view.lights)}: "
                             "give each image its own light, or drop --refine-lights")


def pivot(dataset: Dataset, samples) -> np.ndarray:
    """The point a point light's direction is measured from: the sphere's centre, or the mean
    of the surface points of an object with a normal map."""
    if dataset.normals is None:
        return np.asarray(dataset.scene.sphere.center, np.float64)
    return np.asarray(samples.position, np.float64).mean(0)


def _frame(d):
    """Two unit vectors across each unit direction ``d`` ``(V, 3)``."""
    helper = np.where(np.abs(d[:, 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(d, e1)


def _logit(x, lo, hi):
    u = np.clip((np.asarray(x, np.float64) - lo) / (hi - lo), 1e-4, 1 - 1e-4)
    return np.log(u / (1 - u))


def _squash(z, lo, hi):
    return lo + (hi - lo) * jax.nn.sigmoid(z)


def _given(lights, centre):
    """The given lights as arrays: unit directions (a point light's from ``centre``), distances
    (0 for directional lights), RGB powers, point or not, LED axes and fall-offs."""
    point = np.array([l.type == "point" for l in lights])
    to = np.array([np.subtract(l.position, centre) if l.type == "point" else l.direction for l in lights], np.float64)
    dist = np.where(point, np.linalg.norm(to, axis=1), 0.0)
    if np.any(point & (dist < 1e-9)):
        raise InputError("--refine-lights: a point light sits at the object's centre; fix its position")
    axis = np.array([l.axis if l.axis is not None else ISOTROPIC_AXIS for l in lights], np.float64)
    falloff = np.array([l.falloff if l.axis is not None else 0.0 for l in lights], np.float64)
    return (to / np.linalg.norm(to, axis=1, keepdims=True), dist, np.array([l.power for l in lights], np.float64),
            point, axis, falloff)


def refine_lights(dataset: Dataset, samples, view_ids, material: Material, camera_scale, geometry: str,
                  *, free_material: bool = True, free_sphere: bool = False, rgb: bool = False):
    """Refine the lights of ``view_ids`` (whose :class:`~pbrfit.photos.joint.DatasetSamples`
    are ``samples``, in that order) with ``material`` (and the camera scale ``camera_scale``
    of the fit it came from) as the start; with ``free_material`` False the material is held
    and each image's log power is free; with ``free_sphere`` the sphere's centre and radius are
    solved too (orthographic camera; each pixel stays where it is, its normal follows the
    sphere); with ``rgb`` each light's power has a factor per channel (the gauge holds per
    channel). A point light turns about :func:`pivot` at its given distance; an LED keeps its
    axis. Returns the lights, the material and the sphere ``(center, radius)`` solved with them."""
    from ..fitting.options import ROUGHNESS_MIN
    from ..fitting.solver import least_squares

    centre = pivot(dataset, samples)
    d0, dist, p0, point, axis, falloff = _given([dataset.views[v].lights[0] for v in view_ids], centre)
    e1, e2 = _frame(d0)
    n_views = len(view_ids)
    view_of = np.concatenate([np.full(sl.stop - sl.start, i) for i, sl in enumerate(samples.slices)])
    keep = np.flatnonzero((samples.weight > 0).all(-1))     # (a pixel with a clipped channel left out whole)
    if len(keep) > MAX_SAMPLES:
        keep = keep[np.linspace(0, len(keep) - 1, MAX_SAMPLES).astype(int)]
    f32 = lambda x: jnp.asarray(x, jnp.float32)     # noqa: E731
    target, normal, position = f32(samples.target[keep]), f32(samples.normal[keep]), f32(samples.position[keep])
    view = None if samples.view is None else f32(samples.view[keep])
    vid = jnp.asarray(view_of[keep])
    k = f32(np.broadcast_to(np.asarray(camera_scale, np.float64), (3,)))
    lo = np.array([0.0] * 6 + [ROUGHNESS_MIN])
    hi = np.ones(7)
    f0, diffuse, roughness = (np.asarray(x, np.float64) for x in material.shading_params())
    z0 = _logit(np.concatenate([f0, diffuse, [roughness]]), lo, hi)
    n_q = n_views - 1 if free_material else n_views
    ch = 3 if rgb else 1
    d0j, e1j, e2j, p0j, z0j, loj, hij = (f32(x) for x in (d0, e1, e2, p0, z0, lo, hi))
    lit = (f32(point)[vid][:, None], f32(axis)[vid][:, None, :], f32(falloff)[vid][:, None])
    is_point, centre_j, dist_j = jnp.asarray(point)[:, None], f32(centre), f32(dist)[:, None]

    n_s = 3 if free_sphere else 0
    c0, r0 = np.asarray(dataset.scene.sphere.center, np.float64), float(dataset.scene.sphere.radius)
    pixel_xy = f32(c0[:2] + r0 * samples.normal[keep][:, :2])      # where each sample is

    def surface(s):
        if not free_sphere:
            return normal, position
        c = jnp.concatenate([f32(c0[:2]) + s[:2], f32(c0[2:])])
        xy = (pixel_xy - c[:2]) / (r0 * jnp.exp(s[2]))
        n = jnp.concatenate([xy, jnp.sqrt(jnp.maximum(1.0 - jnp.sum(xy * xy, -1, keepdims=True), 1e-6))], -1)
        return n, c + r0 * jnp.exp(s[2]) * n

    def split(y):
        """The material's logits, each view's two angles and log power ``(V, ch)``, the sphere."""
        z = y[:7] if free_material else jnp.zeros(7, y.dtype)
        rest = y[7:] if free_material else y
        rest, s = rest[:rest.shape[0] - n_s], rest[rest.shape[0] - n_s:]
        a, b, q = rest[:n_views], rest[n_views:2 * n_views], rest[2 * n_views:].reshape(n_q, ch)
        q = jnp.concatenate([q, -jnp.sum(q, 0, keepdims=True)]) if free_material else q
        return z, a, b, q, s

    def unpack(y):
        z, a, b, q, s = split(y)
        direction = safe_normalize(d0j + a[:, None] * e1j + b[:, None] * e2j)
        return _squash(z if free_material else z0j, loj, hij), direction, p0j * jnp.exp(q), q, s

    def per_sample(z, a, b, q, s):
        """The residuals as a function of each sample's own copies of its view's unknowns
        (``a``, ``b`` ``(N,)``, ``q`` ``(N, ch)``): a sample depends on 7 + 2 + ch of them (and the sphere)."""
        m = _squash(z if free_material else z0j, loj, hij)
        direction = safe_normalize(d0j[vid] + a[:, None] * e1j[vid] + b[:, None] * e2j[vid])
        n, x = surface(s)
        vector = jnp.where(is_point[vid], centre_j + dist_j[vid] * direction, direction)
        lights = LightArrays(vector[:, None, :], (p0j[vid] * jnp.exp(q))[:, None, :], *lit)
        pred = outgoing_radiance(incidence(n, x, lights, view), m[:3], m[3:6], m[6], geometry)
        return ((k * pred - target) / scale).reshape(-1)

    def gathered(y):
        z, a, b, q, s = split(y)
        return z, a[vid], b[vid], q[vid], s

    @jax.custom_jvp
    def residual(y):
        return per_sample(*gathered(y))

    @residual.defjvp
    def _residual_jvp(primals, tangents):
        # A full forward Jacobian pushes all 2V + ch V + 10 tangents through every sample; each
        # sample has 7 + 3 + ch + (3) of its own: their columns, one JVP each, then gathered.
        local = gathered(primals[0])
        n = vid.shape[0]
        value, linear = jax.linearize(per_sample, *local)
        sizes = (7, 1, 1, ch, n_s)              # the columns of z, a, b, q, s
        basis = []
        for which, size in enumerate(sizes):    # one tangent per column: a one-hot on z or s, ones on a sample's own
            for c in range(size):
                t = [jnp.zeros_like(x) for x in local]
                t[which] = (jnp.ones_like(local[which]) if which in (1, 2) else
                            jnp.zeros_like(local[3]).at[:, c].set(1.0) if which == 3 else
                            jnp.zeros_like(local[which]).at[c].set(1.0))
                basis.append(t)
        stacked = [jnp.stack([t[i] for t in basis]) for i in range(5)]
        jac = jnp.moveaxis(jax.vmap(linear)(*stacked), 0, -1).reshape(n, -1, len(basis))     # (N, 3, K)
        tz, ta, tb, tq, ts = gathered(tangents[0])
        coef = jnp.concatenate([jnp.broadcast_to(tz, (n, 7)), ta[:, None], tb[:, None], tq,
                                jnp.broadcast_to(ts, (n, n_s))], -1)       # (N, K)
        return value, jnp.einsum("nck,nk->nc", jac, coef).reshape(-1)

    scale = jnp.maximum(jnp.mean(target), 1e-12)
    y0 = jnp.concatenate([z0j if free_material else jnp.zeros(0, jnp.float32),
                          jnp.zeros(2 * n_views + n_q * ch + n_s, jnp.float32)])
    @jax.jit
    def solve(y0):      # the solve and the Jacobian at its answer, one program
        # the QR step: dozens of parameters, and tolerances (1e-6) finer than float32 normal
        # equations resolve (they square the Jacobian's condition)
        y = least_squares(lambda y, _: residual(y), y0, None, rtol=1e-6, atol=1e-8, floor=0.0, step_size=1.0,
                          max_steps=200, descent="qr-once")[0]
        return y, residual(y), jax.jacfwd(residual)(y)

    y, r, jac = solve(y0)
    jac = np.asarray(jac, np.float64)
    dof = max(r.size - y.size, 1)
    sigma2 = float(jnp.sum(jnp.square(r))) / dof
    cov = sigma2 * np.linalg.pinv(jac.T @ jac)
    off = 7 if free_material else 0
    var_a = np.diag(cov)[off:off + n_views]
    var_b = np.diag(cov)[off + n_views:off + 2 * n_views]
    var_q = []
    for c in range(ch):            # each channel's log powers, at indices q0 + i * ch + c
        idx = off + 2 * n_views + np.arange(n_q) * ch + c
        qcov = cov[np.ix_(idx, idx)]
        if free_material:          # the last log power is minus the sum of the others
            t = np.vstack([np.eye(n_q), -np.ones((1, n_q))])
            qcov = t @ qcov @ t.T
        var_q.append(np.diag(qcov))
    var_q = np.stack(var_q, 1)     # (V, ch)
    m, direction, _, q, sph = (np.asarray(x, np.float64) for x in unpack(y))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    factor = np.exp(q) if rgb else np.exp(q[:, 0])
    var_q = var_q if rgb else var_q[:, 0]
    out = RefinedLights(tuple(view_ids), direction,
                        np.degrees(np.arccos(np.clip(np.sum(direction * d0, 1), -1.0, 1.0))), factor,
                        np.degrees(np.sqrt(np.maximum(var_a + var_b, 0.0))),
                        factor * np.sqrt(np.maximum(var_q, 0.0)),
                        np.where(point[:, None], centre + dist[:, None] * direction, np.nan))
    solved = Material.specular_workflow(tuple(m[:3]), tuple(m[3:6]), float(m[6])) if free_material else material
    sphere = (c0, r0) if not free_sphere else ((c0[0] + sph[0], c0[1] + sph[1], c0[2]), r0 * float(np.exp(sph[2])))
    return out, solved, sphere


def with_lights(dataset: Dataset, refined: RefinedLights) -> Dataset:
    """``dataset`` with the refined images' lights replaced by their refined ones (an LED keeps
    its axis and fall-off)."""
    views = list(dataset.views)
    for i, v in enumerate(refined.views):
        old, f = views[v].lights[0], np.asarray(refined.power[i], np.float64)
        color = tuple(float(c) for c in np.multiply(old.color, f)) if f.ndim else old.color
        gain = 1.0 if f.ndim else float(f)
        if old.type == "point":
            new = dataclasses.replace(old, color=color, position=tuple(float(x) for x in refined.position[i]),
                                      intensity=float(old.intensity * gain))
        else:
            new = dataclasses.replace(old, color=color, direction=tuple(float(x) for x in refined.direction[i]),
                                      irradiance=float(old.irradiance * gain))
        views[v] = dataclasses.replace(views[v], lights=(new,))
    return dataclasses.replace(dataset, views=tuple(views))


def light_rows(refined: RefinedLights, names) -> dict[str, dict]:
    """The result JSON's ``images[i]["light"]`` of each refined image, by file name (a point
    light's refined ``position`` too)."""
    rows = {}
    for i, v in enumerate(refined.views):
        rows[names[v]] = {"direction": [float(x) for x in refined.direction[i]],
                          "correction_deg": float(refined.correction_deg[i]), "power": _number(refined.power[i]),
                          "stderr": {"direction_deg": float(refined.stderr_deg[i]),
                                     "power": _number(refined.stderr_power[i])}}
        if refined.position is not None and np.isfinite(refined.position[i]).all():
            rows[names[v]]["position"] = [float(x) for x in refined.position[i]]
    return rows


def _number(x):
    """A float, or a list of three (an RGB power)."""
    x = np.asarray(x, np.float64)
    return float(x) if x.ndim == 0 else [float(v) for v in x]


@serial_blas
def fit_refining_lights(dataset: Dataset, **options):
    """:func:`~pbrfit.photos.joint.fit_dataset` with every image's light refined: a first fit
    under the given lights (its sphere refined as usual), the training images' lights solved
    with the material (:func:`refine_lights`), the held-out ones each with the material held,
    and the material fitted again under the refined lights. ``options`` are
    :func:`~pbrfit.photos.joint.fit_dataset`'s. The result's ``images[i]["light"]`` holds each
    image's refined light, its correction and their standard errors."""
    check_refinable(dataset, options.get("fresnel", "schlick"))
    if options.get("hold"):
        raise InputError("--refine-lights solves the lights with every parameter of the material free: it does not "
                         "hold parameters; drop --hold or --refine-lights")
    geometry = options.get("geometry", "schlick-ggx")
    first = fit_dataset(dataset, **options)
    if first.sphere_px is not None:
        cam = dataset.scene.camera
        dataset = dataclasses.replace(dataset, scene=sphere_scene(cam.width, cam.height, first.sphere_px[:2],
                                                                  first.sphere_px[2]), sphere_given=True)
    train_ids, test = split_views(len(dataset.views), options.get("holdout", 0.0), options.get("seed", 0))
    edge, max_samples = options.get("edge", 0.95), options.get("max_samples")
    train = dataset_samples(dataset, train_ids, edge, max_samples)
    rgb = options.get("scale", "exposure") == "white-balance"
    refined, material, (center, radius) = refine_lights(dataset, train, train_ids, first.material, first.camera_scale,
                                                        geometry, free_sphere=first.sphere_px is not None, rgb=rgb)
    dataset = with_lights(dataclasses.replace(dataset, scene=Scene(dataset.scene.camera, Sphere(
        tuple(float(c) for c in center), radius), dataset.scene.lights)), refined)
    rows = light_rows(refined, [v.name for v in dataset.views])
    if test:
        held = dataset_samples(dataset, test, edge, None)
        refined_held, _, _ = refine_lights(dataset, held, test, material, first.camera_scale, geometry,
                                           free_material=False, rgb=rgb)
        dataset = with_lights(dataset, refined_held)
        rows.update(light_rows(refined_held, [v.name for v in dataset.views]))
    final = fit_dataset(dataset, **options)
    images = tuple({**row, "light": rows[row["file"]]} for row in final.images)
    sphere_px = None if first.sphere_px is None else [float(v) for v in sphere_in_pixels(dataset.scene)]
    holdout = final.holdout
    if holdout:     # each held-out light came from that image's own pixels: beside it, the prediction under the given
        holdout = {**holdout, "given_lights_relative_rms": first.holdout["relative_rms"]}
    return dataclasses.replace(final, images=images, sphere_px=sphere_px, holdout=holdout)
