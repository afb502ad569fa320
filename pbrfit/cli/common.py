"""What the commands share: exit codes, output checks, inputs, and the fit options given."""

from __future__ import annotations

import glob
import os
import sys

from ..errors import InputError

__all__ = ["DATASET_FILES", "EXIT_INPUT", "EXIT_INTERNAL", "EXIT_NOT_CONVERGED", "EXIT_OK", "INPUT_ARGS", "PLOT_EXTS",
           "check_outputs", "exit_code", "expand_inputs", "fit_one_dataset", "fit_options", "input_key", "is_dataset",
           "parse_holds", "refuse_inputs"]

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_NOT_CONVERGED = 0, 1, 2, 3

#: The figure formats ``--plot`` writes.
PLOT_EXTS = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


#: The arguments that name files a command reads (an output may never replace one, --force or not),
#: or a folder of them (a dataset, calibrate-lights' chrome ball).
INPUT_ARGS = ("image", "scene", "mask", "normals", "depth", "result", "from_fits", "folder")
#: What a dataset's folder holds that its loaders read: images, text files of lights, masks.
DATASET_FILES = (".exr", ".hdr", ".png", ".tif", ".tiff", ".tga", ".jpg", ".jpeg", ".txt")


def _read_by(source: str, kinds=DATASET_FILES) -> list[str]:
    """``source`` and, for a dataset (a folder, or a dataset JSON: the folder it lies in), the
    files of ``kinds`` beside it."""
    folder = source if os.path.isdir(source) else os.path.dirname(source) if source.lower().endswith(".json") \
        else None
    if folder is None:
        return [source]
    try:
        names = os.listdir(folder or ".")
    except OSError:
        return [source]
    return [source] + [os.path.join(folder, n) for n in names if os.path.splitext(n)[1].lower() in kinds]


