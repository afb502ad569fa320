"""Materials in the lecture's two workflows, and the lecture's F0 table.

* ``metallic`` workflow: ``albedo`` (linear RGB), ``metallic`` in [0, 1], ``roughness``;
  ``F0 = mix(0.04, albedo, metallic)`` and the effective diffuse colour is
  ``albedo (1 - metallic)``.
* ``specular`` workflow: ``f0`` (linear RGB), diffuse ``albedo`` (linear RGB), ``roughness``;
  ``kD = 1 - F``.

``roughness`` is perceptual roughness; ``alpha = roughness**2``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from typing import Any

import numpy as np

from .choices import ALPHA_MIN, FRESNELS, MODELS, check
from .errors import InputError
from .tracing import is_traced, register_when_jax

__all__ = ["F0_TABLE", "MODELS", "Material", "check_material_dict", "is_concrete", "lookup_material"]


@dataclasses.dataclass(frozen=True)
class TableEntry:
    """One row of the lecture's F0 table (reference facts) and pbrfit's rendering choice."""

    label: str
    f0: tuple[float, float, float]
    f0_srgb: tuple[float, float, float]
    metal: bool
    #: Diffuse albedo pbrfit renders a dielectric with (the table gives only F0); None for metals.
    diffuse: tuple[float, float, float] | None = None


#: The lecture's table of F0 (Hoffman, "Physics and Math of Shading"; Real-Time Rendering),
#: linear and sRGB, in the lecture's order. Metals render with metallic = 1 and albedo = F0;
#: dielectrics in the specular workflow with the table's F0 and the stated diffuse albedo.
F0_TABLE: dict[str, TableEntry] = {
    "water": TableEntry("Water", (0.02, 0.02, 0.02), (0.15, 0.15, 0.15), False, (0.10, 0.25, 0.35)),
    "plastic_low": TableEntry("Plastic / Glass (Low)", (0.03, 0.03, 0.03), (0.21, 0.21, 0.21), False,
                              (0.70, 0.15, 0.10)),
    "plastic_high": TableEntry("Plastic High", (0.05, 0.05, 0.05), (0.24, 0.24, 0.24), False,
                               (0.10, 0.40, 0.70)),
    "glass_high": TableEntry("Glass (high) / Ruby", (0.08, 0.08, 0.08), (0.31, 0.31, 0.31), False,
                             (0.55, 0.03, 0.08)),
    "diamond": TableEntry("Diamond", (0.17, 0.17, 0.17), (0.45, 0.45, 0.45), False,
                          (0.30, 0.30, 0.30)),
    "iron": TableEntry("Iron", (0.56, 0.57, 0.58), (0.77, 0.78, 0.78), True),
    "copper": TableEntry("Copper", (0.95, 0.64, 0.54), (0.98, 0.82, 0.76), True),
    "gold": TableEntry("Gold", (1.00, 0.71, 0.29), (1.00, 0.86, 0.57), True),
    "aluminium": TableEntry("Aluminium", (0.91, 0.92, 0.92), (0.96, 0.96, 0.97), True),
    "silver": TableEntry("Silver", (0.95, 0.93, 0.88), (0.98, 0.97, 0.95), True),
}
_ALIASES = {"plastic": "plastic_low", "glass_low": "plastic_low", "glass": "plastic_low",
            "ruby": "glass_high", "aluminum": "aluminium"}


def lookup_material(name: str) -> TableEntry:
    """The F0 table row of ``name`` (case-insensitive; spaces and dashes read as ``_``)."""
    if not isinstance(name, str):
        raise InputError(f"a material name is a string such as 'gold', got {name!r}; "
                         f"choose one of {', '.join(F0_TABLE)}")
    key = name.strip().lower().replace(" ", "_").replace("-", "_")
    key = _ALIASES.get(key, key)
    if key not in F0_TABLE:
        check("material", name, F0_TABLE)       # raises, naming the name as given
    return F0_TABLE[key]


#: The ranges of the other Fresnel curves' parameters (a fit's box too).
F82_TINT_MAX, ETA_MAX, K_MAX = 1.5, 1e4, 1e4


def _rgb(value, name: str, hi: float = 1.0) -> tuple[float, float, float]:
    """``value`` as 3 floats (one number: all three); its range is :class:`Material`'s check."""
    if is_traced(value):          # inside jit/grad/vmap: a (3,) array, unchecked
        return sys.modules["jax.numpy"].broadcast_to(sys.modules["jax.numpy"].asarray(value), (3,))
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (3,))
    except (TypeError, ValueError):
        raise InputError(f"{name} must be 3 numbers in [0, {hi:g}] (or one for all three), got {value!r}") from None
    return tuple(float(x) for x in arr)


