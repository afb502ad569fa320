"""The ``pbrfit`` command line: a thin layer over the Python API.

Exit codes: 0 success; 2 bad input (a one-line message, no traceback unless ``--debug``);
3 the fit ran but did not converge (its results are still printed and written, marked
``converged: false``), or with ``--strict`` is not identifiable; 130 interrupted (with several
inputs every finished line is kept); 1 an internal error (a bug: please report it with
``--debug`` output).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import textwrap
import time

import numpy as np

from .errors import InputError
from .material import F0_TABLE, Material
from .names import GEOMETRIES, LOSSES, MODELS, SCALES
from .scene import load_scene

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_NOT_CONVERGED = 0, 1, 2, 3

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
"""
_EPILOG_CALIBRATE = """\
example:
  pbrfit calibrate-lights chrome/ -o light_directions.txt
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


def _rgb(text: str) -> tuple[float, float, float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) == 1:
        values = values * 3
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected r,g,b (three numbers), got {text!r}")
    return tuple(values)


_PLOT_EXTS = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def _check_outputs(args, *names: str) -> None:
    """Fail before any work is done if an output cannot be written: an existing file without
    --force, a missing folder, a figure format matplotlib cannot write, two outputs on one path."""
    from .imageio import atomic_output

    paths = [(name, getattr(args, name)) for name in names if getattr(args, name, None)]
    seen = {}
    for name, path in paths:
        atomic_output(path, force=args.force)   # checks existence and folder; writes nothing
        if name == "plot" and os.path.splitext(path)[1].lower() not in _PLOT_EXTS:
            raise InputError(f"cannot write the figure {path}: use one of {', '.join(_PLOT_EXTS)}")
        key = os.path.abspath(path)
        if key in seen:
            raise InputError(f"--{seen[key]} and --{name} both write {path}; give them different files")
        seen[key] = name


def _material_from_args(args) -> Material:
    if args.material is not None:
        if any(v is not None for v in (args.albedo, args.metallic, args.f0, args.diffuse)):
            raise InputError("--material cannot be combined with --albedo/--metallic/--f0/--diffuse; use one way")
        return Material.from_table(args.material, args.roughness)
    if args.f0 is not None or args.diffuse is not None:
        if args.f0 is None or args.diffuse is None or args.albedo is not None or args.metallic is not None:
            raise InputError("the specular workflow needs both --f0 and --diffuse (and no --albedo/--metallic)")
        return Material.specular_workflow(args.f0, args.diffuse, args.roughness)
    if args.albedo is not None or args.metallic is not None:
        return Material.metallic_workflow(args.albedo if args.albedo is not None else (0.5,) * 3,
                                          args.metallic if args.metallic is not None else 0.0,
                                          args.roughness)
    raise InputError("no material given; pass --material NAME (e.g. gold), --albedo/--metallic, "
                     "or --f0/--diffuse")


def cmd_render(args) -> int:
    from .imageio import write_image
    from .render import render
    from .synthetic import add_noise

    _check_outputs(args, "output")
    scene = load_scene(args.scene)
    material = _material_from_args(args)
    if not args.noise >= 0:
        raise InputError(f"--noise must be a number >= 0, got {args.noise:g}")
    image = render(material, scene, geometry=args.geometry)
    if args.noise > 0:
        image = add_noise(image, args.noise, args.seed)
    write_image(args.output, image, encoding=args.encoding, bits=args.bits, force=args.force)
    print(f"wrote {args.output} ({scene.camera.width}x{scene.camera.height}, {material.model} workflow, "
          f"F0 {', '.join(f'{v:.3f}' for v in material.f0)}, roughness {material.roughness:g})")
    return EXIT_OK


def _finish_fit(args, image, result, scene, truth=None, image_path=None) -> int:
    from .imageio import write_text
    from .render import render

    if getattr(args, "export", None):
        from .export import export
        for w in export(result.material, args.export, result=result.to_dict(), force=args.force):
            print(f"pbrfit: warning: {args.export}: {w}", file=sys.stderr)
        print(f"wrote {args.export}")
    if args.json:
        data = {"image": image_path, **result.to_dict()} if image_path else result.to_dict()
        write_text(args.json, json.dumps(data, indent=2) + "\n", force=args.force)
    if args.plot and image is not None:   # a dataset's figure is drawn by plot_dataset_fit
        from .plot import plot_fit
        fitted = render(result.material, scene, geometry=result.geometry) * result.camera_scale
        plot_fit(args.plot, image, fitted, result, truth=truth, force=args.force)
    return _exit_code(args, result)


def _exit_code(args, result) -> int:
    """0, or 3 for a fit that did not converge (or, with --strict, is not identifiable)."""
    if not result.converged:
        print(f"pbrfit: warning: the fit did not converge ({result.message})", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    if getattr(args, "strict", False) and not result.identifiable:
        print("pbrfit: warning: --strict: the fit converged but not every parameter is identifiable "
              "(see the warnings above)", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    return EXIT_OK


def _is_dataset(path: str) -> bool:
    return os.path.isdir(path) or path.lower().endswith(".json")


def _expand_inputs(paths) -> list[str]:
    """The inputs, with quoted glob patterns expanded (sorted); a pattern that matches nothing
    is an error naming it."""
    out = []
    for path in paths:
        if not os.path.exists(path) and any(c in path for c in "*?["):
            matches = sorted(glob.glob(path))
            if not matches:
                raise InputError(f"no file matches {path}; check the pattern")
            out += matches
        else:
            out.append(path)
    return list(dict.fromkeys(out))      # a file matched twice is fitted once


def cmd_fit(args) -> int:
    from .fit import fit
    from .imageio import read_image

    inputs = _expand_inputs(args.image)
    if len(inputs) > 1 or args.jsonl:
        return _fit_many(args, inputs)
    if args.resume:
        raise InputError("--resume continues a --jsonl file of several inputs; pass --jsonl FILE")
    args.image = inputs[0]
    _check_outputs(args, "json", "plot", "export")
    if args.export:
        from .export import format_of
        format_of(args.export)
    image_path = None
    if args.json:
        image_path = os.path.relpath(os.path.abspath(args.image), os.path.dirname(os.path.abspath(args.json)))
    if _is_dataset(args.image):
        return _fit_dataset(args, image_path)
    if args.holdout:
        raise InputError("--holdout needs a dataset of several images (a folder or a dataset JSON)")
    scene = load_scene(args.scene)
    image = read_image(args.image, encoding=args.encoding)
    mask = None
    if args.mask:
        from .imageio import read_mask
        mask = read_mask(args.mask, image.shape)
    if args.max_steps < 1:
        raise InputError(f"--max-steps must be at least 1, got {args.max_steps}")
    result = fit(image, scene, model=args.model, geometry=args.geometry, mask=mask,
                 scale=args.scale or "none", loss=args.loss or "linear", max_steps=args.max_steps)
    print(f"{args.image}: {result.summary()}")
    return _finish_fit(args, image.pixels, result, scene, image_path=image_path)


def _read_jsonl(path: str) -> tuple[list[str], set[str]]:
    """The complete lines of a --jsonl file and the inputs they finished; a torn last line (the
    run was killed while writing it) is dropped."""
    with open(path, encoding="utf-8") as f:
        lines = f.read().split("\n")
    kept, done = [], set()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            done.add(record["input"])
        except (ValueError, KeyError, TypeError):
            if i >= len(lines) - 2:          # the last line, cut short: fitted again
                break
            raise InputError(f"{path} line {i + 1} is not a pbrfit result line; pass another --jsonl file "
                             "or --force to start it again") from None
        kept.append(line)
    return kept, done


class _Progress:
    """``fit 37/100  4.1 inputs/s  15 s left`` on standard error when it is a terminal."""

    def __init__(self, total: int, done: int):
        self.total, self.start_done, self.done = total, done, done
        self.t0 = time.perf_counter()
        self.live = sys.stderr.isatty()

    def update(self, n: int = 1):
        self.done += n
        if not self.live:
            return
        rate = (self.done - self.start_done) / max(time.perf_counter() - self.t0, 1e-9)
        left = (self.total - self.done) / rate if rate > 0 else float("inf")
        print(f"\r  fit {self.done}/{self.total}  {rate:.1f} inputs/s  {left:.0f} s left   ",
              end="", file=sys.stderr, flush=True)

    def close(self):
        if self.live:
            print(file=sys.stderr)


def _fit_many(args, inputs) -> int:
    """Several inputs: one JSON line each (``input`` plus the result, or ``status: failed`` and
    ``error``), appended and flushed as each finishes, so that an interrupted run keeps every
    finished result and ``--resume`` skips them. Images sharing the scene are fitted in
    vectorised batches (:func:`pbrfit.fit.fit_batch`); datasets one by one."""
    for name in ("json", "plot", "export"):
        if getattr(args, name):
            raise InputError(f"--{name} writes one input's result; with several inputs use --jsonl FILE")
    if args.batch < 1:
        raise InputError(f"--batch must be at least 1, got {args.batch}")
    if args.resume and not args.jsonl:
        raise InputError("--resume continues a --jsonl file of several inputs; pass --jsonl FILE")
    if any(not _is_dataset(p) for p in inputs):   # a bad --scene/--model fails before --jsonl is created
        from .fit import check_options
        load_scene(args.scene)
        check_options(args.model, args.geometry, args.scale or "none", args.loss or "linear")
    done: set[str] = set()
    out = sys.stdout
    if args.jsonl:
        from .imageio import atomic_output, write_text
        if os.path.exists(args.jsonl) and args.resume:
            kept, done = _read_jsonl(args.jsonl)
            write_text(args.jsonl, "".join(line + "\n" for line in kept), force=True)
        else:
            if args.resume:
                raise InputError(f"--resume: {args.jsonl} does not exist yet; drop --resume to start it")
            if os.path.exists(args.jsonl) and not args.force:
                raise InputError(f"{args.jsonl} already exists; pass --resume to continue it or --force to "
                                 "start it again")
            atomic_output(args.jsonl, force=True)          # checks the folder; writes nothing
            write_text(args.jsonl, "", force=True)
        out = open(args.jsonl, "a", encoding="utf-8")
    todo = [p for p in inputs if p not in done]
    if done:
        print(f"pbrfit: resuming {args.jsonl}: {len(inputs) - len(todo)} inputs already fitted, "
              f"{len(todo)} to go", file=sys.stderr)
    counts = {"converged": 0, "not converged": 0, "failed": 0}
    progress = _Progress(len(inputs), len(inputs) - len(todo))

    def emit(path, record):
        status = record.get("status", "failed")
        if status == "converged" and args.strict and not record.get("identifiable", True):
            status = "not converged"
        counts[status] += 1
        out.write(json.dumps({"input": path, **record}) + "\n")
        out.flush()
        if out is not sys.stdout:
            os.fsync(out.fileno())
        progress.update()

    try:
        images = [p for p in todo if not _is_dataset(p)]
        for path in [p for p in todo if _is_dataset(p)]:
            try:
                emit(path, _fit_one_dataset(args, path)[1].to_dict())
            except InputError as e:
                emit(path, _failed(e))
        if images:
            _fit_images(args, images, emit)
    finally:
        progress.close()
        if out is not sys.stdout:
            out.close()
    where = f" -> {args.jsonl}" if args.jsonl else ""
    print(f"pbrfit: {counts['converged']} converged, {counts['not converged']} not converged, "
          f"{counts['failed']} failed, of {len(todo)} inputs{where}", file=sys.stderr)
    if counts["failed"]:
        return EXIT_INPUT
    return EXIT_NOT_CONVERGED if counts["not converged"] else EXIT_OK


def _fit_images(args, paths, emit) -> None:
    from .fit import fit_batch
    from .imageio import read_image, read_mask

    scene = load_scene(args.scene)
    for start in range(0, len(paths), args.batch):
        chunk, images, masks = [], [], []
        for path in paths[start:start + args.batch]:
            try:
                image = read_image(path, encoding=args.encoding)
                masks.append(read_mask(args.mask, image.shape) if args.mask else None)
            except InputError as e:
                emit(path, _failed(e))
                continue
            chunk.append(path)
            images.append(image)
        if not chunk:
            continue
        results = fit_batch(images, scene, model=args.model, geometry=args.geometry, masks=masks,
                            scale=args.scale or "none", loss=args.loss or "linear")
        for path, result in zip(chunk, results):
            emit(path, result.to_dict())


def _failed(error: InputError) -> dict:
    """The JSON line of an input that could not be fitted."""
    from .fit import FitFailure
    return FitFailure(str(error)).to_dict()


def _fit_one_dataset(args, path):
    """``(dataset, result)`` of a dataset folder or JSON, with the command's options."""
    from .dataset import fit_dataset, load_dataset

    if args.scene or args.mask:
        raise InputError("--scene and --mask apply to single images; a dataset carries its lights and mask")
    dataset = load_dataset(path, encoding=args.encoding)
    return dataset, fit_dataset(dataset, model=args.model, geometry=args.geometry,
                                scale=args.scale or "exposure", loss=args.loss or "huber",
                                holdout=args.holdout or 0.0, seed=args.seed, edge=args.edge)


