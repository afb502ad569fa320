"""What a fit is asked to do, validated once: :class:`Options`, and the layouts of its unknowns.

A material model is a :class:`Parametrisation` (the names of its scalar parameters in vector
order, their box, and the map to the renderer's ``(f0, diffuse, roughness)``); a camera scale
is a :class:`CameraScale` (what the image records relative to the render, solved in closed
form inside the residuals). Everything else in :mod:`pbrfit.fitting` reads these two tables
rather than testing ``model == "metallic"``, but the profile start
(:func:`pbrfit.fitting.start.profile_start`), which maps the F0 and diffuse colour it solves
for onto each model's vector (the metallic workflow's by a search of its own over metallic).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ..choices import ALPHA_MIN, DTYPES, check, check_supersample
from ..errors import InputError
from ..material import ETA_MAX, F82_TINT_MAX, K_MAX, Material

__all__ = ["CAMERA_SCALES", "MAX_STEPS", "PARAMETRISATIONS", "ROUGHNESS_MIN", "CameraScale", "Options",
           "Parametrisation", "check_dtype"]

#: The smallest roughness a fit reaches: ``alpha`` at its floor.
ROUGHNESS_MIN = float(np.sqrt(ALPHA_MIN))
#: The largest F0 a conductor fit reaches (at F0 = 1 its index is infinite).
CONDUCTOR_F0_MAX = 0.999
#: The most steps a fit may be given (per round, and IRLS rounds): the solver counts them in
#: int32, and a million steps of a 256x256 fit already take about 10 minutes.
MAX_STEPS = 1_000_000


@dataclasses.dataclass(frozen=True)
class Parametrisation:
    """The unknowns of a material model: ``names`` (one per scalar, in vector order) and the
    box ``[lo, hi]`` each lies in."""

    model: str
    names: tuple[str, ...]
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    #: The Fresnel curve (:data:`pbrfit.choices.FRESNELS`); its parameters come first.
    fresnel: str = "schlick"

    @property
    def size(self) -> int:
        return len(self.names)

    @property
    def key(self) -> str:
        """Its name in :data:`PARAMETRISATIONS`."""
        return self.model if self.fresnel == "schlick" else f"{self.model}-{self.fresnel}"

    def shading(self, p):
        """Parameter vector (JAX or NumPy) -> the renderer's ``(f0, diffuse, roughness)``."""
        from ..brdf import diffuse_from_metallic, f0_from_metallic

        if self.model == "metallic":
            albedo, metallic = p[:3], p[3]
            return f0_from_metallic(albedo, metallic), diffuse_from_metallic(albedo, metallic), p[4]
        if self.fresnel in ("conductor", "f82"):
            return p[:3], p[6:9], p[9]
        return p[:3], p[3:6], p[6]

    def fresnel_params(self, p):
        """The ``params`` of :func:`pbrfit.brdf.fresnel`: the F82 tint, ``(eta, k)`` or None.
        A conductor is solved for in F0 and Gulbrandsen's edge tint
        (:func:`pbrfit.brdf.conductor_from_edge_tint`), each in [0, 1]."""
        from ..brdf import conductor_from_edge_tint

        return {"schlick": lambda: None, "f82": lambda: p[3:6],
                "conductor": lambda: conductor_from_edge_tint(p[:3], p[3:6])}[self.fresnel]()

    def groups(self) -> dict[str, tuple[int, int, int] | int]:
        """The parameters a result reports by name beyond F0, the diffuse colour and roughness,
        and where they are in the vector (an RGB triple, or one index): the metallic workflow's
        albedo and metallic, the Fresnel curve's tint."""
        return {"metallic": {"albedo": (0, 1, 2), "metallic": 3}, "specular": {},
                "specular-f82": {"f82_tint": (3, 4, 5)}, "specular-conductor": {"edge_tint": (3, 4, 5)}}[self.key]

    def indices(self, name: str) -> tuple[int, ...]:
        """Where the parameter ``name`` is in the vector: one of :attr:`names`, or an RGB group of
        them (``albedo``, ``f0``, ``diffuse``, ``f82_tint``, ``edge_tint``: its three)."""
        if name in self.names:
            return (self.names.index(name),)
        rgb = tuple(self.names.index(name + c) for c in _RGB if name + c in self.names)
        if len(rgb) == 3:
            return rgb
        groups = sorted({n[:-2] for n in self.names if n.endswith(_RGB)})
        raise InputError(f"{name!r} is not a parameter of the {self.key} workflow; hold one of "
                         f"{', '.join(groups + [n for n in self.names if not n.endswith(_RGB)])} (or a channel "
                         f"such as {self.names[0]})")

    def material(self, p) -> Material:
        """The :class:`~pbrfit.material.Material` of a parameter vector."""
        if self.model == "metallic":
            return Material.metallic_workflow(p[:3], p[3], p[4])
        if self.fresnel == "conductor":
            eta, k = (np.asarray(x, np.float64) for x in self.fresnel_params(np.asarray(p, np.float64)))
            return Material.conductor(np.clip(eta, 1e-6, ETA_MAX), np.clip(k, 0.0, K_MAX), p[9], p[6:9])
        if self.fresnel == "f82":
            return Material.specular_workflow(p[:3], p[6:9], p[9], f82_tint=p[3:6])
        return Material.specular_workflow(p[:3], p[3:6], p[6])

    def vector(self, material: Material) -> np.ndarray:
        """The parameter vector of ``material`` (the inverse of :meth:`material`)."""
        if self.model == "metallic":
            return np.array([*material.albedo, material.metallic, material.roughness])
        if self.fresnel == "conductor":
            from ..brdf import edge_tint_from_conductor

            f0, g = (np.asarray(x, np.float64) for x in edge_tint_from_conductor(np.array(material.eta),
                                                                                   np.array(material.k)))
            return np.array([*f0, *g, *material.albedo, material.roughness])
        if self.fresnel == "f82":
            return np.array([*material.f0, *material.f82_tint, *material.albedo, material.roughness])
        return np.array([*material.f0, *material.albedo, material.roughness])