def _unit(value, name: str) -> float:
    """``value`` as a float; its range is :class:`Material`'s check."""
    if is_traced(value):
        return value
    try:
        return float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number in [0, 1], got {value!r}") from None


def is_concrete(value) -> bool:
    """Whether ``value`` is what a constructor checks: a Python number, a NumPy scalar or array,
    or a tuple or list of numbers. A ``jax.Array`` (a tracer inside ``jit``/``grad``/``vmap``,
    or concrete: a gradient may be negative) and None are not."""
    if isinstance(value, (tuple, list)):
        return bool(value) and all(is_concrete(v) for v in value)
    return isinstance(value, (int, float, np.number, np.ndarray)) and not isinstance(value, (bool, np.bool_))


def _check_range(value, name: str, hi: float, rgb: bool, above_zero: bool = False) -> None:
    """Refuse a concrete ``value`` (a number, or 3 of them with ``rgb``) outside ``[0, hi]``
    (``(0, hi]`` with ``above_zero``), or not finite, naming it ``name``."""
    arr = np.asarray(value, dtype=float)
    if rgb and isinstance(value, (tuple, list)) and len(value) != 3:
        raise InputError(f"{name} must be 3 numbers in [0, {hi:g}], got {arr.tolist()}")
    low = arr.min() <= 0 if above_zero else arr.min() < 0
    if arr.size and np.all(np.isfinite(arr)) and not low and arr.max() <= hi:
        return
    span = f"{'(' if above_zero else '['}0, {hi:g}]"
    if rgb:
        raise InputError(f"{name} must be 3 numbers in {span}, got {arr.tolist()}")
    raise InputError(f"{name} must be in {span}, got {float(arr.max() if arr.max() > hi else arr.min()):g}")


#: What a material's workflow and Fresnel curve need: ``(field, name in messages, maximum)``, in
#: the order they are checked; ``eta`` must be above 0, the others may be 0.
_NEEDS = {
    ("metallic", "schlick"): (("albedo", "albedo", 1.0), ("roughness", "roughness", 1.0),
                              ("metallic", "metallic", 1.0)),
    ("specular", "schlick"): (("albedo", "diffuse", 1.0), ("roughness", "roughness", 1.0),
                              ("specular_f0", "f0", 1.0)),
    ("specular", "f82"): (("albedo", "diffuse", 1.0), ("roughness", "roughness", 1.0), ("specular_f0", "f0", 1.0),
                          ("f82_tint", "f82_tint", F82_TINT_MAX)),
    ("specular", "conductor"): (("albedo", "diffuse", 1.0), ("roughness", "roughness", 1.0),
                                ("eta", "eta", ETA_MAX), ("k", "k", K_MAX)),
}
_FACTORY = {"metallic": "Material.metallic_workflow(albedo, metallic, roughness)",
            "specular": "Material.specular_workflow(f0, diffuse, roughness) or Material.conductor(eta, k, roughness)"}


