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

__all__ = ["FitResult", "fit"]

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


def _residuals(p, args, model, geometry):
    target, weight, inc = args
    f0, diffuse, roughness = _shading(model, p)
    return weight[:, None] * (outgoing_radiance(inc, f0, diffuse, roughness, geometry) - target)


def _to_y(p, lo, hi):
    return jnp.arcsin(jnp.clip(2.0 * (p - lo) / (hi - lo) - 1.0, -1.0, 1.0))


def _to_p(y, lo, hi):
    return lo + (hi - lo) * 0.5 * (1.0 + jnp.sin(y))


def _solve_colours(p, args, model, geometry, par: _Parametrisation):
    """Two Gauss-Newton steps on the colour parameters only, channel by channel (a channel's
    residual depends only on that channel's colours), from ``p``."""
    lo, hi = jnp.asarray(par.lo), jnp.asarray(par.hi)
    fun = functools.partial(_residuals, args=args, model=model, geometry=geometry)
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


@functools.partial(jax.jit, static_argnames=("model", "geometry", "max_steps"))
def _solve(target, weight, inc, coarse, *, model, geometry, max_steps, rtol, atol):
    """The whole solve, compiled once per (pixel count, light count, model, geometry).

    ``coarse`` indexes a quarter of the pixels (every other row and column): the coarse search
    and the two Levenberg-Marquardt starts run on those, the winner is polished on all pixels.
    """
    par = _PARAMS[model]
    lo, hi = jnp.asarray(par.lo), jnp.asarray(par.hi)
    full = (target, weight, inc)
    sub = jax.tree_util.tree_map(lambda x: x[coarse], full)

    def cost(p, args):
        return jnp.sum(jnp.square(_residuals(p, args, model, geometry)))

    # Coarse search: every grid point with its colours solved, ranked by cost.
    grid = jnp.asarray(par.grid, dtype=target.dtype)
    starts = jax.vmap(lambda p: _solve_colours(p, sub, model, geometry, par))(grid)
    costs = jax.vmap(lambda p: cost(p, sub))(starts)
    first = jnp.argmin(costs)
    # Second start: the best one in another roughness band, so that one basin cannot catch both.
    rough = starts[:, -1]
    far = jnp.abs(jnp.log(rough) - jnp.log(rough[first])) > 0.45
    second = jnp.argmin(jnp.where(far, costs, jnp.inf))

    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)

    def lm(y_start, args):
        fn = lambda y, a: _residuals(_to_p(y, lo, hi), a, model, geometry)
        sol = optx.least_squares(fn, solver, y_start, args=args, max_steps=max_steps, throw=False)
        return sol.value, cost(_to_p(sol.value, lo, hi), args), sol.result._value, sol.stats["num_steps"]

    y0 = _to_y(starts[jnp.stack([first, second])], lo, hi)
    y1, c1, _, steps1 = jax.vmap(lambda y: lm(y, sub))(y0)
    best = jnp.argmin(jnp.where(jnp.isfinite(c1), c1, jnp.inf))
    y, c, result, steps = lm(y1[best], full)
    p = _to_p(y, lo, hi)
    jac = jax.jacfwd(lambda q: _residuals(q, full, model, geometry))(p)
    return p, c, result, steps1[best] + steps, jac.reshape(-1, p.shape[0])


