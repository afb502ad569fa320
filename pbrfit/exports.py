"""Fitted materials in the formats of the tools people render with.

* **glTF 2.0** (``.gltf``): a UV sphere carrying the material. Metallic workflow:
  ``pbrMetallicRoughness`` (``baseColorFactor`` linear, ``metallicFactor``,
  ``roughnessFactor`` = roughness; glTF's alpha is roughness^2 as pbrfit's). Specular workflow:
  ``metallicFactor`` 0 with ``KHR_materials_ior`` (the index whose F0 is the mean of the fitted
  F0) and ``KHR_materials_specular`` (``specularColorFactor`` = F0 / that mean), which together
  reproduce the fitted RGB F0 (but weigh the diffuse by 1 - F's largest channel: said).
* **MaterialX** (``.mtlx``): a ``standard_surface`` node (``base_color``, ``metalness``,
  ``specular_roughness`` = roughness, ``specular_IOR``, ``specular_color``: a metal's edge
  colour, whose Gulbrandsen conductor follows Schlick's curve) and its material;
  a fit with the F82 or the conductor curve becomes an OpenPBR ``open_pbr_surface`` metal
  (``base_metalness`` 1, ``base_color`` = F0, ``specular_color`` = the F82 tint: OpenPBR's
  metal Fresnel is Hoffman's F82-tint curve, the same as pbrfit's; a conductor's tint is its
  exact F(82 deg) over Schlick's there), ``specular_roughness`` = roughness.
* **Mitsuba 3** (``.xml`` whose root is one ``<bsdf version="3.0.0">``, and
  :func:`mitsuba_dict`): ``principled`` (``roughness``; Mitsuba's alpha = roughness^2), or
  ``roughconductor`` (the ``eta``, ``k`` nearest Schlick's curve) / ``roughplastic`` (whose
  diffuse is not Lambert's: said, with its size) with ``alpha = max(roughness^2, ALPHA_MIN)`` written
  out (:attr:`~pbrfit.material.Material.alpha`, as pbrfit renders it); a fit with the conductor
  curve, or the F82 curve (the conductor of the same reflectance head-on and at 82 degrees), is a
  ``roughconductor`` with its ``eta`` and ``k``.
* **JSON**: pbrfit's own result (``pbrfit fit --json``).

Nothing is clamped silently: where a format cannot hold a value, the export says what was lost.
"""

from __future__ import annotations

import base64
import json
import os
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from .choices import ALPHA_MIN, F82_COS, check
from .conventions import f0_to_ior
from .errors import InputError
from .files import missing, write_text
from .ior import f0_from_ior, fresnel_reflectance
from .material import Material, check_material_dict
from .result import SCHEMA

__all__ = ["FORMATS", "SCHEMA", "export", "f82_tint_of", "gltf_document", "load_result", "materialx_document",
           "mitsuba_dict", "mitsuba_xml"]

#: Export formats by name, and the extension each is written with.
FORMATS = {"gltf": ".gltf", "materialx": ".mtlx", "mitsuba": ".xml", "json": ".json"}


def _clamped(data: dict[str, Any], warnings: list[str]) -> dict[str, Any]:
    """The material fields of a result, clamped to [0, 1] with a warning for each change."""
    out = dict(data)
    for key in ("albedo", "f0", "diffuse", "metallic", "roughness"):
        value = data.get(key)
        if value is None:
            continue
        arr = np.asarray(value, float)
        clipped = np.clip(arr, 0.0, 1.0)
        if not np.array_equal(arr, clipped):
            warnings.append(f"{key} {np.round(arr, 4).tolist()} is outside [0, 1]: clamped to "
                            f"{np.round(clipped, 4).tolist()}")
            out[key] = clipped.tolist() if arr.ndim else float(clipped)
    return out