_RGB = ("_r", "_g", "_b")
PARAMETRISATIONS = {
    "metallic": Parametrisation(
        "metallic", names=("albedo_r", "albedo_g", "albedo_b", "metallic", "roughness"),
        lo=(0.0, 0.0, 0.0, 0.0, ROUGHNESS_MIN), hi=(1.0, 1.0, 1.0, 1.0, 1.0)),
    "specular": Parametrisation(
        "specular", names=("f0_r", "f0_g", "f0_b", "diffuse_r", "diffuse_g", "diffuse_b", "roughness"),
        lo=(0.0,) * 6 + (ROUGHNESS_MIN,), hi=(1.0,) * 7),
    "specular-f82": Parametrisation(
        "specular", names=(*("f0" + c for c in _RGB), *("f82_tint" + c for c in _RGB),
                           *("diffuse" + c for c in _RGB), "roughness"),
        lo=(0.0,) * 9 + (ROUGHNESS_MIN,), hi=(1.0,) * 3 + (F82_TINT_MAX,) * 3 + (1.0,) * 4, fresnel="f82"),
    "specular-conductor": Parametrisation(
        "specular", names=(*("f0" + c for c in _RGB), *("edge_tint" + c for c in _RGB),
                           *("diffuse" + c for c in _RGB), "roughness"),
        lo=(0.0,) * 9 + (ROUGHNESS_MIN,), hi=(CONDUCTOR_F0_MAX,) * 3 + (1.0,) * 7, fresnel="conductor"),
}


