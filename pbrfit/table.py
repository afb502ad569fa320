"""F0 tables generated from physics, and from fits.

A row of the table integrates the spectral reflectance ``R(lambda)`` of a smooth surface (see
:mod:`pbrfit.ior`) over 380-780 nm in 5 nm steps against the CIE 1931 2 degree observer under
illuminant D65 (colour-science, ``method="Integration"``), converts XYZ to the chosen RGB
colour space (CAT02 adaptation where its white is not D65), and normalises each channel so that
a perfect reflector gives exactly 1. ``f0_linear`` is that linear RGB; ``f0_srgb`` is the linear
sRGB value encoded with the sRGB transfer function. Values outside [0, 1] are *out of gamut*:
they are reported, and clipped only on request.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import json
import os
import warnings
from collections.abc import Iterable
from typing import Any

import colour
import numpy as np

from .choices import F82_COS, check
from .errors import InputError, InputWarning
from .files import missing
from .ior import DEFAULT_SOURCES, f0_from_ior, fresnel_reflectance, refractive_index, resolve_source
from .material import F0_TABLE, Material, lookup_material

__all__ = ["COLOURSPACES", "DIELECTRICS", "F0Row", "FitRow", "LECTURE_METALS", "f0_table",
           "fits_table", "format_rows", "plot_swatches", "reflectance_to_rgb", "srgb_to_colourspace"]

#: Colour spaces a table can be made in (pbrfit name -> colour-science name).
COLOURSPACES = {"sRGB": "sRGB", "ACEScg": "ACEScg", "Display P3": "Display P3",
                "Rec.2020": "ITU-R BT.2020"}

SHAPE = colour.SpectralShape(380, 780, 5)
WAVELENGTHS = SHAPE.wavelengths

#: The lecture's dielectrics: a typical constant index, and the spectral source used when the
#: database has one (None: the constant index).
DIELECTRICS = {
    "water": (1.333, "main/H2O/Hale"),
    "plastic_low": (1.46, "main/SiO2/Malitson"),    # fused silica
    "plastic_high": (1.59, None),                   # polycarbonate
    "glass_high": (1.77, "main/Al2O3/Malitson"),    # ruby = corundum
    "diamond": (2.42, "main/C/Phillip"),
}
#: The lecture's metals as element symbols.
LECTURE_METALS = {"iron": "Fe", "copper": "Cu", "gold": "Au", "aluminium": "Al", "silver": "Ag"}
_NAMES = {"Au": "Gold", "Ag": "Silver", "Cu": "Copper", "Fe": "Iron", "Al": "Aluminium",
          "Cr": "Chromium", "Ni": "Nickel", "Ti": "Titanium", "Co": "Cobalt", "Pd": "Palladium",
          "V": "Vanadium", "Pt": "Platinum", "W": "Tungsten", "Mo": "Molybdenum", "Zn": "Zinc",
          "Pb": "Lead"}


@functools.cache
def _observer(colourspace: str):
    """CMFs, illuminant, its white point and the RGB of a perfect reflector."""
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy().align(SHAPE)
    illuminant = colour.SDS_ILLUMINANTS["D65"].copy().align(SHAPE)
    white_xyz = colour.sd_to_XYZ(_sd(np.ones(len(WAVELENGTHS))), cmfs, illuminant,
                                 method="Integration") / 100.0
    white_xy = colour.XYZ_to_xy(white_xyz)
    white_rgb = colour.XYZ_to_RGB(white_xyz, COLOURSPACES[colourspace], illuminant=white_xy,
                                  chromatic_adaptation_transform="CAT02")
    return cmfs, illuminant, white_xy, white_rgb


def _sd(values) -> colour.SpectralDistribution:
    return colour.SpectralDistribution(dict(zip(WAVELENGTHS, np.asarray(values, float))))


def reflectance_to_rgb(reflectance, colourspace: str = "sRGB") -> np.ndarray:
    """Linear RGB of a spectral reflectance sampled at 380, 385, ..., 780 nm (81 values),
    normalised so that a perfect reflector (R = 1 everywhere) gives exactly (1, 1, 1)."""
    check("colour space", colourspace, COLOURSPACES)
    cmfs, illuminant, white_xy, white_rgb = _observer(colourspace)
    xyz = colour.sd_to_XYZ(_sd(reflectance), cmfs, illuminant, method="Integration") / 100.0
    rgb = colour.XYZ_to_RGB(xyz, COLOURSPACES[colourspace], illuminant=white_xy,
                            chromatic_adaptation_transform="CAT02")
    return np.asarray(rgb / white_rgb, float)


@functools.cache
def _from_xyz(colourspace: str) -> np.ndarray:
    """The 3x3 matrix that :func:`reflectance_to_rgb` applies to a reflectance's XYZ (the
    colour space's own matrix from XYZ, CAT02, the normalisation to a perfect reflector)."""
    _, _, white_xy, white_rgb = _observer(colourspace)
    rgb = colour.XYZ_to_RGB(np.eye(3), COLOURSPACES[colourspace], illuminant=white_xy,
                            chromatic_adaptation_transform="CAT02")
    return np.asarray(rgb / white_rgb, float).T