@dataclasses.dataclass(frozen=True)
class Material:
    """A material of the lecture's model, in the metallic or the specular workflow.

    Build it with :meth:`metallic_workflow`, :meth:`specular_workflow`, :meth:`conductor` or
    :meth:`from_table`. All colours are linear RGB in [0, 1]. ``fresnel`` is the curve of
    :func:`pbrfit.brdf.fresnel`: ``"schlick"`` (the lecture's), ``"f82"`` (Schlick with the
    ``f82_tint`` RGB) or ``"conductor"`` (exact, of the complex index ``eta + i k`` per channel;
    its F0 follows from them). Built directly (``Material("metallic", albedo, roughness,
    metallic=...)``), it checks the same: a known model and curve, the fields they need, and
    concrete values in the factories' ranges (traced ones pass unchecked).
    """

    model: str
    albedo: tuple[float, float, float]
    roughness: float
    metallic: float | None = None
    specular_f0: tuple[float, float, float] | None = None
    fresnel: str = "schlick"
    f82_tint: tuple[float, float, float] | None = None
    eta: tuple[float, float, float] | None = None
    k: tuple[float, float, float] | None = None

    def __post_init__(self):
        """Refuse an unknown model or Fresnel curve, a field its workflow needs left out (None),
        and concrete values out of range (as the factories do); tracers and ``jax.Array``
        values are not checked (:func:`is_concrete`). O(1): a few comparisons."""
        check("model", self.model)
        check("fresnel", self.fresnel)
        needs = _NEEDS.get((self.model, self.fresnel))
        if needs is None:
            raise InputError(f"fresnel {self.fresnel!r} takes the specular workflow (model=\"specular\"), "
                             f"got model {self.model!r}; build it with {_FACTORY['specular']}")
        for field, name, hi in needs:
            value = getattr(self, field)
            if value is None:
                raise InputError(f"a {self.model}-workflow Material needs {field}=... (it was left out: None); "
                                 f"pass it by keyword, or build it with {_FACTORY[self.model]}")
            if is_concrete(value):
                _check_range(value, name, hi, rgb=field not in ("roughness", "metallic"), above_zero=field == "eta")

    @classmethod
    def metallic_workflow(cls, albedo, metallic: float, roughness: float) -> Material:
        """Albedo RGB, metallic and roughness; F0 is derived."""
        return cls("metallic", _rgb(albedo, "albedo"), _unit(roughness, "roughness"),
                   metallic=_unit(metallic, "metallic"))

    @classmethod
    def specular_workflow(cls, f0, diffuse, roughness: float, *, f82_tint=None) -> Material:
        """Free F0 RGB, diffuse albedo RGB and roughness; with ``f82_tint`` (RGB in
        [0, :data:`F82_TINT_MAX`]) Hoffman's F82 Fresnel instead of Schlick's."""
        if f82_tint is None:
            return cls("specular", _rgb(diffuse, "diffuse"), _unit(roughness, "roughness"),
                       specular_f0=_rgb(f0, "f0"))
        return cls("specular", _rgb(diffuse, "diffuse"), _unit(roughness, "roughness"), specular_f0=_rgb(f0, "f0"),
                   fresnel="f82", f82_tint=_rgb(f82_tint, "f82_tint", F82_TINT_MAX))

    @classmethod
    def conductor(cls, eta, k, roughness: float, diffuse=(0.0, 0.0, 0.0)) -> Material:
        """A conductor of complex index ``eta + i k`` (RGB each, ``eta`` in (0, 1e4], ``k`` in
        [0, 1e4]) with the exact Fresnel curve, in the specular workflow (``diffuse`` 0 for a
        bare metal)."""
        return cls("specular", _rgb(diffuse, "diffuse"), _unit(roughness, "roughness"), fresnel="conductor",
                   eta=_rgb(eta, "eta", ETA_MAX), k=_rgb(k, "k", K_MAX))

    @classmethod
    def from_table(cls, name: str, roughness: float) -> Material:
        """A material of the lecture's F0 table: metals as metallic = 1, albedo = F0;
        dielectrics in the specular workflow with the table's F0 and a stated diffuse albedo
        (``F0_TABLE[name].diffuse``)."""
        entry = lookup_material(name)
        if entry.metal:
            return cls.metallic_workflow(entry.f0, 1.0, roughness)
        return cls.specular_workflow(entry.f0, entry.diffuse, roughness)

    @property
    def f0(self) -> tuple[float, float, float]:
        """Linear RGB reflectance at normal incidence (an array when traced)."""
        from .brdf import f0_from_conductor, f0_from_metallic

        if self.fresnel == "conductor":
            return self._derived(f0_from_conductor, self.eta, self.k)
        if self.model == "specular":
            return self.specular_f0
        return self._derived(f0_from_metallic, self.albedo, self.metallic)

    def _derived(self, formula, *args):
        """``formula(*args)``: an array when traced, else a tuple of numbers (even when asked
        inside a trace)."""
        import jax.numpy as jnp

        if is_traced(self):
            return formula(*(jnp.asarray(a) for a in args))
        return tuple(float(x) for x in np.asarray(formula(*(np.asarray(a, float) for a in args))))

    @property
    def diffuse(self) -> tuple[float, float, float]:
        """Effective diffuse colour: ``albedo (1 - metallic)`` or the specular workflow's albedo."""
        from .brdf import diffuse_from_metallic

        if self.model == "specular":
            return self.albedo
        return self._derived(diffuse_from_metallic, self.albedo, self.metallic)

    @property
    def alpha(self) -> float:
        """GGX width ``max(roughness**2, ALPHA_MIN)``: :func:`pbrfit.brdf.alpha_from_roughness`
        written again in float64 (a material's report and exports; brdf's is float32 JAX), held to
        it by tests/test_brdf.py."""
        return max(self.roughness ** 2, ALPHA_MIN)

    def shading_params(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(f0, diffuse, roughness)`` as float32 arrays: what the renderer consumes."""
        return (np.asarray(self.f0, np.float32), np.asarray(self.diffuse, np.float32),
                np.asarray(self.roughness, np.float32))

    def fresnel_params(self):
        """The ``params`` of :func:`pbrfit.brdf.fresnel` for this material's curve (float32)."""
        if self.fresnel == "f82":
            return np.asarray(self.f82_tint, np.float32)
        if self.fresnel == "conductor":
            return np.asarray(self.eta, np.float32), np.asarray(self.k, np.float32)
        return None

    def to_dict(self) -> dict[str, Any]:
        out = {"model": self.model, "albedo": list(self.albedo), "metallic": self.metallic,
               "roughness": self.roughness, "alpha": self.alpha, "f0": list(self.f0),
               "diffuse": list(self.diffuse)}
        if self.fresnel == "f82":          # Schlick's (the lecture's) is the default and is not written
            out.update(fresnel="f82", f82_tint=list(self.f82_tint))
        if self.fresnel == "conductor":
            out.update(fresnel="conductor", eta=list(self.eta), k=list(self.k))
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Material:
        """Inverse of :meth:`to_dict` (also reads ``pbrfit fit --json`` output). The fields are
        checked as JSON: ``"model"`` is required, numbers must be numbers (not ``"0.3"``)."""
        check_material_dict(data)
        if data.get("fresnel") == "conductor":
            return cls.conductor(data["eta"], data["k"], data["roughness"], data["diffuse"])
        if data["model"] == "specular":
            return cls.specular_workflow(data["f0"], data["diffuse"], data["roughness"], f82_tint=data.get("f82_tint"))
        return cls.metallic_workflow(data["albedo"], data["metallic"], data["roughness"])


def check_material_dict(data: dict[str, Any]) -> None:
    """Refuse a material dict whose ``"model"`` is missing or unknown, or whose fields are not
    JSON numbers (a string ``"0.3"``, a boolean, a list of two); ranges are checked later."""
    model = data.get("model")
    if model not in MODELS:
        raise InputError(f"\"model\" must be one of {', '.join(MODELS)}, got {_show(model)}")
    keys = ("f0", "diffuse", "roughness") if model == "specular" else ("albedo", "metallic", "roughness")
    fresnel = data.get("fresnel", "schlick")
    if fresnel not in FRESNELS or (fresnel != "schlick" and model != "specular"):
        raise InputError(f"\"fresnel\" must be schlick, or f82 or conductor with model specular, got {_show(fresnel)}")
    keys += {"schlick": (), "f82": ("f82_tint",), "conductor": ("eta", "k")}[fresnel]
    for key in keys:
        _check_json_number(data, key, rgb=key in ("f0", "diffuse", "albedo", "f82_tint", "eta", "k"))


def _show(value) -> str:
    return "nothing" if value is None else json.dumps(value)[:60]


def _check_json_number(data: dict[str, Any], key: str, rgb: bool) -> None:
    """Refuse a material field that is absent, a string or a boolean where JSON numbers belong."""
    value = data.get(key)
    number = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)
    if rgb and not (number(value) or (isinstance(value, list) and len(value) == 3 and all(map(number, value)))):
        raise InputError(f"\"{key}\" must be 3 numbers (a JSON list), got {_show(value)}")
    if not rgb and not number(value):
        raise InputError(f"\"{key}\" must be a number, got {_show(value)}")


register_when_jax(Material, ["albedo", "roughness", "metallic", "specular_f0", "f82_tint", "eta", "k"],
                  ["model", "fresnel"])   # pbrfit.tracing