@dataclasses.dataclass(frozen=True)
class CameraScale:
    """Camera unknowns: what the image records per channel is ``k * render``, with ``k`` 1
    (``"none"``), one factor (``"exposure"``) or one per channel (``"white-balance"``),
    solved in closed form (variable projection). ``names`` are its unknowns as the covariance
    sees them, in log space."""

    name: str
    names: tuple[str, ...]

    @property
    def size(self) -> int:
        return len(self.names)

    def best(self, pred, target, weight):
        """The ``k`` (3,) that best maps ``pred`` onto ``target`` (both ``(3, N)``) in weighted
        least squares, ``weight`` ``(3, N)`` per channel (or anything that broadcasts to it)."""
        import jax.numpy as jnp

        if self.name == "none":
            return jnp.ones(3, pred.dtype)
        w2 = jnp.square(weight)
        num, den = jnp.sum(w2 * pred * target, -1), jnp.sum(w2 * pred * pred, -1)
        if self.name == "exposure":
            return jnp.full(3, jnp.sum(num) / jnp.maximum(jnp.sum(den), 1e-30))
        return num / jnp.maximum(den, 1e-30)

    def report(self, k) -> tuple[float | None, tuple[float, float, float] | None]:
        """``(exposure, white_balance)`` of a solved ``k``: None where not fitted; the white
        balance with green = 1 and the exposure its green factor."""
        if self.name == "exposure":
            return float(k[0]), None
        if self.name == "white-balance":
            return float(k[1]), tuple(float(v) for v in k / k[1])
        return None, None


CAMERA_SCALES = {
    "none": CameraScale("none", ()),
    "exposure": CameraScale("exposure", ("log_exposure",)),
    "white-balance": CameraScale("white-balance", ("log_scale_r", "log_scale_g", "log_scale_b")),
}


def check_dtype(dtype) -> str:
    """``"float32"`` or ``"float64"`` (the latter only in JAX's 64-bit mode)."""
    name = np.dtype(dtype).name if dtype in ("float32", "float64", np.float32, np.float64) else str(dtype)
    if name not in DTYPES:
        check("dtype", dtype)       # not one of them: the message names what was passed
    import jax
    if name == "float64" and not jax.config.jax_enable_x64:
        raise InputError("float64 needs JAX's 64-bit mode: set JAX_ENABLE_X64=1 in the environment "
                         "(or call jax.config.update('jax_enable_x64', True) before the first fit)")
    return name