def srgb_to_colourspace(rgb, colourspace: str) -> np.ndarray:
    """A table's linear sRGB colour in another of its colour spaces: the RGB there of the
    reflectance that gives ``rgb`` in sRGB (the inverse of the path :func:`reflectance_to_rgb`
    takes to sRGB, then its path to ``colourspace``; colour-science's sRGB matrices to and
    from XYZ are the standard's rounded ones, not each other's inverses, so the inverse is
    taken here). The lecture's F0 values are linear sRGB: compared in ACEScg they are first
    converted so."""
    check("colour space", colourspace, COLOURSPACES)
    rgb = np.asarray(rgb, float)
    if colourspace == "sRGB":
        return rgb
    xyz = np.linalg.solve(_from_xyz("sRGB"), rgb.reshape(-1, 3).T)
    return (_from_xyz(colourspace) @ xyz).T.reshape(rgb.shape)


@dataclasses.dataclass(frozen=True)
class F0Row:
    """One material of a generated table. Colours are in ``colourspace`` (linear), the
    lecture's F0 too (converted from the lecture's linear sRGB), except ``f0_srgb``, which is
    always sRGB, encoded; ``out_of_gamut`` is of ``colourspace``."""

    material: str                 # element symbol (metals) or common name (dielectrics)
    name: str
    kind: str                     # "metal" or "dielectric"
    source: str                   # database page (main/Au/Johnson) or "n = 1.59 (constant)"
    colourspace: str
    f0_linear: tuple[float, float, float]
    f0_srgb: tuple[float, float, float]
    f82_linear: tuple[float, float, float] | None
    out_of_gamut: bool
    clipped: bool
    lecture_f0: tuple[float, float, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for key in ("f0_linear", "f0_srgb", "f82_linear", "lecture_f0"):
            if d[key] is not None:
                d[key] = [round(float(v), 6) for v in d[key]]
        return d


def _row(material, name, kind, source, nk, colourspace, clip, lecture) -> F0Row:
    f0 = reflectance_to_rgb(f0_from_ior(nk), colourspace)
    f0_srgb_lin = f0 if colourspace == "sRGB" else reflectance_to_rgb(f0_from_ior(nk), "sRGB")
    f82 = reflectance_to_rgb(fresnel_reflectance(nk, F82_COS), colourspace) if kind == "metal" else None
    out = bool(np.any(f0 < 0) or np.any(f0 > 1) or (f82 is not None and (np.any(f82 < 0) or np.any(f82 > 1))))
    if clip:
        f0, f0_srgb_lin = np.clip(f0, 0, 1), np.clip(f0_srgb_lin, 0, 1)
        f82 = None if f82 is None else np.clip(f82, 0, 1)
    srgb = colour.cctf_encoding(f0_srgb_lin, function="sRGB")
    tup = lambda a: None if a is None else tuple(float(x) for x in a)
    lecture = None if lecture is None else srgb_to_colourspace(lecture, colourspace)
    return F0Row(material, name, kind, source, colourspace, tup(f0), tup(srgb), tup(f82), out,
                 bool(clip and out), tup(lecture))


def _lecture(key):
    return F0_TABLE[key].f0 if key in F0_TABLE else None


def _material_row(spec: str, colourspace: str, clip: bool) -> F0Row:
    """A row from a name: lecture material, element symbol, EL:Author, main/EL/Author or n=1.5."""
    text = spec.strip()
    if text.lower().startswith("n="):
        try:
            n = float(text[2:])
        except ValueError:
            raise InputError(f"bad index in {spec!r}; write it as n=1.52") from None
        if not n >= 1.0:
            raise InputError(f"index n must be >= 1 in {spec!r}")
        return _row(f"n={n:g}", f"Dielectric n = {n:g}", "dielectric", f"n = {n:g} (constant)",
                    np.full(len(WAVELENGTHS), n, complex), colourspace, clip, None)
    key = text.lower().replace(" ", "_").replace("-", "_")
    try:
        entry_key = next(k for k, v in F0_TABLE.items() if v is lookup_material(key))
    except InputError:
        entry_key = None
    if entry_key in DIELECTRICS:
        n, source = DIELECTRICS[entry_key]
        label = F0_TABLE[entry_key].label
        if source is None:
            nk, source = np.full(len(WAVELENGTHS), n, complex), f"n = {n:g} (constant)"
        else:
            nk = refractive_index(source, WAVELENGTHS)
        return _row(entry_key, label, "dielectric", source, nk, colourspace, clip, _lecture(entry_key))
    lecture_key = entry_key
    if entry_key in LECTURE_METALS:
        text = LECTURE_METALS[entry_key]
    source = resolve_source(text)
    element = source.split("/")[1]
    if lecture_key is None:
        lecture_key = next((k for k, el in LECTURE_METALS.items() if el == element), None)
    nk = refractive_index(source, WAVELENGTHS)
    return _row(element, _NAMES.get(element, element), "metal", source, nk, colourspace, clip,
                _lecture(lecture_key))


def default_materials() -> list[str]:
    """The lecture's ten materials in the lecture's order, then eleven more metals."""
    more = [el for el in DEFAULT_SOURCES if el not in LECTURE_METALS.values()]
    return list(F0_TABLE) + more


def f0_table(materials: Iterable[str] | None = None, *, colourspace: str = "sRGB",
             clip: bool = False) -> list[F0Row]:
    """Generate F0 (and F82 for metals) of ``materials`` from measured refractive indices.

    ``materials``: names of the lecture's table (``"gold"``), element symbols (``"Cr"``, with
    its default source), ``"Au:McPeak"`` or ``"main/Au/McPeak"`` for a given measurement, or
    ``"n=1.52"`` for a dielectric of constant index; default :func:`default_materials`.
    ``colourspace``: one of :data:`COLOURSPACES`. ``clip``: clip out-of-gamut values to [0, 1]
    (they are flagged either way).
    """
    check("colour space", colourspace, COLOURSPACES)
    if isinstance(materials, str):      # one name, not its letters
        materials = [materials]
    return [_material_row(m, colourspace, clip) for m in (default_materials() if materials is None else materials)]


# --- tables of fits -----------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class FitRow:
    """F0 and roughness recovered by one ``pbrfit fit --json`` result, with the truth when the
    fitted image has a ground-truth JSON beside it (as every image of ``data_synthetic/``)."""

    result: str
    image: str | None
    model: str
    geometry: str
    f0: tuple[float, float, float]
    roughness: float
    converged: bool
    truth_f0: tuple[float, float, float] | None = None
    truth_roughness: float | None = None
    #: The fitted curve's reflectance at 82 degrees (cos = 1/7), and a measured one to compare.
    f82: tuple[float, float, float] | None = None
    measured_f82: tuple[float, float, float] | None = None
    #: The result's status: "converged", "not converged" or "poor fit" (converged, but it does
    #: not explain its images).
    status: str = ""

    @property
    def f82_difference(self) -> float | None:
        if self.f82 is None or self.measured_f82 is None:
            return None
        return float(np.abs(np.subtract(self.f82, self.measured_f82)).max())

    @property
    def f0_error(self) -> float | None:
        return None if self.truth_f0 is None else float(np.abs(np.subtract(self.f0, self.truth_f0)).max())

    @property
    def roughness_error(self) -> float | None:
        return None if self.truth_roughness is None else abs(self.roughness - self.truth_roughness)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.update(f0_error=self.f0_error, roughness_error=self.roughness_error, f82_difference=self.f82_difference)
        return d


def _fitted_f82(d: dict) -> tuple[float, float, float] | None:
    """The reflectance at 82 degrees of a result's Fresnel curve (Schlick's, F82's or the conductor's)."""
    from .brdf import fresnel

    kind = d.get("fresnel", "schlick")
    params = {"schlick": None, "f82": d.get("f82_tint"), "conductor": (d.get("eta"), d.get("k"))}.get(kind)
    try:
        params = None if params is None else np.asarray(params, float) if kind == "f82" else \
            tuple(np.asarray(p, float) for p in params)
        return tuple(float(x) for x in np.asarray(fresnel(F82_COS, np.asarray(d["f0"], float), kind, params)))
    except (TypeError, ValueError, KeyError):
        return None


def _truth_beside(image: str | None, result_path: str):
    if not image:
        return None
    # pbrfit fit --json writes the image's path relative to the result's folder
    image = os.path.join(os.path.dirname(os.path.abspath(result_path)), image)
    # an image's NAME.json (data_synthetic/), or a simulated photograph set's truth.json
    folder = os.path.isdir(image)
    candidate = os.path.join(image, "truth.json") if folder else os.path.splitext(image)[0] + ".json"
    try:
        with open(candidate, encoding="utf-8") as f:
            data = json.load(f)
        return Material.from_dict(data["material" if folder else "truth"])
    except (OSError, ValueError, KeyError, TypeError, InputError):
        return None


def _records(path: str) -> list[tuple[str, dict]]:
    """The results in ``path`` with their labels: one ``pbrfit fit --json`` file, or a
    ``--jsonl`` file of several (each labelled ``path:input``; failed inputs and a torn last
    line are left out)."""
    try:
        with open(path, encoding="utf-8-sig") as f:
            text = f.read()
    except FileNotFoundError:
        raise missing(path, "fit result") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read fit result {path} ({e}); pass pbrfit fit --json or --jsonl files") from None
    try:
        return [(path, json.loads(text))]
    except ValueError:
        lines = text.splitlines()
    records, failed = [], []
    for i, line in enumerate(lines):
        try:
            d = json.loads(line)
        except ValueError:
            if i == len(lines) - 1 and records:      # a line still being written
                continue
            raise InputError(f"{path}, line {i + 1} is not JSON: not a pbrfit fit result; pass pbrfit fit --json "
                             "or --jsonl files") from None
        if isinstance(d, dict) and d.get("status") != "failed":
            records.append((f"{path}:{d.get('input', i + 1)}", d))
        elif isinstance(d, dict):
            failed.append(str(d.get("input", f"line {i + 1}")))
    if failed:
        warnings.warn(InputWarning(f"{path}: {len(failed)} failed inputs left out of the table ("
                                   f"{', '.join(failed[:3])}{' ...' if len(failed) > 3 else ''})"), stacklevel=3)
    return records


def _status(d: dict) -> str:
    """A result's status as the table shows it: a converged fit whose parameters are not all
    identifiable says so."""
    status = str(d.get("status") or ("converged" if d.get("converged") else "not converged"))
    return f"{status}, not identifiable" if status == "converged" and d.get("identifiable") is False else status


def fits_table(paths: Iterable[str], measured: str | None = None, colourspace: str = "sRGB") -> list[FitRow]:
    """Rows of F0, roughness and F82 from ``pbrfit fit --json`` files (or the lines of
    ``--jsonl`` files), each beside its truth; with ``measured`` (a material of
    :func:`f0_table`, e.g. ``"Au"``), beside that material's F82 from measured spectra, in
    ``colourspace`` (the one the fitted images are linear in)."""
    measured_f82 = None
    if measured is not None:
        row = f0_table([measured], colourspace=colourspace)[0]
        if row.f82_linear is None:
            raise InputError(f"{measured} is not a metal of the refractive index database: it has no F82 to "
                             "compare; pass a metal such as Au, Ag, Cu, Al, Cr")
        measured_f82 = row.f82_linear
    rows = []
    for path in paths:
        for label, d in _records(path):
            try:
                f0, roughness = tuple(float(v) for v in d["f0"]), float(d["roughness"])
            except (ValueError, KeyError, TypeError):
                raise InputError(f"{label} is not a pbrfit fit result (pbrfit fit --json); pass those files") \
                    from None
            truth = _truth_beside(d.get("image") or d.get("input"), path)
            rows.append(FitRow(label, d.get("image") or d.get("input"), d.get("model", "?"), d.get("geometry", "?"),
                               f0, roughness, bool(d.get("converged")),
                               None if truth is None else truth.f0,
                               None if truth is None else truth.roughness,
                               _fitted_f82(d), measured_f82,
                               _status(d)))
    return rows


# --- output -------------------------------------------------------------------------------

def _fmt(values, digits=2):
    return "—" if values is None else "(" + ", ".join(f"{v:.{digits}f}" for v in values) + ")"


def _hex(srgb) -> str:
    codes = np.clip(np.round(np.asarray(srgb) * 255), 0, 255).astype(int)
    return "#" + "".join(f"{c:02X}" for c in codes)


def format_rows(rows: list, fmt: str = "md", *, compare: bool = False) -> str:
    """Render F0 or fit rows as a Markdown table (``md``), ``csv`` or ``json``."""
    check("table format", fmt)
    if fmt == "json":
        return json.dumps([r.to_dict() for r in rows], indent=2) + "\n"
    fits = bool(rows) and isinstance(rows[0], FitRow)
    if fits:
        header = ["result", "model", "F0 (fit)", "roughness (fit)", "F0 (truth)", "roughness (truth)",
                  "max F0 error", "roughness error", "F82 (fit)", "status"]
        body = [[r.result, r.model, _fmt(r.f0, 4), f"{r.roughness:.4f}", _fmt(r.truth_f0, 4),
                 "—" if r.truth_roughness is None else f"{r.truth_roughness:.4f}",
                 "—" if r.f0_error is None else f"{r.f0_error:.2e}",
                 "—" if r.roughness_error is None else f"{r.roughness_error:.2e}",
                 _fmt(r.f82, 4), r.status if r.status == "converged" else r.status.upper()] for r in rows]
        if any(r.measured_f82 is not None for r in rows):
            header[-1:-1] = ["F82 (measured)", "max F82 difference"]
            for r, cells in zip(rows, body):
                cells[-1:-1] = [_fmt(r.measured_f82, 4),
                                "—" if r.f82_difference is None else f"{r.f82_difference:.2e}"]
    else:
        space = rows[0].colourspace if rows else "sRGB"
        header = ["Material", f"F0 (Linear {space})", "F0 (sRGB)", "Color", f"F82 (Linear {space})", "Source"]
        if compare:
            header += [f"Lecture F0 (Linear {space})", "Difference"]
        body = []
        for r in rows:
            cells = [r.name + (" *" if r.out_of_gamut else ""), _fmt(r.f0_linear), _fmt(r.f0_srgb),
                     _hex(np.clip(r.f0_srgb, 0, 1)), _fmt(r.f82_linear), r.source]
            if compare:
                diff = None if r.lecture_f0 is None else np.subtract(r.f0_linear, r.lecture_f0)
                cells += [_fmt(r.lecture_f0), "—" if diff is None else
                          "(" + ", ".join(f"{v:+.2f}" for v in diff) + ")"]
            body.append(cells)
    if fmt == "csv":
        buf = io.StringIO()
        writer = csv.writer(buf)
        if fits:
            writer.writerow(["result", "model", "geometry", "f0_r", "f0_g", "f0_b", "roughness",
                             "truth_f0_r", "truth_f0_g", "truth_f0_b", "truth_roughness",
                             "f0_error", "roughness_error", "converged", "status"])
            for r in rows:
                t = r.truth_f0 or (None,) * 3
                writer.writerow([r.result, r.model, r.geometry, *r.f0, r.roughness, *t,
                                 r.truth_roughness, r.f0_error, r.roughness_error, r.converged, r.status])
        else:
            writer.writerow(["material", "name", "kind", "source", "colourspace", "f0_r", "f0_g", "f0_b",
                             "f0_srgb_r", "f0_srgb_g", "f0_srgb_b", "f82_r", "f82_g", "f82_b",
                             "out_of_gamut", "lecture_f0_r", "lecture_f0_g", "lecture_f0_b"])
            for r in rows:
                writer.writerow([r.material, r.name, r.kind, r.source, r.colourspace, *r.f0_linear,
                                 *r.f0_srgb, *(r.f82_linear or (None,) * 3), r.out_of_gamut,
                                 *(r.lecture_f0 or (None,) * 3)])
        return buf.getvalue()
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    if not fits and any(r.out_of_gamut for r in rows):
        lines.append("")
        lines.append("\\* out of the colour space's gamut (a channel below 0 or above 1)"
                     + (": clipped" if any(r.clipped for r in rows) else ": not clipped (use --clip)"))
    return "\n".join(lines) + "\n"


def plot_swatches(path: str | os.PathLike, rows: list[F0Row], *, force: bool = False) -> None:
    """A chart of swatches: each material rendered as a small sphere by pbrfit's own renderer
    (roughness 0.45; metals with albedo = F0, dielectrics with a grey diffuse base) beside its
    F0 numbers and source."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.patches
    import matplotlib.pyplot as plt

    from .plot import save_figure, to_display
    from .scene import default_scene
    from .shading import render

    scene = default_scene(96)
    roughness = 0.45
    # white = the peak of a perfect mirror-white metal: highlights keep their colour
    white = float(render(Material.metallic_workflow((1, 1, 1), 1.0, roughness), scene).max())
    cols = 3
    nrows = -(-len(rows) // cols)
    fig, axes = plt.subplots(nrows, cols * 2, figsize=(cols * 4.2, nrows * 1.25),
                             gridspec_kw={"width_ratios": [1, 2.2] * cols})
    axes = np.atleast_2d(axes)
    for ax in axes.ravel():
        ax.axis("off")
    for i, r in enumerate(rows):
        f0 = tuple(float(v) for v in np.clip(r.f0_linear, 0, 1))
        m = (Material.metallic_workflow(f0, 1.0, roughness) if r.kind == "metal"
             else Material.specular_workflow(f0, (0.18, 0.18, 0.18), roughness))
        ax_img, ax_txt = axes[i // cols, 2 * (i % cols)], axes[i // cols, 2 * (i % cols) + 1]
        ax_img.imshow(to_display(render(m, scene), white))
        ax_txt.add_patch(matplotlib.patches.Rectangle((0.0, 0.2), 0.12, 0.6, transform=ax_txt.transAxes,
                                                      color=np.clip(r.f0_srgb, 0, 1)))
        ax_txt.text(0.17, 0.5, f"{r.name}{' *' if r.out_of_gamut else ''}\nF0 {_fmt(r.f0_linear)}\n"
                    f"sRGB {_fmt(r.f0_srgb)}\n{r.source}", va="center", fontsize=7, family="monospace")
    fig.suptitle(f"F0 from measured refractive indices (linear {rows[0].colourspace if rows else 'sRGB'}, "
                 "CIE 1931 2°, D65)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, force, dpi=110)