def _same_file(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:             # either missing: the same only by name
        return os.path.abspath(a) == os.path.abspath(b)


def refuse_inputs(args, name: str, path: str, inputs=()) -> None:
    """Refuse the output ``--name path`` where it is one of the files the command reads (its
    :data:`INPUT_ARGS`, and ``inputs``; for a dataset, the images and text files of its folder):
    --force would replace the input with the output."""
    files = []
    for attr, values in [(attr, getattr(args, attr, None)) for attr in INPUT_ARGS] + [("image", inputs)]:
        for source in [values] if isinstance(values, str) else list(values or ()):
            # a dataset's folder's files too (fit's inputs); calibrate-lights reads its folder's images
            files += (_read_by(source) if attr == "image" else _read_by(source, DATASET_FILES[:-1]) if attr == "folder"
                      else [source])
    if any(_same_file(path, f) for f in files):
        raise InputError(f"--{name.replace('_', '-')} {path} is an input of this command; write the output to "
                         "another file")


def check_outputs(args, *names: str) -> None:
    """Fail before any work is done if an output cannot be written: an existing file without
    --force, a missing folder, a figure format matplotlib cannot write, two outputs on one path,
    an output on one of the command's own inputs (which --force would have destroyed)."""
    from ..files import atomic_output

    paths = [(name, getattr(args, name)) for name in names if getattr(args, name, None)]
    seen = {}
    for name, path in paths:
        refuse_inputs(args, name, path)
        atomic_output(path, force=args.force)   # checks existence and folder; writes nothing
        if name in ("plot", "lights_plot") and os.path.splitext(path)[1].lower() not in PLOT_EXTS:
            raise InputError(f"cannot write the figure {path}: use one of {', '.join(PLOT_EXTS)}")
        key = os.path.abspath(path)
        if key in seen:
            raise InputError(f"--{seen[key].replace('_', '-')} and --{name.replace('_', '-')} both write {path}; "
                             "give them different files")
        seen[key] = name


def exit_code(args, result) -> int:
    """0, or 3 for a fit that did not converge or does not explain its images (or, with
    --strict, is not identifiable)."""
    if not result.converged:
        print(f"pbrfit: warning: the fit did not converge ({result.message})", file=sys.stderr)
    if result.poor_fit:
        print(f"pbrfit: warning: poor fit: {result.poor_fit}", file=sys.stderr)
    if not result.converged or result.poor_fit:
        return EXIT_NOT_CONVERGED
    if getattr(args, "strict", False) and not result.identifiable:
        print("pbrfit: warning: --strict: the fit converged but not every parameter is identifiable "
              "(see the warnings above)", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    return EXIT_OK


def is_dataset(path: str) -> bool:
    return os.path.isdir(path) or path.lower().endswith(".json")


def expand_inputs(paths) -> list[str]:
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
    # a file named twice (matched twice, or as ./a.exr and a.exr) is fitted once, as first named
    first = {}
    for p in out:
        first.setdefault(input_key(p), p)
    return list(first.values())


def input_key(path: str) -> str:
    """The file an input names, whatever the path's form (``./a.exr``, ``a.exr`` from another
    folder, a link): what ``--resume`` compares, and what each line records as ``input_file``."""
    return os.path.realpath(path)


def fit_options(args, dataset: bool = True) -> dict:
    """The fit options the command line was given; the rest keep the API's defaults (which
    differ between single images and datasets)."""
    from ..choices import MODELS
    if args.model is not None and args.model not in (*MODELS, "auto"):
        raise InputError(f"unknown model {args.model!r}; choose one of {', '.join(MODELS)} or auto (datasets: the "
                         "better of both on held-out images)")
    if not dataset and args.model == "auto":
        raise InputError("--model auto chooses between the workflows by held-out images: it needs a dataset; "
                         "pass --model metallic or specular for one image")
    if args.max_steps < 1:
        raise InputError(f"--max-steps must be at least 1, got {args.max_steps}")
    given = {"geometry": args.geometry, "max_steps": args.max_steps}
    given.update({name: getattr(args, name) for name in ("model", "scale", "loss") if getattr(args, name) is not None})
    if getattr(args, "hold", None):
        given["hold"] = parse_holds(args.hold)
    if args.fresnel != "schlick":
        if args.model not in (None, "specular", "auto"):
            raise InputError(f"--fresnel {args.fresnel} fits the specular workflow (its F0 or n, k are free); "
                             "drop --model or pass --model specular")
        given.update(fresnel=args.fresnel, model="specular")
    if args.supersample != 1:
        if dataset:
            raise InputError("--supersample applies to single images of a scene; a dataset's photographs are "
                             "fitted at pixel centres (drop --supersample)")
        given.update(supersample=args.supersample)
    if getattr(args, "lights_plot", None) and not getattr(args, "refine_lights", False):
        raise InputError("--lights-plot draws the lights --refine-lights found; add --refine-lights")
    if not dataset and getattr(args, "refine_lights", False):
        raise InputError("--refine-lights refines a dataset's lights (a folder or a dataset JSON); one image's "
                         "lights are the scene's: drop --refine-lights")
    return given


def parse_holds(items) -> dict:
    """``--hold NAME=VALUE`` options as ``{name: value}`` (a value one number or three, by commas)."""
    out = {}
    for item in items:
        name, eq, text = item.partition("=")
        try:
            values = [float(v) for v in text.split(",")] if eq and name.strip() else None
        except ValueError:
            values = None
        if not values or len(values) not in (1, 3):
            raise InputError(f"--hold {item}: write NAME=VALUE, e.g. --hold metallic=0 or --hold albedo=0.5,0.4,0.3")
        out[name.strip()] = values[0] if len(values) == 1 else tuple(values)
    return out


def fit_one_dataset(args, path):
    """``(dataset, result)`` of a dataset folder or JSON, with the command's options."""
    from .. import photos

    if args.scene or args.mask:
        raise InputError("--scene and --mask apply to single images; a dataset carries its lights and mask")
    if getattr(args, "layer", None):
        raise InputError("--layer picks the layer of an image file; a dataset's images are read as their plain R, "
                         "G, B (or their one colour layer): export the layer to fit as each image's R, G, B")
    options = fit_options(args)          # a bad option is named before the photographs are read
    dataset = photos.load_dataset(path, encoding=args.encoding, normals=getattr(args, "normals", None),
                                  depth=getattr(args, "depth", None))
    fit = photos.fit_refining_lights if args.refine_lights else photos.fit_dataset
    return dataset, fit(dataset, **options, holdout=args.holdout or 0.0, seed=args.seed, edge=args.edge,
                        max_samples=args.max_samples)