@dataclasses.dataclass(frozen=True)
class Options:
    """How to fit, checked on construction (an :class:`~pbrfit.errors.InputError` names a bad
    value and what to pass instead).

    ``model`` and ``geometry`` choose the BRDF's parametrisation and shadowing term; ``scale``
    the camera unknowns; ``loss`` least squares (``"linear"``) or a robust loss by IRLS;
    ``max_steps``, ``rtol``, ``atol`` the Levenberg-Marquardt step limit (per round of the
    active set) and tolerances (RMS norm, on the parameters and on the residuals in units of
    the image's mean); ``dtype`` the float width of the whole fit; ``irls_steps`` the most
    reweightings of a robust loss; ``fresnel`` the Fresnel curve (:data:`pbrfit.choices.FRESNELS`;
    other than Schlick's in the specular workflow only); ``supersample`` the rays per pixel side
    (each pixel rendered as the mean of ``S x S`` rays: for highlights a few pixels wide);
    ``hold`` parameters held at values the user knows, ``{name: value}`` (a name of the
    parametrisation, or an RGB group of three with one value or three: ``{"metallic": 0}``,
    ``{"albedo": (0.5, 0.5, 0.5)}``), never solved for and without standard errors: the others'
    are taken with them held (:attr:`pinned`)."""

    model: str = "metallic"
    geometry: str = "schlick-ggx"
    scale: str = "none"
    loss: str = "linear"
    max_steps: int = 256
    rtol: float = 1e-4
    atol: float = 1e-5
    dtype: str = "float32"
    irls_steps: int = 5
    fresnel: str = "schlick"
    supersample: int = 1
    hold: Any = ()

    def __post_init__(self):
        for kind in ("model", "geometry", "fresnel", "scale", "loss"):
            check(kind, getattr(self, kind))
        if self.fresnel != "schlick" and self.model != "specular":
            raise InputError(f"fresnel {self.fresnel} fits the specular workflow (its F0 or n, k are free); "
                             "pass model=\"specular\" (--model specular)")
        for name in ("max_steps", "irls_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= MAX_STEPS:
                raise InputError(f"{name} must be a whole number from 1 to {MAX_STEPS:,}, got {value!r}")
        object.__setattr__(self, "supersample", check_supersample(self.supersample))
        for name in ("rtol", "atol"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) or not math.isfinite(value) \
                    or not 0 < value <= 1:
                raise InputError(f"{name} must be a number in (0, 1], got {value!r}")
        object.__setattr__(self, "dtype", check_dtype(self.dtype))
        object.__setattr__(self, "hold", self._held(self.hold))

    def _held(self, hold) -> tuple[tuple[int, float], ...]:
        """``hold`` as ``((index, value), ...)`` in vector order, each value checked in its box."""
        par = self.parametrisation
        if isinstance(hold, tuple) and all(isinstance(h, tuple) and len(h) == 2 and isinstance(h[0], int)
                                           for h in hold):        # (a copy of these options': by index)
            hold = {par.names[i] if 0 <= i < par.size else i: v for i, v in hold}
        if not isinstance(hold, dict):
            raise InputError(f"hold must be a dict of parameter names and values, e.g. {{'metallic': 0}}; "
                             f"got {hold!r}")
        out = {}
        for name, value in hold.items():
            idx = par.indices(str(name))
            values = np.broadcast_to(np.asarray(value, np.float64), (len(idx),)) if np.ndim(value) == 0 or \
                np.size(value) == len(idx) else None
            if values is None or not np.all(np.isfinite(values)):
                raise InputError(f"hold {name}: give one number or {len(idx)} (got {value!r})")
            for i, v in zip(idx, values):
                if not par.lo[i] <= v <= par.hi[i]:
                    raise InputError(f"hold {par.names[i]} = {v:g} is outside its range [{par.lo[i]:g}, "
                                     f"{par.hi[i]:g}]; pass a value within it")
                out[i] = float(v)
        if len(out) == par.size:
            raise InputError("hold leaves no parameter to fit; hold fewer (or render the material instead)")
        return tuple(sorted(out.items()))

    def held(self, p) -> np.ndarray:
        """Where parameters ``p`` (``(..., P)``) are held: on a bound of their box, or by :attr:`hold`."""
        par, p = self.parametrisation, np.asarray(p)
        return (p <= np.asarray(par.lo, p.dtype)) | (p >= np.asarray(par.hi, p.dtype)) | self.pinned[0]

    @property
    def pinned(self) -> tuple[np.ndarray, np.ndarray]:
        """``(mask, values)`` ``(P,)`` of the parameters :attr:`hold` holds (values 0 elsewhere)."""
        mask, values = np.zeros(self.parametrisation.size, bool), np.zeros(self.parametrisation.size)
        for i, v in self.hold:
            mask[i], values[i] = True, v
        return mask, values

    @property
    def layout(self) -> str:
        """The key of its :class:`Parametrisation` in :data:`PARAMETRISATIONS`."""
        return self.model if self.fresnel == "schlick" else f"{self.model}-{self.fresnel}"

    @property
    def parametrisation(self) -> Parametrisation:
        return PARAMETRISATIONS[self.layout]

    @property
    def camera_scale(self) -> CameraScale:
        return CAMERA_SCALES[self.scale]

    @property
    def tags(self) -> dict[str, Any]:
        """What a result records of these options."""
        return {"model": self.model, "geometry": self.geometry, "fresnel": self.fresnel, "scale": self.scale,
                "loss": self.loss}