def load_result(path: str, warnings: list[str] | None = None) -> tuple[Material, dict[str, Any]]:
    """The fitted material of a ``pbrfit fit --json`` file, and the whole JSON. Values outside
    [0, 1] are clamped (in both), each with a message in ``warnings``."""
    text = None
    try:
        with open(path, encoding="utf-8-sig") as f:
            text = f.read()
        data = json.loads(text)
    except FileNotFoundError:
        raise missing(path, "result file") from None
    except (OSError, ValueError) as e:
        lines = _result_lines(text) if text is not None else 0
        if lines > 1:
            raise InputError(f"{path} holds {lines} results, one per line (a --jsonl file): export takes one; write "
                             f"its line to a file of its own (e.g. the second: sed -n 2p {path} > one.json)") from None
        raise InputError(f"cannot read result file {path} ({e}); pass the JSON of pbrfit fit --json") from None
    if not isinstance(data, dict):
        raise InputError(f"{path} is not a pbrfit fit result; pass the JSON of pbrfit fit --json")
    if isinstance(data.get("uniform_fit"), dict) and "files" in data:     # a maps.json: its uniform fit
        warnings = [] if warnings is None else warnings
        warnings.append(f"{path} holds per-pixel maps (material.gltf beside it is theirs); exported: their uniform "
                        "fit")
        data = data["uniform_fit"]
    schema = data.get("schema", SCHEMA)
    if schema != SCHEMA:
        raise InputError(f"{path} has schema {schema!r}, this pbrfit reads {SCHEMA!r}; refit with this version")
    warnings = [] if warnings is None else warnings
    try:
        check_material_dict(data)        # the fields' types, before clamping reads them
        data = _clamped(data, warnings)
        return Material.from_dict(data), data
    except InputError as e:
        raise InputError(f"{path} is not a pbrfit fit result: {e}; pass the JSON of pbrfit fit --json") from None


def _result_lines(text: str) -> int:
    """How many lines of ``text`` are JSON objects (a ``--jsonl`` file's results), 0 if any is not."""
    lines = [line for line in text.splitlines() if line.strip()]
    try:
        return len(lines) if all(isinstance(json.loads(line), dict) for line in lines) else 0
    except ValueError:
        return 0


def _dielectric_f0(material: Material, warnings: list[str], reference=np.mean):
    """Scalar IOR and RGB tint that reproduce a specular-workflow F0: the index of its
    ``reference`` (its mean, or its largest channel for a tint within [0, 1]) and F0 over it."""
    f0 = np.asarray(material.f0, float)
    ref = float(np.clip(reference(f0), 1e-6, 0.999))
    if reference(f0) >= 0.999:
        warnings.append(f"F0 {f0.round(4).tolist()} has no dielectric index of refraction; exported as F0 0.999")
    return float(f0_to_ior(ref)), f0 / ref, ref


# --- glTF -----------------------------------------------------------------------------------