def _fit_dataset(args, image_path) -> int:
    dataset, result = _fit_one_dataset(args, args.image)
    print(f"{args.image} ({len(dataset.views)} images): {result.summary()}")
    for im in result.images:
        print(f"    {im['file']:<28} {im['role']:<9} {im['pixels']:>6} px  {im['clipped']:>5} clipped  "
              f"relative rms {im['relative_rms']:.4f}")
    if args.plot:
        from .plot import plot_dataset_fit
        plot_dataset_fit(args.plot, dataset, result, force=args.force)
    return _finish_fit(args, None, result, dataset.scene, image_path=image_path)


def cmd_export(args) -> int:
    from .export import export, format_of, load_result

    _check_outputs(args, "output")
    fmt = format_of(args.output, args.to)
    warnings = []
    material, data = load_result(args.result, warnings)
    warnings += export(material, args.output, fmt, result=data, mitsuba_bsdf=args.mitsuba_bsdf, force=args.force)
    for w in warnings:
        print(f"pbrfit: warning: {w}", file=sys.stderr)
    print(f"wrote {args.output} ({fmt}, {material.model} workflow, roughness {material.roughness:.4f}, "
          f"alpha {material.roughness ** 2:.4f})")
    return EXIT_OK


def cmd_convert(args) -> int:
    from . import conventions as C

    given = [k for k in ("roughness", "alpha", "srgb", "linear", "f0", "ior") if getattr(args, k) is not None]
    if not given:
        raise InputError("nothing to convert; pass --roughness, --alpha, --srgb, --linear, --f0 or --ior")
    for k in given:
        if not np.all(np.isfinite(getattr(args, k))):
            raise InputError(f"--{k} must be finite, got {getattr(args, k)}")
    fmt = lambda v: ", ".join(f"{x:.6g}" for x in np.atleast_1d(v))
    if args.roughness is not None or args.alpha is not None:
        r = args.roughness if args.roughness is not None else float(C.alpha_to_roughness(args.alpha))
        if not 0 <= r <= 1:
            raise InputError(f"roughness must be in [0, 1], got {r:g}")
        print(f"roughness {r:.6g}  alpha {float(C.roughness_to_alpha(r)):.6g}  "
              f"k_direct {float(C.k_direct(r)):.6g}  k_IBL {float(C.k_ibl(r)):.6g}")
    if args.srgb is not None:
        print(f"sRGB ({fmt(args.srgb)}) -> linear ({fmt(C.srgb_to_linear(args.srgb))})")
    if args.linear is not None:
        print(f"linear ({fmt(args.linear)}) -> sRGB ({fmt(C.linear_to_srgb(args.linear))})")
    if args.f0 is not None:
        print(f"F0 {args.f0:g} -> IOR {float(C.f0_to_ior(args.f0)):.6g} (dielectric)")
    if args.ior is not None:
        if args.ior < 1:
            raise InputError(f"--ior must be >= 1, got {args.ior:g}")
        print(f"IOR {args.ior:g} -> F0 {float(C.ior_to_f0(args.ior)):.6g}")
    return EXIT_OK