@dataclasses.dataclass(frozen=True)
class FitResult:
    """What :func:`fit` recovered, and how well.

    ``material`` holds the fitted parameters; ``stderr`` maps each parameter (and the derived
    ``f0``, ``diffuse`` and ``alpha``) to its standard error from the Gauss-Newton covariance
    ``sigma^2 (J^T J)^-1``, with ``sigma^2`` the residual variance (0 for a noise-free image).
    Colours are linear RGB; ``f0_srgb`` is F0 encoded with the sRGB transfer function.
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

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``pbrfit fit --json``."""
        m = self.material
        return {
            "model": m.model, "geometry": self.geometry, "albedo": list(m.albedo),
            "metallic": m.metallic, "roughness": m.roughness, "alpha": m.alpha,
            "f0": list(m.f0), "f0_srgb": list(self.f0_srgb), "diffuse": list(m.diffuse),
            "stderr": self.stderr, "rms": self.rms, "converged": self.converged,
            "message": self.message, "iterations": self.iterations, "seconds": self.seconds,
            "pixels": self.n_pixels, "clipped_pixels": self.n_clipped,
        }

    def summary(self) -> str:
        """A readable report: each parameter with its standard error."""
        m, se = self.material, self.stderr

        def pm(value, err):
            return f"{value:.4f} ± " + ("n/a" if err is None else f"{err:.4f}")

        def rgb(name, values):
            return f"  {name:<10}" + "  ".join(pm(v, e) for v, e in zip(values, se[name]))

        lines = [f"model {m.model}, geometry {self.geometry}, "
                 f"{self.n_pixels} pixels fitted ({self.n_clipped} clipped left out)"]
        if m.model == "metallic":
            lines += [rgb("albedo", m.albedo), f"  {'metallic':<10}{pm(m.metallic, se['metallic'])}"]
        else:
            lines.append(rgb("diffuse", m.albedo))
        lines += [f"  {'roughness':<10}{pm(m.roughness, se['roughness'])}"
                  f"   (alpha = roughness^2 = {m.alpha:.4f})",
                  rgb("f0", m.f0),
                  f"  {'f0 (sRGB)':<10}" + "  ".join(f"{v:.4f}" for v in self.f0_srgb),
                  f"  rms residual {self.rms:.3g}, {self.iterations} iterations, "
                  f"{self.seconds:.2f} s"]
        lines.append("  converged" if self.converged else f"  NOT CONVERGED: {self.message}")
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
        mask=None, max_steps: int = 256, rtol: float = 1e-5, atol: float = 1e-6) -> FitResult:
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
    max_steps, rtol, atol
        Levenberg-Marquardt step limit and tolerances (in the solver's unbounded variables).
    """
    if model not in MODELS:
        raise InputError(f"unknown model {model!r}; choose one of {', '.join(MODELS)}")
    check_geometry(geometry)
    start = time.perf_counter()
    geom, idx, target, weight, n_clipped = _pixels_to_fit(image, scene, mask)
    inc = incidence(geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx],
                    light_arrays(scene))
    # Solve in units of the image's mean radiance, so that tolerances do not depend on the
    # exposure (radiance is linear in the lights' power; the parameters are unchanged).
    scale = float(np.mean(target[weight > 0]))
    target = target / scale
    inc = inc._replace(radiance=inc.radiance / scale)
    rows, cols = np.divmod(idx, scene.camera.width)
    coarse = np.flatnonzero((rows % 2 == 0) & (cols % 2 == 0))
    p, cost, result, steps, jac = _solve(jnp.asarray(target), jnp.asarray(weight), inc, coarse,
                                         model=model, geometry=geometry, max_steps=max_steps,
                                         rtol=np.float32(rtol), atol=np.float32(atol))
    p = np.asarray(p, dtype=np.float64)
    par = _PARAMS[model]
    p = np.clip(p, par.lo, par.hi)
    n_res = 3 * int(weight.sum())
    rms = float(np.sqrt(float(cost) / n_res)) * scale
    stderr = _standard_errors(model, p, np.asarray(jac, np.float64), float(cost), n_res)
    if model == "metallic":
        material = Material.metallic_workflow(p[:3], p[3], p[4])
    else:
        material = Material.specular_workflow(p[:3], p[3:6], p[6])
    code = int(result)
    return FitResult(
        material=material, geometry=geometry, stderr=stderr, rms=rms,
        converged=code == 0, message=optx.RESULTS._index_to_message[code] or "converged",
        iterations=int(steps), seconds=time.perf_counter() - start,
        n_pixels=int(weight.sum()), n_clipped=n_clipped)


def _standard_errors(model, p, jac, cost, n_res) -> dict[str, Any]:
    """Gauss-Newton standard errors of the parameters and of F0, diffuse and alpha.

    ``None`` for a parameter the image does not constrain (its Jacobian column is zero), and
    for all of them when the rest of ``J^T J`` is singular too."""
    sigma2 = cost / max(n_res - len(p), 1)
    jtj = jac.T @ jac
    d = np.sqrt(np.diag(jtj))
    free = d > 1e-9 * d.max()       # a zero Jacobian column: the image says nothing of it
    cov = np.full_like(jtj, np.nan)
    sub = jtj[np.ix_(free, free)] / np.outer(d[free], d[free])
    if free.any() and np.linalg.cond(sub) < 1e12:
        cov[np.ix_(free, free)] = sigma2 * np.linalg.inv(sub) / np.outer(d[free], d[free])
    else:
        cov = None

    def se_of(fn):
        if cov is None:
            return [None] * 3
        g = np.asarray(jax.jacfwd(fn)(jnp.asarray(p)), np.float64)
        # only the parameters a derived value depends on count (0 * nan would poison it)
        var = [g[i][g[i] != 0] @ cov[np.ix_(g[i] != 0, g[i] != 0)] @ g[i][g[i] != 0]
               for i in range(len(g))]
        return [float(np.sqrt(max(v, 0.0))) if np.isfinite(v) else None for v in var]

    def se(i):
        if cov is None or not np.isfinite(cov[i, i]):
            return None
        return float(np.sqrt(max(cov[i, i], 0.0)))

    rough_se = se(-1)
    out = {"f0": se_of(lambda q: _shading(model, q)[0]),
           "diffuse": se_of(lambda q: _shading(model, q)[1]),
           "roughness": rough_se,
           "alpha": None if rough_se is None else 2.0 * float(p[-1]) * rough_se}
    if model == "metallic":
        out["albedo"] = [se(i) for i in range(3)]
        out["metallic"] = se(3)
    else:
        out["albedo"] = out["diffuse"]
    return out