def _uv_sphere(n_lat: int = 32, n_lon: int = 64):
    theta = np.linspace(0.0, np.pi, n_lat + 1)
    phi = np.linspace(0.0, 2 * np.pi, n_lon + 1)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    normals = np.stack([np.sin(t) * np.cos(p), np.cos(t), -np.sin(t) * np.sin(p)], -1).reshape(-1, 3)
    idx = np.arange((n_lat + 1) * (n_lon + 1)).reshape(n_lat + 1, n_lon + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    tris = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return normals.astype(np.float32), tris.astype(np.uint16)


def gltf_document(material: Material, name: str = "pbrfit material", warnings: list[str] | None = None):
    """A ``pygltflib.GLTF2`` asset: a unit UV sphere with the material, buffers embedded."""
    import pygltflib as g

    warnings = [] if warnings is None else warnings
    normals, tris = _uv_sphere()
    pos_bytes, idx_bytes = normals.tobytes(), tris.tobytes()
    blob = pos_bytes + idx_bytes
    extensions, used = {}, []
    if material.model == "metallic":
        pbr = g.PbrMetallicRoughness(baseColorFactor=[*map(float, material.albedo), 1.0],
                                     metallicFactor=float(material.metallic),
                                     roughnessFactor=float(material.roughness))
    else:
        ior, tint, _ = _dielectric_f0(material, warnings)
        pbr = g.PbrMetallicRoughness(baseColorFactor=[*map(float, material.albedo), 1.0],
                                     metallicFactor=0.0, roughnessFactor=float(material.roughness))
        extensions = {"KHR_materials_ior": {"ior": ior},
                      "KHR_materials_specular": {"specularFactor": 1.0,
                                                 "specularColorFactor": [float(v) for v in tint]}}
        used = list(extensions)
        weight = 1.0 - max(material.f0)        # the extension's diffuse weight head-on: 1 - max_value(F)
        if max(material.albedo) > 0.01 and np.ptp(material.f0) > 0.01:
            warnings.append(f"KHR_materials_specular weighs the diffuse by 1 - the largest channel of F, not per "
                            f"channel: head-on F0 {_rgb_text(material.f0)} scales it by {weight:.3f} in every "
                            f"channel where pbrfit's scales it by {_rgb_text(1.0 - np.asarray(material.f0))}")
    doc = g.GLTF2(
        asset=g.Asset(version="2.0", generator="pbrfit"),
        scene=0, scenes=[g.Scene(nodes=[0])], nodes=[g.Node(mesh=0, name="sphere")],
        meshes=[g.Mesh(name="sphere", primitives=[g.Primitive(
            attributes=g.Attributes(POSITION=0, NORMAL=1), indices=2, material=0)])],
        materials=[g.Material(name=name, pbrMetallicRoughness=pbr, extensions=extensions)],
        extensionsUsed=used,
        buffers=[g.Buffer(byteLength=len(blob),
                          uri="data:application/octet-stream;base64," + base64.b64encode(blob).decode())],
        bufferViews=[g.BufferView(buffer=0, byteOffset=0, byteLength=len(pos_bytes), byteStride=12,
                                  target=g.ARRAY_BUFFER),
                     g.BufferView(buffer=0, byteOffset=len(pos_bytes), byteLength=len(idx_bytes),
                                  target=g.ELEMENT_ARRAY_BUFFER)],
        accessors=[g.Accessor(bufferView=0, componentType=g.FLOAT, count=len(normals), type=g.VEC3,
                              min=normals.min(0).tolist(), max=normals.max(0).tolist()),
                   g.Accessor(bufferView=0, componentType=g.FLOAT, count=len(normals), type=g.VEC3),
                   g.Accessor(bufferView=1, componentType=g.UNSIGNED_SHORT, count=tris.size, type=g.SCALAR)],
    )
    return doc


# --- MaterialX ------------------------------------------------------------------------------

def f82_tint_of(material: Material) -> np.ndarray:
    """The F82 tint of a material's Fresnel curve: its own (F82 curve), the exact ``F(1/7)``
    of its ``eta + i k`` over Schlick's of its F0 there (conductor), 1 (Schlick)."""
    if material.fresnel == "f82":
        return np.asarray(material.f82_tint, np.float64)
    if material.fresnel != "conductor":
        return np.ones(3)
    from .brdf import schlick_82  # plain arithmetic: on these float64 arrays, NumPy's

    n = np.asarray(material.eta, np.float64) + 1j * np.asarray(material.k, np.float64)
    return fresnel_reflectance(n, F82_COS) / schlick_82(f0_from_ior(n))


def _open_pbr(doc, material: Material, name: str, warnings: list[str]):
    """The ``open_pbr_surface`` metal of an F82 or conductor fit."""
    import MaterialX as mx

    shader = doc.addNode("open_pbr_surface", f"{name}_surface", "surfaceshader")
    tint = f82_tint_of(material)
    if np.any(tint > 1.0):
        warnings.append(f"OpenPBR's specular_color is a colour in [0, 1]; the F82 tint {_rgb_text(tint)} is "
                        "written as it is (a renderer may clamp it)")
    diffuse = np.asarray(material.albedo, np.float64)
    if np.any(diffuse > 0.01):
        warnings.append(f"OpenPBR's metal has no diffuse lobe: the fitted diffuse colour {_rgb_text(diffuse)} is "
                        "not written")
    shader.setInputValue("base_weight", 1.0)
    shader.setInputValue("base_metalness", 1.0)
    shader.setInputValue("base_color", mx.Color3(*map(float, material.f0)))
    shader.setInputValue("specular_weight", 1.0)
    shader.setInputValue("specular_color", mx.Color3(*map(float, tint)))
    shader.setInputValue("specular_roughness", float(material.roughness))
    return shader


def _rgb_text(values) -> str:
    """Three values to four significant digits: enough to show what a warning is about (an F82
    tint of 1.003 is past 1, which three digits round to 1)."""
    return "(" + ", ".join(f"{v:.4g}" for v in values) + ")"


#: The largest F0 a specular-workflow fit exports to ``standard_surface`` as a dielectric: index 3,
#: ``specular_IOR``'s soft maximum. Above it the fit is a metal (``metalness`` 1, ``base_color`` =
#: F0), where it was a dielectric of index up to ~4000 with a tint that scaled every angle.
DIELECTRIC_F0_MAX = 0.25


def materialx_document(material: Material, name: str = "pbrfit_material", warnings: list[str] | None = None):
    """A ``MaterialX.Document`` with a ``standard_surface`` shader (or, for a fit with the F82 or
    conductor curve, an ``open_pbr_surface`` metal) and a surface material.

    A metal (``metalness`` above 0, or a specular-workflow F0 above :data:`DIELECTRIC_F0_MAX`)
    gets the ``specular_color`` that is ``standard_surface``'s edge colour: the edge tint whose
    Gulbrandsen conductor follows Schlick's curve of the F0 (:func:`pbrfit.edgetint.schlick_edge_tint`,
    within 0.033 at every angle, 0.009 for F0 above 0.5), where its default 1 was 0.22 too bright
    at 74 degrees for gold's blue."""
    import MaterialX as mx

    warnings = [] if warnings is None else warnings
    doc = mx.createDocument()
    if material.fresnel != "schlick":
        doc.addMaterialNode(name, _open_pbr(doc, material, name, warnings))
        return doc
    shader = doc.addNode("standard_surface", f"{name}_surface", "surfaceshader")
    shader.setInputValue("base", 1.0)
    shader.setInputValue("specular_roughness", float(material.roughness))
    metal_f0 = None
    if material.model == "metallic":
        shader.setInputValue("base_color", mx.Color3(*map(float, material.albedo)))
        shader.setInputValue("metalness", float(material.metallic))
        shader.setInputValue("specular_IOR", 1.5)   # the metallic workflow's F0 = 0.04
        metal_f0 = np.asarray(material.albedo, np.float64) if material.metallic > 0 else None
    elif max(material.f0) > DIELECTRIC_F0_MAX:
        metal_f0 = np.asarray(material.f0, np.float64)
        warnings.append(f"F0 {_rgb_text(metal_f0)} is past a dielectric's index 3 (F0 {DIELECTRIC_F0_MAX}): "
                        "exported to standard_surface as a metal (metalness 1, base_color = F0)")
        if max(material.albedo) > 0.01:
            warnings.append(f"standard_surface's metal has no diffuse lobe: the fitted diffuse colour "
                            f"{_rgb_text(material.albedo)} is not written")
        shader.setInputValue("base_color", mx.Color3(*map(float, metal_f0)))
        shader.setInputValue("metalness", 1.0)
    else:
        ior, tint = _standard_surface_f0(material, warnings)
        shader.setInputValue("base_color", mx.Color3(*map(float, material.albedo)))
        shader.setInputValue("metalness", 0.0)
        shader.setInputValue("specular_IOR", ior)
        shader.setInputValue("specular_color", mx.Color3(*map(float, tint)))
    if metal_f0 is not None:
        shader.setInputValue("specular_color", mx.Color3(*map(float, _standard_surface_edge(material, metal_f0,
                                                                                              warnings))))
    doc.addMaterialNode(name, shader)
    return doc


def _standard_surface_edge(material: Material, f0: np.ndarray, warnings: list[str]) -> np.ndarray:
    """The ``specular_color`` of a ``standard_surface`` metal of reflectivity ``f0``: the edge
    colour of its artistic IOR whose conductor follows Schlick's curve of ``f0``; with what
    ``standard_surface`` does otherwise than pbrfit said (its clamp of ``f0``, the linear mix of a
    partly metallic fit)."""
    from .edgetint import MATERIALX_F0_MAX, schlick_edge_tint

    edge = schlick_edge_tint(f0, MATERIALX_F0_MAX)
    if f0.max() > MATERIALX_F0_MAX:
        warnings.append(f"standard_surface's artistic IOR clamps the metal's reflectivity to {MATERIALX_F0_MAX}: "
                        f"F0 {_rgb_text(f0)} renders as {_rgb_text(np.minimum(f0, MATERIALX_F0_MAX))} head-on")
    if material.model == "metallic" and 0.0 < material.metallic < 1.0:
        warnings.append(f"standard_surface mixes a metal and a dielectric linearly by metalness "
                        f"{material.metallic:.3f}, where pbrfit has one Schlick curve of F0 mix(0.04, albedo, "
                        "metallic) and weighs the diffuse by (1 - F)(1 - metallic); and specular_color, the metal's "
                        "edge tint "
                        f"{_rgb_text(edge)}, also tints the dielectric's reflection: a partly metallic fit renders "
                        "otherwise than pbrfit's")
    return edge


def _standard_surface_f0(material: Material, warnings: list[str]):
    """``specular_IOR`` and ``specular_color`` of a specular-workflow F0: the index of its
    largest channel and the tint F0 / that channel, so that the tint is a colour in [0, 1] as
    ``standard_surface`` declares it (``uimax`` 1) and F0 is exact head-on. The tint scales the
    dielectric's reflection at every angle (it is ``dielectric_bsdf``'s ``tint``), so that a
    coloured F0 also tints the grazing reflection, which the export says."""
    ior, tint, _ = _dielectric_f0(material, warnings, np.max)
    tint = np.clip(tint, 0.0, 1.0)
    if np.ptp(tint) > 1e-3:
        warnings.append(f"standard_surface's specular_color tints the reflection at every angle: F0 "
                        f"{_rgb_text(material.f0)} is exact head-on, but the grazing reflection is {_rgb_text(tint)} "
                        "where the fit's is 1 (glTF's KHR_materials_specular keeps it)")
    return ior, tint


def validate_materialx(text: str) -> tuple[bool, str]:
    """Validate a MaterialX document against the standard libraries shipped with ``materialx``."""
    import MaterialX as mx

    stdlib = mx.createDocument()
    mx.loadLibraries(mx.getDefaultDataLibraryFolders(), mx.getDefaultDataSearchPath(), stdlib)
    doc = mx.createDocument()
    mx.readFromXmlString(doc, text)
    doc.importLibrary(stdlib)
    return doc.validate()


# --- Mitsuba 3 ------------------------------------------------------------------------------

def mitsuba_dict(material: Material, bsdf: str = "principled", warnings: list[str] | None = None) -> dict:
    """The material as a Mitsuba 3 plugin dict (``mitsuba.load_dict`` reads it).

    ``bsdf="principled"`` (default) keeps the metallic workflow; ``"rough"`` chooses
    ``roughconductor`` for a metal (metallic >= 0.5) and ``roughplastic`` otherwise, with
    ``alpha`` = :attr:`Material.alpha` (``roughness^2`` floored at ``ALPHA_MIN``, as pbrfit renders
    it: these two take alpha as given). A material of the exact conductor curve is always a
    ``roughconductor`` with its ``eta`` and ``k``, and one of the F82 curve with those of the
    conductor that reflects as it does head-on and at 82 degrees. A Schlick metal's
    ``roughconductor`` has the ``eta``, ``k`` whose exact curve is nearest Schlick's of its F0
    (:func:`pbrfit.edgetint.schlick_edge_tint`: within 0.033 at every angle, 0.025 for gold's blue
    towards 85 degrees, 0.009 for F0 above 0.5), where ``specular_reflectance`` = F0 had a constant
    Fresnel (gold's blue 0.29 at 80 degrees, Schlick's 0.56). A specular-workflow F0 above
    :data:`DIELECTRIC_F0_MAX` (index 3) is a metal in both: principled's ``metallic`` 1 with
    ``base_color`` = F0, or that ``roughconductor``.
    """
    warnings = [] if warnings is None else warnings
    rgb = lambda v: {"type": "rgb", "value": [float(x) for x in v]}
    alpha = float(material.alpha)
    if material.fresnel in ("conductor", "f82"):    # a metal's curve: Mitsuba's exact conductor, whatever bsdf says
        if max(material.albedo) > 0:
            warnings.append(f"roughconductor has no diffuse lobe: the fitted diffuse "
                            f"{np.round(material.albedo, 4).tolist()} is left out")
        if material.fresnel == "conductor":
            eta, k = material.eta, material.k
        else:
            eta, k = _conductor_of_f82(material, warnings)
        return {"type": "roughconductor", "distribution": "ggx", "alpha": alpha, "eta": rgb(eta), "k": rgb(k)}
    metal_f0 = material.model == "specular" and max(material.f0) > DIELECTRIC_F0_MAX
    if metal_f0:
        warnings.append(f"F0 {_rgb_text(material.f0)} is past a dielectric's index 3 (F0 {DIELECTRIC_F0_MAX}): "
                        "exported as a metal" + (f"; its diffuse {_rgb_text(material.albedo)} is lost"
                                                 if max(material.albedo) > 0.01 else ""))
    if bsdf == "principled":
        d = {"type": "principled", "base_color": rgb(material.albedo), "roughness": float(material.roughness)}
        if material.model == "metallic":
            d.update(metallic=float(material.metallic), specular=0.5)   # specular 0.5: F0 0.04
            if 0.0 < material.metallic < 1.0:
                warnings.append(f"Mitsuba's principled BSDF blends a metal and a dielectric by metallic "
                                f"{material.metallic:.3f} (its diffuse Disney's), where pbrfit has one Schlick curve "
                                "of F0 mix(0.04, albedo, metallic) and weighs the diffuse by (1 - F)(1 - metallic): a "
                                "partly metallic fit renders otherwise (albedo (0.9, 0.6, 0.2), metallic 0.5: red "
                                "1.10x head-on, 1.53x away from the highlight, where the diffuse dominates)")
        elif metal_f0:
            d.update(base_color=rgb(material.f0), metallic=1.0)
        else:
            ior, tint, mean = _dielectric_f0(material, warnings)
            if np.ptp(material.f0) > 1e-3:
                warnings.append(f"Mitsuba's principled BSDF has one index of refraction: the tint of F0 "
                                f"{np.round(material.f0, 4).tolist()} is lost (exported as its mean {mean:.4f})")
            d.update(metallic=0.0, eta=ior)
        return d
    check("Mitsuba BSDF", bsdf)
    metallic = 1.0 if metal_f0 or (material.model == "metallic" and material.metallic >= 0.5) else 0.0
    if material.model == "metallic" and material.metallic not in (0.0, 1.0):
        lost = (f"its diffuse albedo (1 - metallic) {_rgb_text(material.diffuse)} is lost" if metallic else
                f"its F0 {_rgb_text(material.f0)} is written as 0.04")
        warnings.append(f"roughconductor/roughplastic cannot mix metal and dielectric: metallic "
                        f"{material.metallic:.3f} exported as {metallic:g}: {lost}")
    if metallic:
        from .edgetint import artistic_ior, schlick_edge_tint

        f0 = np.asarray(material.f0, np.float64)
        eta, k = artistic_ior(f0, schlick_edge_tint(f0))
        return {"type": "roughconductor", "distribution": "ggx", "alpha": alpha, "eta": rgb(eta), "k": rgb(k)}
    ior, _, mean = _dielectric_f0(material, warnings) if material.model == "specular" else (1.5, None, 0.04)
    if material.model == "specular" and np.ptp(material.f0) > 1e-3:
        warnings.append(f"roughplastic has one index of refraction: the tint of F0 "
                        f"{np.round(material.f0, 4).tolist()} is lost (exported as its mean {mean:.4f})")
    if max(material.diffuse) > 0.01:
        warnings.append(_roughplastic_diffuse(material.roughness, ior))
    return {"type": "roughplastic", "distribution": "ggx", "alpha": alpha, "int_ior": ior,
            "diffuse_reflectance": rgb(material.diffuse)}


def _roughplastic_diffuse(roughness: float, ior: float) -> str:
    """The warning that roughplastic's diffuse is not pbrfit's, with its measured size
    (:func:`pbrfit.roughplastic.diffuse_ratio`): no factor of diffuse_reflectance makes it
    Lambert's at every angle, so the fitted one is written as it is."""
    from .roughplastic import diffuse_ratio

    head_on, at_60 = diffuse_ratio(roughness, ior)
    return (f"roughplastic's diffuse is not pbrfit's Lambert term times (1 - F): Mitsuba adds internal scattering, "
            f"1/eta^2 and a rough interface's transmittance, so at roughness {roughness:.3g} and int_ior {ior:.3g} "
            f"it is {head_on:.2f}x pbrfit's head-on and {at_60:.2f}x with light and view at 60 degrees (measured "
            "with Mitsuba 3.9); diffuse_reflectance is written as fitted")


def _conductor_of_f82(material: Material, warnings: list[str]):
    """The conductor ``(eta, k)`` whose exact curve has an F82 fit's reflectance head-on (F0)
    and at 82 degrees (its tint times Schlick's there): Mitsuba's ``roughconductor`` keeps both,
    where its ``principled`` BSDF would keep one index of refraction and lose F0's tint."""
    from .brdf import conductor_from_f0_f82, fresnel_conductor, fresnel_f82

    f0, tint = np.asarray(material.f0, np.float64), np.asarray(material.f82_tint, np.float64)
    f82 = np.asarray(fresnel_f82(F82_COS, f0, tint), np.float64).reshape(3)
    eta, k = (np.asarray(x, np.float64) for x in conductor_from_f0_f82(np.clip(f0, 0.0, 0.9999), f82))
    reached = np.asarray(fresnel_conductor(F82_COS, eta, k), np.float64).reshape(3)
    if np.abs(reached - f82).max() > 1e-3:
        warnings.append(f"no conductor of F0 {_rgb_text(f0)} reaches the fit's reflectance at 82 degrees "
                        f"{_rgb_text(f82)}: written with the nearest, {_rgb_text(reached)}")
    return eta, k


def mitsuba_xml(material: Material, bsdf: str = "principled", warnings: list[str] | None = None) -> str:
    """The Mitsuba dict written as an XML file whose root is one ``<bsdf version="3.0.0">``."""
    d = mitsuba_dict(material, bsdf, warnings)
    lines = [f'<bsdf version="3.0.0" type={quoteattr(d["type"])}>',
             f"    <!-- pbrfit: roughness {material.roughness:.6g}, alpha = max(roughness^2, {ALPHA_MIN:g}) = "
             f"{material.alpha:.6g}; colours linear RGB -->"]
    for key, value in d.items():
        if key == "type":
            continue
        if isinstance(value, dict):
            lines.append(f'    <rgb name="{key}" value="{", ".join(f"{v:.6g}" for v in value["value"])}"/>')
        elif isinstance(value, str):
            lines.append(f'    <string name="{key}" value={quoteattr(value)}/>')
        else:
            lines.append(f'    <float name="{key}" value="{value:.6g}"/>')
    lines.append("</bsdf>")
    return "\n".join(lines) + "\n"


# --- one entry point ------------------------------------------------------------------------

def format_of(path: str, fmt: str | None = None, *, option: str | None = "fmt=") -> str:
    """The export format of ``path``: ``fmt`` when given (and the extension is not another
    format's), else the one its extension names. ``option`` is how the caller chooses a format
    explicitly (``"--to"`` on the command line, None where it cannot), for the message."""
    ext = os.path.splitext(path)[1].lower()
    by_ext = {e: name for name, e in FORMATS.items()}
    if fmt:
        check("export format", fmt, FORMATS)
        if ext in by_ext and by_ext[ext] != fmt:
            raise InputError(f"{path} is named as a {by_ext[ext]} file ({ext}) but the format asked for is {fmt}; "
                             f"name it {FORMATS[fmt]} or ask for {by_ext[ext]}")
        return fmt
    if ext in by_ext:
        return by_ext[ext]
    choose = f", or pass {option}" if option else ""
    raise InputError(f"cannot tell the export format of {path}; name it .gltf, .mtlx, .xml (Mitsuba 3) or .json"
                     + choose)


def export(material: Material, path: str, fmt: str | None = None, *, result: dict | None = None,
           mitsuba_bsdf: str = "principled", force: bool = False) -> list[str]:
    """Write ``material`` to ``path`` in ``fmt`` (default: from the extension); returns the
    warnings about what the format could not hold. The file is written atomically."""
    fmt = format_of(path, fmt)
    warnings: list[str] = []
    if material.fresnel in ("f82", "conductor") and fmt == "gltf":
        what = "F82 tint" if material.fresnel == "f82" else "complex index (eta, k)"
        warnings.append(f"the {fmt} export does not carry the fitted {what}: written with the material's F0 "
                        "under Schlick's curve (MaterialX's OpenPBR carries it: --to materialx)")
    elif material.fresnel == "conductor" and fmt == "materialx":
        warnings.append("OpenPBR carries a conductor as F0 and its F82 tint (Hoffman's curve), not eta and k: "
                        "Mitsuba's roughconductor (--to mitsuba) keeps the exact curve")
    if fmt == "gltf":
        doc = gltf_document(material, warnings=warnings)
        text = doc.to_json()
    elif fmt == "materialx":
        import MaterialX as mx
        text = mx.writeToXmlString(materialx_document(material, warnings=warnings))
    elif fmt == "mitsuba":
        text = mitsuba_xml(material, mitsuba_bsdf, warnings)
    else:
        text = json.dumps(result if result is not None else {"schema": SCHEMA, **material.to_dict()},
                          indent=2) + "\n"
    write_text(path, text, force=force)
    return warnings