def cmd_calibrate(args) -> int:
    from .calibrate import calibrate_lights, write_directions

    _check_outputs(args, "output")
    directions, images = calibrate_lights(args.folder, encoding=args.encoding)
    for path, d in zip(images, directions):
        print(f"  {os.path.basename(path):<24} {d[0]:+.4f} {d[1]:+.4f} {d[2]:+.4f}")
    write_directions(args.output, directions, force=args.force)
    print(f"wrote {args.output} ({len(directions)} light directions, camera coordinates)")
    return EXIT_OK


def cmd_demo(args) -> int:
    from .fit import fit
    from .render import render
    from .scene import default_scene
    from .synthetic import add_noise

    _check_outputs(args, "json", "plot")
    scene = default_scene()
    truth = Material.from_table("gold", 0.35)
    print("pbrfit demo: rendering gold (roughness 0.35) in the default scene "
          f"({scene.camera.width}x{scene.camera.height}, 3 point lights) with 1% noise, then fitting it")
    image = add_noise(render(truth, scene), 0.01, seed=0)
    result = fit(image, scene, model="metallic")
    rows = [("F0 (linear)", truth.f0, result.f0, result.stderr["f0"]),
            ("albedo", truth.albedo, result.material.albedo, result.stderr["albedo"]),
            ("metallic", [truth.metallic], [result.material.metallic], [result.stderr["metallic"]]),
            ("roughness", [truth.roughness], [result.material.roughness], [result.stderr["roughness"]])]
    print(f"\n  {'':<12}{'truth':<27}fit (± standard error)")
    for name, t, f, e in rows:
        print(f"  {name:<12}{'  '.join(f'{v:.4f}' for v in t):<27}"
              + "  ".join(f"{v:.4f} ± " + ("n/a" if s is None else f"{s:.4f}") for v, s in zip(f, e)))
    print(f"\n  rms residual {result.rms:.3g}, {result.iterations} iterations, {result.seconds:.1f} s"
          + ("" if result.converged else f", NOT CONVERGED: {result.message}"))
    return _finish_fit(args, image, result, scene, truth)


