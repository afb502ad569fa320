"""The ``pbrfit`` command line's arguments: one function per command adds its own.

Imports neither JAX nor the commands, so that ``pbrfit --help`` answers at once; each
command's ``func`` names its function in :mod:`pbrfit.cli.commands`.
"""

from __future__ import annotations

import argparse
import textwrap

from ..choices import FRESNELS, GEOMETRIES, LOSSES, MODELS, SCALES
from ..material import F0_TABLE

__all__ = ["build_parser"]

_EPILOG_RENDER = """\
examples:
  pbrfit render --material gold --roughness 0.35 -o gold.exr
  pbrfit render --albedo 0.8,0.2,0.1 --metallic 0 --roughness 0.5 --noise 0.01 -o red.png
  pbrfit render --f0 0.05,0.05,0.05 --diffuse 0.1,0.4,0.7 --roughness 0.3 --scene s.json -o b.tif
"""
_EPILOG_FIT = """\
examples:
  pbrfit fit gold.exr
  pbrfit fit photo.png --scene lights.json --model specular --json result.json --plot fit.png
  pbrfit fit diligent_ball/ --holdout 0.5 --json ball.json     # a folder of photographs
  pbrfit fit dataset.json --scale white-balance --loss cauchy
  pbrfit fit bumps.exr --scene lights.json --normals normals.exr   # any shape: its normal map
  pbrfit fit diligent_cat/ --maps cat_maps/ --holdout 0.2          # per-pixel maps (Normal_gt.mat)
"""
_EPILOG_CALIBRATE = """\
example:
  pbrfit calibrate-lights chrome/ -o light_directions.txt
  pbrfit calibrate-lights chrome/ --focal-px 1850 --principal-px 612,512 -o light_directions.txt
"""
_EPILOG_EXPORT = """\
examples:
  pbrfit export gold.json -o gold.gltf
  pbrfit export gold.json --to mitsuba --mitsuba-bsdf rough -o gold.xml
"""
_EPILOG_CONVERT = """\
examples:
  pbrfit convert --roughness 0.5
  pbrfit convert --srgb 1,0.86,0.57 --f0 0.04
"""
_EPILOG_TABLE = """\
examples:
  pbrfit table                                   # the lecture's table, regenerated, + 11 metals
  pbrfit table --compare                         # beside the lecture's values
  pbrfit table --material Au:McPeak --material Cu --colourspace ACEScg --format json
  pbrfit table --list-sources Au
  pbrfit table --plot swatches.png -o table.md
  pbrfit table --from-fits results/*.json
"""
_EPILOG_DEMO = """\
example:
  pbrfit demo --plot demo.png
"""


def _floats(text: str) -> list[float]:
    """Comma-separated numbers; none when any is not a number."""
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        return []


def _rgb(text: str) -> tuple[float, float, float]:
    values = _floats(text)
    if len(values) == 1:
        values = values * 3
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected r,g,b (three numbers), got {text!r}")
    return tuple(values)

def _xy(text: str) -> tuple[float, float]:
    values = _floats(text)
    if len(values) != 2:
        raise argparse.ArgumentTypeError(f"expected x,y (two numbers), got {text!r}")
    return tuple(values)


