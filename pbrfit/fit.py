"""Least-squares recovery of a material from an image of the sphere.

Pipeline: the pixels on the sphere (minus clipped and masked ones) -> residuals
``render(params) - image`` in linear radiance -> a coarse search (a roughness x metallic
grid, each grid point with its colours solved per channel by two Gauss-Newton steps) -> the
optimistix Levenberg-Marquardt solver from the best two distinct starts, run together under
``vmap`` -> the start with the lowest cost -> standard errors from the Gauss-Newton covariance
``sigma^2 (J^T J)^-1`` in the physical parameters.

Bounded parameters are solved for through the smooth map ``p = lo + (hi - lo)(1 + sin y) / 2``
(as MINUIT does): it reaches the bounds exactly (gold's red F0 is 1.0, a metal's metallic 1.0)
without a constrained solver.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any, NamedTuple

import colour
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .brdf import ALPHA_MIN, f0_from_metallic
from .errors import InputError
from .imageio import Image
from .material import MODELS, Material
from .render import check_geometry, incidence, light_arrays, outgoing_radiance, pixel_geometry
from .scene import Scene

__all__ = ["LOSSES", "SCALES", "FitResult", "fit"]

#: Camera unknowns a fit can solve for: none, one exposure, or one scale per channel.
SCALES = ("none", "exposure", "white-balance")
#: Losses: plain least squares, or robust ones solved by iteratively reweighted least squares.
LOSSES = ("linear", "huber", "cauchy")

_ROUGHNESS_MIN = float(np.sqrt(ALPHA_MIN))
_ROUGHNESS_GRID = (0.05, 0.1, 0.17, 0.27, 0.4, 0.6, 0.85)


class _Parametrisation(NamedTuple):
    names: tuple[str, ...]          # one per scalar parameter, in vector order
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    colour_groups: tuple[tuple[int, int, int], ...]   # RGB triples solved per channel
    grid: tuple[tuple[float, ...], ...]               # coarse-search starting points


def _grid(levels, fill):
    return tuple(fill(a, r) for a in levels for r in _ROUGHNESS_GRID)


_PARAMS = {
    "metallic": _Parametrisation(
        names=("albedo_r", "albedo_g", "albedo_b", "metallic", "roughness"),
        lo=(0.0, 0.0, 0.0, 0.0, _ROUGHNESS_MIN), hi=(1.0, 1.0, 1.0, 1.0, 1.0),
        colour_groups=((0, 1, 2),),
        grid=_grid((0.0, 0.5, 1.0), lambda m, r: (0.5, 0.5, 0.5, m, r))),
    "specular": _Parametrisation(
        names=("f0_r", "f0_g", "f0_b", "diffuse_r", "diffuse_g", "diffuse_b", "roughness"),
        lo=(0.0,) * 6 + (_ROUGHNESS_MIN,), hi=(1.0,) * 7,
        colour_groups=((0, 1, 2), (3, 4, 5)),
        grid=_grid((0.04, 0.5), lambda f, r: (f, f, f, 0.5, 0.5, 0.5, r))),
}


def _shading(model: str, p):
    """Physical parameter vector -> ``(f0, diffuse, roughness)`` of the renderer."""
    if model == "metallic":
        albedo, metallic = p[:3], p[3]
        return f0_from_metallic(albedo, metallic), albedo * (1.0 - metallic), p[4]
    return p[:3], p[3:6], p[6]


def _predict(p, inc, model, geometry):
    f0, diffuse, roughness = _shading(model, p)
    return outgoing_radiance(inc, f0, diffuse, roughness, geometry)


def _best_scale(pred, target, weight, scale):
    """The camera scale that best maps the render onto the image, in closed form (variable
    projection): 1 (``"none"``), one factor for all channels (``"exposure"``) or one per
    channel (``"white-balance"``)."""
    if scale == "none":
        return jnp.ones(3, pred.dtype)
    w2 = jnp.square(weight)[:, None]
    num, den = jnp.sum(w2 * pred * target, 0), jnp.sum(w2 * pred * pred, 0)
    if scale == "exposure":
        return jnp.full(3, jnp.sum(num) / jnp.maximum(jnp.sum(den), 1e-30))
    return num / jnp.maximum(den, 1e-30)


def _residuals(p, args, model, geometry, scale="none"):
    target, weight, inc = args
    pred = _predict(p, inc, model, geometry)
    return weight[:, None] * (_best_scale(pred, target, weight, scale) * pred - target)


def _to_y(p, lo, hi):
    return jnp.arcsin(jnp.clip(2.0 * (p - lo) / (hi - lo) - 1.0, -1.0, 1.0))


def _to_p(y, lo, hi):
    return lo + (hi - lo) * 0.5 * (1.0 + jnp.sin(y))


def _solve_colours(p, args, model, geometry, scale, par: _Parametrisation):
    """Two Gauss-Newton steps on the colour parameters only, channel by channel (a channel's
    residual depends only on that channel's colours), from ``p``."""
    lo, hi = jnp.asarray(par.lo), jnp.asarray(par.hi)
    fun = functools.partial(_residuals, args=args, model=model, geometry=geometry, scale=scale)
    for _ in range(2):
        cols = []
        for group in par.colour_groups:
            tangent = jnp.zeros_like(p).at[jnp.asarray(group)].set(1.0)
            r, j = jax.jvp(fun, (p,), (tangent,))
            cols.append(j)
        jac = jnp.stack(cols, -1)                                   # (N, 3, G)
        jtj = jnp.einsum("ncg,nch->cgh", jac, jac) + 1e-9 * jnp.eye(len(cols))
        jtr = jnp.einsum("ncg,nc->cg", jac, r)
        step = -jnp.linalg.solve(jtj, jtr[..., None])[..., 0]      # (3, G)
        for g, group in enumerate(par.colour_groups):
            p = p.at[jnp.asarray(group)].add(step[:, g])
        p = jnp.clip(p, lo, hi)
    return p


def _lm(p_start, args, model, geometry, scale, max_steps, rtol, atol):
    """Levenberg-Marquardt (optimistix) from ``p_start`` in the unbounded variables."""
    par = _PARAMS[model]
    lo, hi = jnp.asarray(par.lo), jnp.asarray(par.hi)
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    fn = lambda y, a: _residuals(_to_p(y, lo, hi), a, model, geometry, scale)
    sol = optx.least_squares(fn, solver, _to_y(p_start, lo, hi), args=args, max_steps=max_steps,
                             throw=False)
    p = _to_p(sol.value, lo, hi)
    cost = jnp.sum(jnp.square(_residuals(p, args, model, geometry, scale)))
    return p, cost, sol.result._value, sol.stats["num_steps"]


_STATIC = ("model", "geometry", "scale", "max_steps")


@functools.partial(jax.jit, static_argnames=_STATIC)
def _solve(target, weight, inc, coarse, *, model, geometry, scale, max_steps, rtol, atol):
    """Coarse search and two starts on the ``coarse`` samples, polish on all of them; compiled
    once per (sample count, light count, model, geometry, scale)."""
    par = _PARAMS[model]
    full = (target, weight, inc)
    sub = jax.tree_util.tree_map(lambda x: x[coarse], full)

    def cost(p, args):
        return jnp.sum(jnp.square(_residuals(p, args, model, geometry, scale)))

    # Coarse search: every grid point with its colours solved, ranked by cost.
    grid = jnp.asarray(par.grid, dtype=target.dtype)
    starts = jax.vmap(lambda p: _solve_colours(p, sub, model, geometry, scale, par))(grid)
    costs = jax.vmap(lambda p: cost(p, sub))(starts)
    first = jnp.argmin(costs)
    # Second start: the best one in another roughness band, so that one basin cannot catch both.
    rough = starts[:, -1]
    far = jnp.abs(jnp.log(rough) - jnp.log(rough[first])) > 0.45
    second = jnp.argmin(jnp.where(far, costs, jnp.inf))
    p1, c1, _, steps1 = jax.vmap(lambda p: _lm(p, sub, model, geometry, scale, max_steps, rtol, atol))(
        starts[jnp.stack([first, second])])
    best = jnp.argmin(jnp.where(jnp.isfinite(c1), c1, jnp.inf))
    p, c, result, steps = _lm(p1[best], full, model, geometry, scale, max_steps, rtol, atol)
    return p, c, result, steps1[best] + steps


@functools.partial(jax.jit, static_argnames=_STATIC)
def _polish(p, target, weight, inc, *, model, geometry, scale, max_steps, rtol, atol):
    """Levenberg-Marquardt from ``p`` on all samples (one step of reweighting)."""
    return _lm(p, (target, weight, inc), model, geometry, scale, max_steps, rtol, atol)


@functools.partial(jax.jit, static_argnames=("model", "geometry", "scale"))
def _scaled_residuals(p, target, weight, inc, *, model, geometry, scale):
    """Camera scale and unweighted residuals ``k * render - image`` (what IRLS reweights)."""
    pred = _predict(p, inc, model, geometry)
    k = _best_scale(pred, target, weight, scale)
    return k, k * pred - target


@functools.partial(jax.jit, static_argnames=("model", "geometry", "scale"))
def _evaluate(p, target, weight, inc, *, model, geometry, scale):
    """:func:`_scaled_residuals` and the Jacobian of the weighted residuals in the physical
    parameters plus ``log k`` (what the covariance needs)."""
    k, r = _scaled_residuals(p, target, weight, inc, model=model, geometry=geometry, scale=scale)
    n_k = {"none": 0, "exposure": 1, "white-balance": 3}[scale]

    def explicit(q):
        pp, logk = q[:p.shape[0]], q[p.shape[0]:]
        kk = jnp.ones(3) if n_k == 0 else jnp.broadcast_to(jnp.exp(logk), (3,))
        return (weight[:, None] * (kk * _predict(pp, inc, model, geometry) - target)).reshape(-1)

    q = jnp.concatenate([p, jnp.log(jnp.maximum(k[:n_k], 1e-30))])
    return k, r, jax.jacfwd(explicit)(q)


#: Tuning constants of the robust losses (95% efficiency under Gaussian noise).
_ROBUST_C = {"huber": 1.345, "cauchy": 2.385}


def _robust_weights(u, loss):
    """IRLS weights of standardised residuals ``u`` for the Huber or Cauchy loss."""
    c = _ROBUST_C[loss]
    if loss == "huber":
        return np.where(u <= c, 1.0, c / np.maximum(u, 1e-12))
    return 1.0 / (1.0 + (u / c) ** 2)


class _Solution(NamedTuple):
    p: np.ndarray            # physical parameters
    k: np.ndarray            # camera scale per channel (1 when not fitted)
    residual: np.ndarray     # (M, 3) unweighted k * render - image, in the image's units
    weight: np.ndarray       # (M,) final weights (0 = left out)
    jac: np.ndarray          # Jacobian of the weighted residuals in (p, log k)
    cost: float              # weighted sum of squares, in the image's units squared
    result: int
    steps: int


def _fit_samples(target, valid, inc, coarse, *, model, geometry, scale="none", loss="linear",
                 max_steps=256, rtol=1e-5, atol=1e-6, irls_steps=5) -> _Solution:
    """The solver core over flat samples (pixel x image), shared by :func:`fit` and
    :func:`pbrfit.dataset.fit_dataset`."""
    # Solve in units of the image's mean radiance, so that tolerances do not depend on the
    # exposure (radiance is linear in the lights' power; the parameters are unchanged).
    unit = float(np.mean(target[valid > 0]))
    target = jnp.asarray(target / unit)
    inc = inc._replace(radiance=inc.radiance / unit)
    opts = dict(model=model, geometry=geometry, scale=scale)
    tol = dict(max_steps=max_steps, rtol=np.float32(rtol), atol=np.float32(atol))
    weight = jnp.asarray(valid, jnp.float32)
    p, cost, result, steps = _solve(target, weight, inc, jnp.asarray(coarse), **opts, **tol)
    if loss != "linear":
        for _ in range(irls_steps):
            _, r = _scaled_residuals(p, target, jnp.asarray(valid, jnp.float32), inc, **opts)
            u = np.sqrt(np.mean(np.square(np.asarray(r)), -1))
            sigma = 1.4826 * float(np.median(u[valid > 0])) or 1.0
            weight = jnp.asarray(valid * np.sqrt(_robust_weights(u / sigma, loss)), jnp.float32)
            p_new, cost, result, more = _polish(p, target, weight, inc, **opts, **tol)
            steps += more
            converged = float(jnp.max(jnp.abs(p_new - p))) < 1e-4
            p = p_new
            if converged:
                break
    k, r, jac = _evaluate(p, target, weight, inc, **opts)
    par = _PARAMS[model]
    return _Solution(np.clip(np.asarray(p, np.float64), par.lo, par.hi), np.asarray(k, np.float64),
                     np.asarray(r, np.float64) * unit, np.asarray(weight, np.float64),
                     np.asarray(jac, np.float64) * unit, float(cost) * unit * unit,
                     int(result), int(steps))


@dataclasses.dataclass(frozen=True)
class FitResult:
    """What :func:`fit` (or :func:`pbrfit.dataset.fit_dataset`) recovered, and how well.

    ``material`` holds the fitted parameters; ``stderr`` maps each parameter (and the derived
    ``f0``, ``diffuse`` and ``alpha``) to its standard error from the Gauss-Newton covariance
    ``sigma^2 (J^T J)^-1``, with ``sigma^2`` the residual variance (0 for a noise-free image),
    or None where the images do not constrain it. Colours are linear RGB; ``f0_srgb`` is F0
    encoded with the sRGB transfer function. ``exposure`` (image = exposure x render) and
    ``white_balance`` (per channel, green = 1) are set when they were fitted.
    """

    material: Material
    geometry: str
    stderr: dict[str, Any]
    rms: float
    converged: bool
    message: str
    iterations: int
    seconds: float
    n_pixels: int
    n_clipped: int
    loss: str = "linear"
    exposure: float | None = None
    white_balance: tuple[float, float, float] | None = None
    correlations: dict[str, float] = dataclasses.field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    images: tuple[dict[str, Any], ...] | None = None
    holdout: dict[str, Any] | None = None

    @property
    def model(self) -> str:
        return self.material.model

    @property
    def f0(self) -> tuple[float, float, float]:
        return self.material.f0

    @property
    def f0_srgb(self) -> tuple[float, float, float]:
        return tuple(float(x) for x in colour.cctf_encoding(np.asarray(self.f0), function="sRGB"))

    @property
    def alpha(self) -> float:
        return self.material.alpha

    @property
    def camera_scale(self) -> np.ndarray:
        """What the image records per channel relative to the render: exposure x white balance."""
        k = np.ones(3) * (1.0 if self.exposure is None else self.exposure)
        return k * (1.0 if self.white_balance is None else np.asarray(self.white_balance))

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``pbrfit fit --json``."""
        m = self.material
        d = {
            "schema": "pbrfit.result/1",
            "model": m.model, "geometry": self.geometry, "albedo": list(m.albedo),
            "metallic": m.metallic, "roughness": m.roughness, "alpha": m.alpha,
            "f0": list(m.f0), "f0_srgb": list(self.f0_srgb), "diffuse": list(m.diffuse),
            "stderr": self.stderr, "rms": self.rms, "converged": self.converged,
            "message": self.message, "iterations": self.iterations, "seconds": self.seconds,
            "pixels": self.n_pixels, "clipped_pixels": self.n_clipped, "loss": self.loss,
            "exposure": self.exposure,
            "white_balance": None if self.white_balance is None else list(self.white_balance),
            "correlations": self.correlations, "warnings": list(self.warnings),
        }
        if self.images is not None:
            d["images"] = list(self.images)
        if self.holdout is not None:
            d["holdout"] = self.holdout
        return d

    def summary(self) -> str:
        """A readable report: each parameter with its standard error."""
        m, se = self.material, self.stderr

        def pm(value, err):
            return f"{value:.4f} ± " + ("n/a" if err is None else f"{err:.4f}")

        def rgb(name, values, key=None):
            errs = se.get(key or name) or [None] * 3
            return f"  {name:<10}" + "  ".join(pm(v, e) for v, e in zip(values, errs))

        lines = [f"model {m.model}, geometry {self.geometry}, loss {self.loss}, "
                 f"{self.n_pixels} pixels fitted ({self.n_clipped} clipped left out)"]
        if m.model == "metallic":
            lines += [rgb("albedo", m.albedo), f"  {'metallic':<10}{pm(m.metallic, se['metallic'])}"]
        else:
            lines.append(rgb("diffuse", m.albedo))
        lines += [f"  {'roughness':<10}{pm(m.roughness, se['roughness'])}"
                  f"   (alpha = roughness^2 = {m.alpha:.4f})",
                  rgb("f0", m.f0),
                  f"  {'f0 (sRGB)':<10}" + "  ".join(f"{v:.4f}" for v in self.f0_srgb)]
        if self.exposure is not None:
            lines.append(f"  {'exposure':<10}{pm(self.exposure, se.get('exposure'))}"
                         f"   ({np.log2(self.exposure):+.2f} stops)")
        if self.white_balance is not None:
            lines.append(rgb("white bal.", self.white_balance, "white_balance"))
        lines.append(f"  rms residual {self.rms:.3g}, {self.iterations} iterations, {self.seconds:.2f} s")
        if self.holdout is not None:
            h = self.holdout
            lines.append(f"  held-out relative rms {h['relative_rms']:.4f} on {len(h['test_images'])} "
                         f"images (Lambertian baseline {h['lambertian_relative_rms']:.4f})")
        if self.correlations:
            lines.append("  correlations " + ", ".join(f"{k} {v:+.2f}" for k, v in self.correlations.items()))
        lines.append("  converged" if self.converged else f"  NOT CONVERGED: {self.message}")
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def _pixels_to_fit(image, scene: Scene, mask):
    """On-sphere pixel indices, linear targets and 0/1 weights, after checking the image."""
    clipped = None
    if isinstance(image, Image):
        pixels, clipped, name = image.pixels, image.clipped, image.path
    else:
        pixels, name = np.asarray(image, dtype=np.float32), "the image"
    if pixels.ndim == 2:
        pixels = np.repeat(pixels[..., None], 3, axis=-1)
    if pixels.ndim != 3 or pixels.shape[-1] != 3:
        raise InputError(f"{name} has shape {pixels.shape}; pass an RGB image of shape (height, width, 3)")
    h, w = scene.shape
    if pixels.shape[:2] != (h, w):
        raise InputError(f"{name} is {pixels.shape[1]}x{pixels.shape[0]} pixels but the scene's camera is "
                         f"{w}x{h}; pass a scene whose camera matches the image")
    bad = ~np.isfinite(pixels).all(-1)
    if bad.any():
        raise InputError(f"{name} has {int(bad.sum())} NaN or Inf pixels; repair the image (or mask "
                         "them out) before fitting")
    geom = pixel_geometry(scene)
    keep = geom.mask.copy()
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (h, w):
            raise InputError(f"mask has shape {mask.shape} but the image is {h}x{w}; pass a mask of the image's size")
        keep &= mask
    n_clipped = 0
    if clipped is not None:
        n_clipped = int((keep & clipped).sum())
        keep &= ~clipped
    if not geom.mask.any():
        raise InputError("the sphere covers no pixel of the image; check the scene's sphere and camera")
    idx = np.flatnonzero(geom.mask)
    weight = keep.ravel()[idx].astype(np.float32)
    target = pixels.reshape(-1, 3)[idx].astype(np.float32)
    if weight.sum() < 10:
        raise InputError(f"only {int(weight.sum())} sphere pixels are usable (clipped or masked out); "
                         "use a darker exposure or a larger mask")
    if not np.any(target[weight > 0] > 0):
        raise InputError(f"{name} is black on every usable sphere pixel: nothing to fit; check the exposure "
                         "and the lights")
    return geom, idx, target, weight, n_clipped


def fit(image, scene: Scene, *, model: str = "metallic", geometry: str = "schlick-ggx",
        mask=None, scale: str = "none", loss: str = "linear", max_steps: int = 256,
        rtol: float = 1e-5, atol: float = 1e-6) -> FitResult:
    """Recover a material from an image of the scene's sphere.

    Parameters
    ----------
    image
        An :class:`~pbrfit.imageio.Image` from :func:`~pbrfit.imageio.read_image` (its clipped
        pixels are left out) or an array ``(height, width, 3)`` of **linear** radiance.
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
        Levenberg-Marquardt step limit and tolerances (in the solver's unbounded variables).
    """
    start = time.perf_counter()
    check_options(model, geometry, scale, loss)
    geom, idx, target, weight, n_clipped = _pixels_to_fit(image, scene, mask)
    inc = incidence(geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx],
                    light_arrays(scene))
    rows, cols = np.divmod(idx, scene.camera.width)
    coarse = np.flatnonzero((rows % 2 == 0) & (cols % 2 == 0))
    sol = _fit_samples(target, weight, inc, coarse, model=model, geometry=geometry, scale=scale,
                       loss=loss, max_steps=max_steps, rtol=rtol, atol=atol)
    return make_result(sol, model=model, geometry=geometry, scale=scale, loss=loss,
                       n_clipped=n_clipped, seconds=time.perf_counter() - start)


def check_options(model, geometry, scale="none", loss="linear"):
    if model not in MODELS:
        raise InputError(f"unknown model {model!r}; choose one of {', '.join(MODELS)}")
    check_geometry(geometry)
    if scale not in SCALES:
        raise InputError(f"unknown scale {scale!r}; choose one of {', '.join(SCALES)}")
    if loss not in LOSSES:
        raise InputError(f"unknown loss {loss!r}; choose one of {', '.join(LOSSES)}")


def make_result(sol: _Solution, *, model, geometry, scale, loss, n_clipped, seconds, **extra) -> FitResult:
    """A :class:`FitResult` from the solver core's solution."""
    p = sol.p
    used = sol.weight > 0
    n_res = 3 * int(used.sum())
    rms = float(np.sqrt(np.sum(np.square(sol.residual[used])) / max(n_res, 1)))
    stderr, correlations, warnings = _standard_errors(model, scale, p, sol.k, sol.jac, sol.cost, n_res)
    if model == "metallic":
        material = Material.metallic_workflow(p[:3], p[3], p[4])
    else:
        material = Material.specular_workflow(p[:3], p[3:6], p[6])
    exposure = white_balance = None
    if scale == "exposure":
        exposure = float(sol.k[0])
    elif scale == "white-balance":
        exposure = float(sol.k[1])
        white_balance = tuple(float(v) for v in sol.k / sol.k[1])
    return FitResult(
        material=material, geometry=geometry, stderr=stderr, rms=rms,
        converged=sol.result == 0, message=optx.RESULTS._index_to_message[sol.result] or "converged",
        iterations=sol.steps, seconds=seconds, n_pixels=int(used.sum()), n_clipped=n_clipped,
        loss=loss, exposure=exposure, white_balance=white_balance, correlations=correlations,
        warnings=tuple(warnings), **extra)


_LABELS = {"albedo_r": "albedo (red)", "albedo_g": "albedo (green)", "albedo_b": "albedo (blue)",
           "f0_r": "F0 (red)", "f0_g": "F0 (green)", "f0_b": "F0 (blue)",
           "diffuse_r": "diffuse (red)", "diffuse_g": "diffuse (green)", "diffuse_b": "diffuse (blue)",
           "log_exposure": "exposure", "log_scale_r": "red scale", "log_scale_g": "green scale",
           "log_scale_b": "blue scale"}


def _standard_errors(model, scale, p, k, jac, cost, n_res):
    """Gauss-Newton standard errors of the parameters and of F0, diffuse, alpha and the camera
    scale; the strong correlations; and plain-words warnings about what the images do not
    determine. A standard error is None for a parameter the images do not constrain (its
    Jacobian column is zero), and for all of them when the rest of ``J^T J`` is singular."""
    names = list(_PARAMS[model].names) + {"none": [], "exposure": ["log_exposure"],
                                          "white-balance": ["log_scale_r", "log_scale_g", "log_scale_b"]}[scale]
    n_p = len(p)
    sigma2 = cost / max(n_res - len(names), 1)
    jtj = jac.T @ jac
    d = np.sqrt(np.diag(jtj))
    free = d > 1e-9 * d.max()       # a zero Jacobian column: the image says nothing of it
    cov = np.full_like(jtj, np.nan)
    corr = None
    sub = jtj[np.ix_(free, free)] / np.outer(d[free], d[free])
    warnings = [f"{_LABELS.get(n, n)} is not constrained by the images: no pixel responds to it"
                for n, f in zip(names, free) if not f]
    if free.any() and np.linalg.cond(sub) < 1e12:
        inv = np.linalg.inv(sub)
        cov[np.ix_(free, free)] = sigma2 * inv / np.outer(d[free], d[free])
        dd = np.sqrt(np.diag(inv))
        corr = np.full_like(jtj, np.nan)
        corr[np.ix_(free, free)] = inv / np.outer(dd, dd)
    else:
        cov = None
        warnings.append("the parameters are not identifiable together from these images "
                        "(the normal equations are singular); fix some of them or add lights")

    def se_of(fn):
        if cov is None:
            return [None] * 3
        g = np.asarray(jax.jacfwd(fn)(jnp.asarray(p)), np.float64)
        # only the parameters a derived value depends on count (0 * nan would poison it)
        var = [g[i][g[i] != 0] @ cov[:n_p, :n_p][np.ix_(g[i] != 0, g[i] != 0)] @ g[i][g[i] != 0]
               for i in range(len(g))]
        return [float(np.sqrt(max(v, 0.0))) if np.isfinite(v) else None for v in var]

    def se(i):
        if cov is None or not np.isfinite(cov[i, i]):
            return None
        return float(np.sqrt(max(cov[i, i], 0.0)))

    rough_se = se(n_p - 1)
    out = {"f0": se_of(lambda q: _shading(model, q)[0]),
           "diffuse": se_of(lambda q: _shading(model, q)[1]),
           "roughness": rough_se,
           "alpha": None if rough_se is None else 2.0 * float(p[-1]) * rough_se}
    if model == "metallic":
        out["albedo"] = [se(i) for i in range(3)]
        out["metallic"] = se(3)
    else:
        out["albedo"] = out["diffuse"]
    if scale == "exposure":
        e = se(n_p)
        out["exposure"] = None if e is None else float(k[0]) * e
    elif scale == "white-balance":
        e = se(n_p + 1)
        out["exposure"] = None if e is None else float(k[1]) * e
        wb = []
        for c in range(3):
            if cov is None or c == 1:
                wb.append(None if cov is None else 0.0)
                continue
            var = cov[n_p + c, n_p + c] + cov[n_p + 1, n_p + 1] - 2 * cov[n_p + c, n_p + 1]
            wb.append(float(k[c] / k[1] * np.sqrt(max(var, 0.0))) if np.isfinite(var) else None)
        out["white_balance"] = wb
    correlations = {}
    if corr is not None:
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                c = corr[i, j]
                if np.isfinite(c) and abs(c) > 0.9:
                    pair = f"{_LABELS.get(names[i], names[i])} / {_LABELS.get(names[j], names[j])}"
                    correlations[pair] = round(float(c), 4)
    strong = sorted(((abs(c), pair, c) for pair, c in correlations.items() if abs(c) > 0.98), reverse=True)
    if strong:
        shown = ", ".join(f"{pair} ({c:+.3f})" for _, pair, c in strong[:3])
        more = f" and {len(strong) - 3} more pairs" if len(strong) > 3 else ""
        warnings.append(f"parameters trade off against each other: {shown}{more}; the images can hardly "
                        "tell them apart: fix one of them (e.g. a known exposure) or add lights")
    if rough_se is not None and rough_se > 0.1:
        warnings.append(f"roughness is poorly constrained (± {rough_se:.2f}): the images show no clear "
                        "highlight")
    return out, correlations, warnings