def cmd_table(args) -> int:
    from .imageio import write_text
    from . import table as T

    _check_outputs(args, "output", "plot")
    if args.list_sources:
        from .ior import DEFAULT_SOURCES, list_sources
        default = DEFAULT_SOURCES.get(args.list_sources)
        for name in list_sources(args.list_sources):
            print(name + ("   (default)" if default and name.endswith("/" + default) else ""))
        return EXIT_OK
    if args.from_fits:
        if args.material or args.plot:
            raise InputError("--from-fits cannot be combined with --material or --plot")
        rows = T.fits_table(args.from_fits)
    else:
        rows = T.f0_table(args.material or None, colourspace=args.colourspace, clip=args.clip)
    text = T.format_rows(rows, args.format, compare=args.compare)
    if args.output:
        write_text(args.output, text, force=args.force)
        print(f"wrote {args.output} ({len(rows)} rows)")
    else:
        print(text, end="")
    if args.plot:
        T.plot_swatches(args.plot, rows, force=args.force)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pbrfit",
        description="Recover PBR material parameters (F0, albedo, metallic, roughness) from images "
                    "of a sphere under known lights.",
        epilog=textwrap.dedent("""\
            commands:
              render            render a material on the scene's sphere to an image file
              fit               fit material parameters to an image, or to a dataset of photographs
              demo              render gold in the default scene, fit it, print truth beside the fit
              table             F0 tables from measured refractive indices, or from fit results
              calibrate-lights  light directions from images of a chrome sphere
              export            write a fitted material as glTF, MaterialX, Mitsuba 3 or JSON
              convert           roughness <-> alpha <-> k, sRGB <-> linear, F0 <-> IOR

            exit codes: 0 ok, 2 bad input, 3 fit did not converge (or, with --strict, is not
            identifiable), 1 internal error"""),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    from . import __version__
    parser.add_argument("--version", action="version", version=f"pbrfit {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def common(p):
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show tracebacks of errors")
        p.add_argument("--force", action="store_true", help="overwrite existing output files")

    def command(name, func, help, epilog, description):
        p = sub.add_parser(name, help=help, epilog=epilog, description=description,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        p.set_defaults(func=func)
        return p

    def geometry(p):
        p.add_argument("--geometry", default="schlick-ggx", metavar="{" + ",".join(GEOMETRIES) + "}",
                       help="shadowing-masking term (default: the lecture's schlick-ggx)")

    r = command("render", cmd_render, "render a material to an image file", _EPILOG_RENDER,
                "Render the scene's sphere. Colours are linear RGB in [0, 1].")
    r.add_argument("--material", help=f"a material of the lecture's F0 table: {', '.join(F0_TABLE)}")
    r.add_argument("--roughness", type=float, default=0.5,
                   help="perceptual roughness in [0, 1], alpha = roughness^2 (default 0.5)")
    r.add_argument("--albedo", type=_rgb, help="metallic workflow: albedo r,g,b (linear)")
    r.add_argument("--metallic", type=float, help="metallic workflow: metallic in [0, 1]")
    r.add_argument("--f0", type=_rgb, help="specular workflow: F0 r,g,b (linear)")
    r.add_argument("--diffuse", type=_rgb, help="specular workflow: diffuse albedo r,g,b (linear)")
    r.add_argument("--scene", help="scene JSON file (default: the built-in scene)")
    geometry(r)
    r.add_argument("--noise", type=float, default=0.0,
                   help="Gaussian noise, standard deviation as a fraction of each pixel (e.g. 0.01)")
    r.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    r.add_argument("--bits", type=int, choices=(8, 16, 32),
                   help="bits per channel of PNG/TIFF (default 16; 32 = float TIFF)")
    r.add_argument("--encoding", choices=("srgb", "linear"),
                   help="encoding of integer formats (default srgb)")
    r.add_argument("-o", "--output", required=True, help="output image: .exr, .hdr, .png or .tif")
    common(r)

    f = command("fit", cmd_fit, "fit material parameters to an image or a dataset", _EPILOG_FIT,
                "Fit the lecture's model to an image of the scene's sphere, or to a dataset of "
                "photographs, in linear radiance; clipped pixels of integer images are left out.")
    f.add_argument("image", nargs="+",
                   help="image file (EXR/HDR linear, PNG/TIFF sRGB unless --encoding linear), or a "
                        "dataset: a DiLiGenT folder or a dataset JSON; several (or a quoted glob such "
                        "as 'shots/*.exr') are fitted one after another, one JSON line each")
    f.add_argument("--scene", help="scene JSON file the image was taken with (default: built-in scene)")
    f.add_argument("--model", default="metallic", metavar="{" + ",".join(MODELS) + "}",
                   help="metallic (albedo, metallic, roughness) or specular (F0, diffuse, roughness)")
    geometry(f)
    f.add_argument("--encoding", choices=("srgb", "linear"),
                   help="encoding of an integer image (default srgb)")
    f.add_argument("--mask", help="image whose white pixels are fitted (others left out)")
    f.add_argument("--scale", choices=SCALES,
                   help="camera unknowns to fit (default: none for an image, exposure for a dataset)")
    f.add_argument("--loss", choices=LOSSES,
                   help="least squares or a robust loss (default: linear for an image, huber for a dataset)")
    f.add_argument("--holdout", type=float, help="datasets: fraction of images left out and predicted")
    f.add_argument("--seed", type=int, default=0, help="datasets: seed of the held-out choice (default 0)")
    f.add_argument("--edge", type=float, default=0.95,
                   help="datasets: fit pixels within this fraction of the sphere's radius (default 0.95)")
    f.add_argument("--json", help="write the result as JSON")
    f.add_argument("--plot", help="write a figure: input, fit, residual, parameters (.png/.pdf)")
    f.add_argument("--export", help="also write the material as .gltf, .mtlx, .xml (Mitsuba 3) or .json")
    f.add_argument("--jsonl", help="several inputs: write one JSON line per input to this file "
                                   "(default: standard output)")
    f.add_argument("--resume", action="store_true",
                   help="several inputs: keep the lines already in --jsonl and fit only the inputs not in it")
    f.add_argument("--batch", type=int, default=64,
                   help="several inputs: images fitted together in one vectorised solve (default 64)")
    f.add_argument("--max-steps", type=int, default=256,
                   help="single images: the solver's step limit per round (default 256)")
    f.add_argument("--strict", action="store_true",
                   help="exit 3 also for a converged fit whose parameters are not all identifiable "
                        "(its warnings say which)")
    common(f)

    d = command("demo", cmd_demo, "render gold, fit it, print truth beside the fit", _EPILOG_DEMO,
                "No arguments needed: renders gold at roughness 0.35 in the default scene with "
                "1%% noise and fits it.")
    d.add_argument("--json", help="write the result as JSON")
    d.add_argument("--plot", help="write the fit figure")
    common(d)

    e = command("export", cmd_export, "write a fitted material as glTF, MaterialX, Mitsuba 3 or JSON",
                _EPILOG_EXPORT, "Convert a pbrfit fit --json result into the format of another tool; "
                "nothing is clamped without a warning that says what was lost.")
    e.add_argument("result", help="a pbrfit fit --json file")
    e.add_argument("--to", choices=("gltf", "materialx", "mitsuba", "json"), help="format (default: from -o)")
    e.add_argument("-o", "--output", required=True, help="output file (.gltf, .mtlx, .xml, .json)")
    e.add_argument("--mitsuba-bsdf", choices=("principled", "rough"), default="principled",
                   help="Mitsuba: principled, or roughconductor/roughplastic (default principled)")
    common(e)

    v = command("convert", cmd_convert, "convert between roughness, alpha, k, sRGB, linear, F0 and IOR",
                _EPILOG_CONVERT, "Conversions between the conventions renderers use (see the README's table).")
    v.add_argument("--roughness", type=float, help="perceptual roughness -> alpha, k_direct, k_IBL")
    v.add_argument("--alpha", type=float, help="GGX alpha -> roughness, k_direct, k_IBL")
    v.add_argument("--srgb", type=_rgb, help="sRGB-encoded r,g,b -> linear")
    v.add_argument("--linear", type=_rgb, help="linear r,g,b -> sRGB-encoded")
    v.add_argument("--f0", type=float, help="dielectric F0 -> index of refraction")
    v.add_argument("--ior", type=float, help="index of refraction -> F0")
    common(v)

    c = command("calibrate-lights", cmd_calibrate, "light directions from images of a chrome sphere",
                _EPILOG_CALIBRATE, "Find the highlight on a mirror sphere in each image and turn it into "
                "a light direction (camera coordinates: x right, y up, z towards the camera).")
    c.add_argument("folder", help="filenames.txt + mask.png (DiLiGenT), or NAME.N.EXT + NAME.mask.EXT")
    c.add_argument("-o", "--output", required=True, help="light directions file, one x y z per line")
    c.add_argument("--encoding", choices=("srgb", "linear"), help="encoding of integer images (default linear)")
    common(c)

    t = command("table", cmd_table, "F0 tables from measured refractive indices or from fits",
                _EPILOG_TABLE, "F0 (and F82 for metals) from the refractiveindex.info database, "
                "integrated against the CIE 1931 2 degree observer under D65.")
    t.add_argument("--material", action="append",
                   help="a material: lecture name (gold, water), element (Cr), Au:McPeak, "
                        "main/Au/McPeak or n=1.52; repeat for several (default: the lecture's "
                        "ten and eleven more metals)")
    t.add_argument("--colourspace", "--colorspace", default="sRGB",
                   choices=("sRGB", "ACEScg", "Display P3", "Rec.2020"), help="linear RGB space (default sRGB)")
    t.add_argument("--clip", action="store_true", help="clip out-of-gamut values to [0, 1] (flagged either way)")
    t.add_argument("--compare", action="store_true", help="add the lecture's F0 and the difference")
    t.add_argument("--format", choices=("md", "csv", "json"), default="md", help="output format (default md)")
    t.add_argument("-o", "--output", help="write the table to a file instead of printing it")
    t.add_argument("--plot", help="write a chart of swatches rendered by pbrfit (.png/.pdf)")
    t.add_argument("--list-sources", metavar="ELEMENT", help="list the measurements of ELEMENT and exit")
    t.add_argument("--from-fits", nargs="+", metavar="RESULT",
                   help="tabulate pbrfit fit --json results, beside their truth when known")
    common(t)
    return parser


def cache_dir() -> str | None:
    """Where compiled solvers are kept between runs: ``$PBRFIT_CACHE_DIR``, else the user's
    cache folder (``$XDG_CACHE_HOME/pbrfit`` or ``~/.cache/pbrfit``); None when
    ``PBRFIT_CACHE_DIR`` is ``off``."""
    path = os.environ.get("PBRFIT_CACHE_DIR")
    if path is not None:
        return None if path.strip().lower() in ("", "off", "0", "none") else path
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "pbrfit", "jax")


def _compilation_cache() -> None:
    """Switch on JAX's persistent compilation cache and :mod:`pbrfit.programs`, so that a
    repeated ``pbrfit fit`` neither traces nor compiles (seconds) the solver it ran once."""
    path = cache_dir()
    if path is None:
        return
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return                  # an unwritable cache only costs time: carry on without it
    import jax
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    from . import programs          # and the traced programs themselves: no tracing either
    try:
        programs.enable(path)
    except OSError:
        pass


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_INPUT
    try:
        if args.command in ("fit", "demo", "render", "calibrate-lights"):   # the ones that compile
            _compilation_cache()
        return args.func(args)
    except InputError as e:
        if args.debug:
            raise
        print(f"pbrfit: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except BrokenPipeError:  # the reader went away (pbrfit table | head): not an error
        sys.stderr.close()
        return EXIT_OK
    except KeyboardInterrupt:
        print("pbrfit: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a bug: say so in one line, the traceback is one flag away
        if args.debug:
            raise
        print(f"pbrfit: internal error: {type(e).__name__}: {e}; rerun with --debug and report it",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