class _Parser(argparse.ArgumentParser):
    """argparse's parser, whose usage errors are one line as pbrfit's others are (``pbrfit:
    error: WHAT; HOW TO FIX``) rather than the usage block and then the error; exit code 2.
    The commands' parsers are of this class too (argparse makes them of their parent's)."""

    def error(self, message):
        self.exit(2, f"pbrfit: error: {message}; see {self.prog} --help\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="pbrfit",
        description="Recover PBR material parameters (F0, albedo, metallic, roughness) from images "
                    "of a sphere under known lights.",
        epilog=textwrap.dedent("""\
            exit codes: 0 ok; 1 internal error (a bug: rerun with --debug and report it); 2 bad input
            (with several inputs: any of them failed); 3 the fit did not converge or is a poor fit
            (it does not explain its images), or, with --strict, is not identifiable; 130 interrupted
            (Ctrl-C)"""),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    from .. import __version__
    parser.add_argument("--version", action="version", version=f"pbrfit {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _render(sub)
    _fit(sub)
    _demo(sub)
    _export(sub)
    _convert(sub)
    _calibrate(sub)
    _table(sub)
    return parser


def _command(sub, name, func, help, epilog, description):
    p = sub.add_parser(name, help=help, epilog=epilog, description=description,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.set_defaults(func=func)
    return p


def _common(p):
    p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks of errors")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")


def _geometry(p):
    p.add_argument("--geometry", default="schlick-ggx", metavar="{" + ",".join(GEOMETRIES) + "}",
                   help="shadowing-masking term (default: the lecture's schlick-ggx)")


def _render(sub):
    r = _command(sub, "render", "cmd_render", "render a material on the scene's sphere to an image file",
                _EPILOG_RENDER,
                "Render the scene's sphere. Colours are linear RGB in [0, 1].")
    r.add_argument("--material", help=f"a material of the lecture's F0 table: {', '.join(F0_TABLE)}")
    r.add_argument("--roughness", type=float, default=0.5,
                   help="perceptual roughness in [0, 1], alpha = roughness^2 (default 0.5)")
    r.add_argument("--albedo", type=_rgb, help="metallic workflow: albedo r,g,b (linear)")
    r.add_argument("--metallic", type=float, help="metallic workflow: metallic in [0, 1]")
    r.add_argument("--f0", type=_rgb, help="specular workflow: F0 r,g,b (linear)")
    r.add_argument("--diffuse", type=_rgb, help="specular workflow: diffuse albedo r,g,b (linear)")
    r.add_argument("--scene", help="scene JSON file (default: the built-in scene)")
    _geometry(r)
    r.add_argument("--noise", type=float, default=0.0,
                   help="Gaussian noise, standard deviation as a fraction of each pixel (e.g. 0.01)")
    r.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    r.add_argument("--bits", type=int, choices=(8, 16, 32),
                   help="bits per channel of PNG/TIFF (default 16; 32 = float TIFF)")
    r.add_argument("--encoding", choices=("srgb", "linear"),
                   help="encoding of integer formats (default srgb); a PNG records it")
    r.add_argument("-o", "--output", required=True, help="output image: .exr, .hdr, .png or .tif")
    _common(r)


def _fit(sub):
    f = _command(sub, "fit", "cmd_fit", "fit material parameters to an image, or to a dataset of photographs",
                _EPILOG_FIT,
                "Fit the lecture's model to an image of the scene's sphere, or to a dataset of "
                "photographs, in linear radiance; clipped channels of integer images are left out (a "
                "pixel's others are fitted).")
    f.add_argument("image", nargs="+",
                   help="image file (EXR/HDR linear, PNG/TIFF sRGB unless --encoding linear or the PNG records "
                        "linear), or a "
                        "dataset: a DiLiGenT folder (filenames.txt, light_directions.txt), a CSE 455 folder "
                        "(NAME.0.EXT, NAME.1.EXT, ..., NAME.mask.EXT, lights.txt) or a dataset JSON; several "
                        "(or a quoted glob such as 'shots/*.exr') are fitted one after another, one JSON line "
                        "each")
    f.add_argument("--scene", help="scene JSON file the image was taken with (default: built-in scene)")
    f.add_argument("--model", metavar="{" + ",".join(MODELS + ("auto",)) + "}",
                   help="metallic (albedo, metallic, roughness) or specular (F0, diffuse, roughness); "
                        "default: metallic for an image, auto (the better of both) for a dataset")
    _geometry(f)
    f.add_argument("--fresnel", metavar="{" + ",".join(FRESNELS) + "}", default="schlick",
                   help="Fresnel curve: the lecture's schlick (default), f82 (F0 and Hoffman's F82 tint) or "
                        "conductor (exact, complex index n + ik per channel); the latter two fit the specular "
                        "workflow")
    f.add_argument("--encoding", choices=("srgb", "linear"),
                   help="encoding of integer (PNG/TIFF/TGA) images; default: a dataset JSON's \"encoding\", "
                        "else the one a PNG records (cICP, or gAMA 1.0), else srgb for an image or a dataset JSON, "
                        "linear for DiLiGenT and CSE 455 folders; "
                        "float EXR/HDR are always linear")
    f.add_argument("--layer", metavar="NAME",
                   help="the layer of a multi-layer EXR image to fit, its channels NAME.R, NAME.G, NAME.B (e.g. "
                        "ViewLayer.Combined); default: the plain R, G, B, else the one layer that holds them")
    f.add_argument("--mask", help="image whose white pixels are fitted (others left out)")
    f.add_argument("--scale", choices=SCALES,
                   help="camera unknowns to fit (default: none for an image, exposure for a dataset)")
    f.add_argument("--loss", choices=LOSSES,
                   help="least squares or a robust loss (default: linear for an image, huber for a dataset)")
    f.add_argument("--hold", action="append", metavar="NAME=VALUE",
                   help="a parameter you know, held at VALUE and not fitted (repeatable): metallic=0 (a dielectric: "
                        "F0 0.04), roughness=0.3, albedo=0.5,0.4,0.3; names of the --model's workflow")
    f.add_argument("--supersample", type=int, default=1, metavar="S",
                   help="images: render each pixel as the mean of SxS rays over its square, for highlights "
                        "a few pixels wide (default 1: pixel centres; costs S^2)")
    f.add_argument("--normals", metavar="FILE",
                   help="a known surface instead of the sphere: a normal map (float EXR/TIFF of unit vectors, "
                        "8/16-bit PNG of n*0.5+0.5, or DiLiGenT's Normal_gt.mat; x right, y up, z towards the camera)")
    f.add_argument("--depth", metavar="FILE",
                   help="with --normals: world z of each pixel (float EXR/TIFF), for point lights (default z = 0)")
    f.add_argument("--maps", metavar="OUT_DIR",
                   help="datasets: fit every pixel (albedo/metallic/roughness or F0/diffuse/roughness) and write "
                        "the maps, their standard errors, maps.json and (metallic workflow) material.gltf into "
                        "this new folder")
    f.add_argument("--fill", choices=("spatial", "uniform", "none"), default=None,
                   help="with --maps: where a pixel's images cannot tell its roughness, take it from sure "
                        "neighbours (spatial, default), the uniform fit, or keep the pixel's own (none)")
    f.add_argument("--refine-lights", action="store_true",
                   help="datasets: solve each image's light direction and power with the material, from the given "
                        "lights (reported per image with standard errors)")
    f.add_argument("--lights-plot", metavar="FILE",
                   help="with --refine-lights: write a figure of the given and refined lights (.png/.pdf)")
    f.add_argument("--holdout", type=float, help="datasets: fraction of images left out and predicted")
    f.add_argument("--seed", type=int, default=0, help="datasets: seed of the held-out choice (default 0)")
    f.add_argument("--max-samples", type=int,
                   help="datasets: fit at most this many samples, every pixel near a highlight kept "
                        "(default: every usable pixel)")
    f.add_argument("--edge", type=float, default=0.95,
                   help="datasets: fit pixels within this fraction of the sphere's radius (default 0.95)")
    f.add_argument("--json", help="write the result as JSON (-: to standard output, the report to standard error)")
    f.add_argument("--plot", help="write a figure: input, fit, residual, parameters (.png/.pdf)")
    f.add_argument("--export", help="also write the material as .gltf, .mtlx, .xml (Mitsuba 3) or .json")
    f.add_argument("--jsonl", help="several inputs: write one JSON line per input to this file "
                                   "(default, or -: standard output)")
    f.add_argument("--resume", action="store_true",
                   help="several inputs: keep the lines already in --jsonl and fit only the inputs not in it")
    f.add_argument("--skip-failed", action="store_true",
                   help="with --resume: keep the lines of inputs that failed instead of fitting them again")
    f.add_argument("--batch", type=int, default=64,
                   help="several inputs: images fitted together in one vectorised solve (default 64)")
    f.add_argument("--max-steps", type=int, default=256,
                   help="the solver's step limit per round of the active set (default 256)")
    f.add_argument("--strict", action="store_true",
                   help="exit 3 also for a converged fit whose parameters are not all identifiable "
                        "(its warnings say which)")
    _common(f)


def _demo(sub):
    d = _command(sub, "demo", "cmd_demo", "render gold in the default scene, fit it, print truth beside the fit",
                _EPILOG_DEMO,
                "No arguments needed: renders gold at roughness 0.35 in the default scene with "
                "1% noise and fits it.")
    d.add_argument("--json", help="write the result as JSON (-: to standard output, the report to standard error)")
    d.add_argument("--plot", help="write the fit figure")
    _common(d)


def _export(sub):
    e = _command(sub, "export", "cmd_export", "write a fitted material as glTF, MaterialX, Mitsuba 3 or JSON",
                _EPILOG_EXPORT, "Convert a pbrfit fit --json result into the format of another tool; "
                "nothing is clamped without a warning that says what was lost.")
    e.add_argument("result", help="a pbrfit fit --json file")
    e.add_argument("--to", choices=("gltf", "materialx", "mitsuba", "json"), help="format (default: from -o)")
    e.add_argument("-o", "--output", required=True, help="output file (.gltf, .mtlx, .xml, .json)")
    e.add_argument("--mitsuba-bsdf", choices=("principled", "rough"), default="principled",
                   help="Mitsuba: principled, or roughconductor/roughplastic (default principled)")
    _common(e)


def _convert(sub):
    v = _command(sub, "convert", "cmd_convert", "roughness <-> alpha <-> k, sRGB <-> linear, F0 <-> IOR",
                _EPILOG_CONVERT, "Conversions between the conventions renderers use (see the README's table).")
    v.add_argument("--roughness", type=float, help="perceptual roughness -> alpha, k_direct, k_IBL")
    v.add_argument("--alpha", type=float, help="GGX alpha -> roughness, k_direct, k_IBL")
    v.add_argument("--srgb", type=_rgb, help="sRGB-encoded r,g,b -> linear")
    v.add_argument("--linear", type=_rgb, help="linear r,g,b -> sRGB-encoded")
    v.add_argument("--f0", type=float, help="dielectric F0 -> index of refraction")
    v.add_argument("--ior", type=float, help="index of refraction -> F0")
    v.add_argument("--metal-f0", type=_rgb, metavar="R,G,B",
                   help="a conductor's F0 (with --f82) -> its complex index eta + ik per channel")
    v.add_argument("--f82", type=_rgb, metavar="R,G,B",
                   help="a conductor's reflectance at 82 degrees (with --metal-f0)")
    v.add_argument("--eta", type=_rgb, metavar="R,G,B", help="a conductor's eta (with --k) -> F0, F82, edge tint")
    v.add_argument("--k", type=_rgb, metavar="R,G,B", help="a conductor's k (with --eta)")
    v.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks of errors")


def _calibrate(sub):
    c = _command(sub, "calibrate-lights", "cmd_calibrate", "light directions from images of a chrome sphere",
                _EPILOG_CALIBRATE, "Find the highlight on a mirror sphere in each image and turn it into "
                "a light direction (camera coordinates: x right, y up, z towards the camera).")
    c.add_argument("folder", help="filenames.txt + mask.png (DiLiGenT), or NAME.N.EXT + NAME.mask.EXT")
    c.add_argument("-o", "--output", required=True, help="light directions file, one x y z per line")
    c.add_argument("--encoding", choices=("srgb", "linear"),
                   help="encoding of integer images (default: the one a PNG records, else linear)")
    c.add_argument("--focal-px", type=float, metavar="F",
                   help="a calibrated pinhole's focal length in pixels: the perspective model (default orthographic)")
    c.add_argument("--principal-px", type=_xy, metavar="X,Y",
                   help="with --focal-px: the principal point in pixels, x right, y down (default the image centre)")
    _common(c)


def _table(sub):
    t = _command(sub, "table", "cmd_table", "F0 tables from measured refractive indices, or from fit results",
                _EPILOG_TABLE, "F0 (and F82 for metals) from the refractiveindex.info database, "
                "integrated against the CIE 1931 2 degree observer under D65.")
    t.add_argument("--material", action="extend", nargs="+", metavar="MATERIAL",
                   help="materials: lecture name (gold, water), element (Cr), Au:McPeak, "
                        "main/Au/McPeak or n=1.52; several after one --material or repeated (default: "
                        "the lecture's ten and eleven more metals)")
    t.add_argument("--colourspace", "--colorspace", default="sRGB",
                   choices=("sRGB", "ACEScg", "Display P3", "Rec.2020"), help="linear RGB space (default sRGB)")
    t.add_argument("--clip", action="store_true", help="clip out-of-gamut values to [0, 1] (flagged either way)")
    t.add_argument("--compare", action="store_true", help="add the lecture's F0 and the difference")
    t.add_argument("--format", choices=("md", "csv", "json"),
                   help="output format (default: by the -o file's extension, .md .csv .json; else md)")
    t.add_argument("-o", "--output", help="write the table to a file instead of printing it")
    t.add_argument("--plot", help="write a chart of swatches rendered by pbrfit (.png/.pdf)")
    t.add_argument("--list-sources", metavar="ELEMENT", help="list the measurements of ELEMENT and exit")
    t.add_argument("--from-fits", nargs="+", metavar="RESULT",
                   help="tabulate pbrfit fit --json results or --jsonl files (a row per line), beside their "
                        "truth when known")
    _common(t)
