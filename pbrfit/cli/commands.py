"""One function per command: ``cmd_NAME(args) -> exit code``, each a thin layer over the API."""

from __future__ import annotations

import contextlib
import os
import sys

import numpy as np

from ..errors import InputError
from ..jsonfile import dump_json
from ..material import Material
from ..scene import load_scene
from .common import EXIT_OK, check_outputs, exit_code, expand_inputs, fit_one_dataset, fit_options, is_dataset

__all__ = ["cmd_calibrate", "cmd_convert", "cmd_demo", "cmd_export", "cmd_fit", "cmd_render", "cmd_table"]


def material_from_args(args) -> Material:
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
    from ..imageio import write_image
    from ..shading import render
    from ..synthetic import add_noise

    check_outputs(args, "output")
    scene = load_scene(args.scene)
    material = material_from_args(args)
    if not 0 <= args.noise <= 10:
        raise InputError(f"--noise must be a number in [0, 10] (a fraction of each pixel's value), got {args.noise:g}")
    if args.seed < 0:
        raise InputError(f"--seed must be a whole number >= 0, got {args.seed}")
    image = render(material, scene, geometry=args.geometry)
    if not np.any(image > 0):
        print("pbrfit: warning: the render is black on the sphere: no light reaches its visible side "
              "(each is behind it or has zero power)", file=sys.stderr)
    if args.noise > 0:
        image = add_noise(image, args.noise, args.seed)
    over = write_image(args.output, image, encoding=args.encoding, bits=args.bits, force=args.force)
    if over:
        print(f"pbrfit: warning: {over} pixels are brighter than 1.0 and clipped in {args.output} (its integers "
              "hold [0, 1]; a fit leaves them out); write .exr to keep them, or lower the scene's camera.exposure",
              file=sys.stderr)
    print(f"wrote {args.output} ({scene.camera.width}x{scene.camera.height}, {material.model} workflow, "
          f"F0 {', '.join(f'{v:.3f}' for v in material.f0)}, roughness {material.roughness:g})")
    return EXIT_OK


def _finish_fit(args, image, result, scene, truth=None, image_path=None, known=None) -> int:
    from ..files import write_text
    from ..shading import render

    if getattr(args, "export", None):
        from ..exports import export
        for w in export(result.material, args.export, result=result.to_dict(), force=args.force):
            print(f"pbrfit: warning: {args.export}: {w}", file=sys.stderr)
        print(f"wrote {args.export}")
    stream = getattr(args, "json_stream", None)
    if args.json or stream:
        data = {"image": image_path, **result.to_dict()} if image_path else result.to_dict()
        if stream:              # --json -: the JSON alone on standard output (the report went to standard error)
            stream.write(dump_json(data, indent=2) + "\n")
            stream.flush()
        else:
            write_text(args.json, dump_json(data, indent=2) + "\n", force=args.force)
    if args.plot and image is not None:   # a dataset's figure is drawn by plot_dataset_fit
        from ..plot import plot_fit
        fitted = render(result.material, scene, geometry=result.geometry, **(known or {})) * result.camera_scale
        plot_fit(args.plot, image, fitted, result, truth=truth, force=args.force)
    return exit_code(args, result)


def _check_fit_numbers(args) -> None:
    """The numbers of ``fit`` checked whatever the inputs: a value that only a dataset (or several
    inputs) reads is still refused when out of range, not ignored on one image."""
    if not 0.0 < args.edge <= 1.0:                  # (NaN fails too)
        raise InputError(f"--edge must be in (0, 1] (a fraction of the sphere's radius), got {args.edge:g}")
    if args.max_samples is not None and args.max_samples < 1000:
        raise InputError(f"--max-samples must be at least 1000, got {args.max_samples}")
    if args.batch < 1:
        raise InputError(f"--batch must be at least 1, got {args.batch}")
    if args.seed < 0:
        raise InputError(f"--seed must be a whole number >= 0, got {args.seed}")
    if args.holdout is not None and not 0.0 <= args.holdout < 1.0:
        raise InputError(f"--holdout must be in [0, 1), got {args.holdout:g}")
    if args.skip_failed and not args.resume:
        raise InputError("--skip-failed keeps the failed lines of a file --resume continues; add --resume")
    if args.fill is not None and not args.maps:
        raise InputError("--fill chooses how --maps fills a pixel's roughness; add --maps OUT_DIR")


def cmd_fit(args) -> int:
    return _to_standard_output(args, _fit)


def cmd_demo(args) -> int:
    return _to_standard_output(args, _demo)


def _to_standard_output(args, command) -> int:
    """``command(args)``; with ``--json -`` the JSON alone on standard output, the report on
    standard error (a file named ``-`` was written); with ``--jsonl -`` the lines on standard
    output, as they are for several inputs without ``--jsonl``."""
    if getattr(args, "jsonl", None) == "-":
        if args.resume:
            raise InputError("--jsonl - writes the lines to standard output, which --resume cannot continue; pass "
                             "--jsonl FILE")
        args.jsonl, args.jsonl_stream = None, True
    if args.json != "-":
        return command(args)
    args.json, args.json_stream = None, sys.stdout
    with contextlib.redirect_stdout(sys.stderr):
        return command(args)


def _fit(args) -> int:
    from ..fitting import fit
    from ..imageio import read_image

    _check_fit_numbers(args)
    inputs = expand_inputs(args.image)
    if len(inputs) > 1 or args.jsonl or getattr(args, "jsonl_stream", False):
        from .jsonl import fit_many
        return fit_many(args, inputs)
    if args.resume:
        raise InputError("--resume continues a --jsonl file of several inputs; pass --jsonl FILE")
    args.image = inputs[0]
    check_outputs(args, "json", "plot", "export", "lights_plot")
    if args.export:
        from ..exports import format_of
        format_of(args.export, option=None)
    image_path = args.image if getattr(args, "json_stream", None) else None
    if args.json:
        image_path = os.path.relpath(os.path.abspath(args.image), os.path.dirname(os.path.abspath(args.json)))
    if is_dataset(args.image):
        return _fit_dataset(args, image_path)
    if args.holdout:
        raise InputError("--holdout needs a dataset of several images (a folder or a dataset JSON)")
    if args.maps:
        raise InputError("--maps fits every pixel from many images under different lights; pass a dataset "
                         "(a folder or a dataset JSON)")
    scene = load_scene(args.scene)
    image = read_image(args.image, encoding=args.encoding, layer=args.layer)
    mask = None
    if args.mask:
        from ..imageio import read_mask
        mask = read_mask(args.mask, image.shape)
    known = {}
    if args.normals:
        from ..normals import read_depth, read_normals
        known = {"normals": read_normals(args.normals, image.shape),
                 "depth": read_depth(args.depth, image.shape) if args.depth else None}
    elif args.depth:
        raise InputError("--depth places the surface of a normal map; pass --normals FILE too")
    result = fit(image, scene, mask=mask, **fit_options(args, dataset=False), **known)
    print(f"{args.image}: {result.summary()}")
    return _finish_fit(args, image.pixels, result, scene, image_path=image_path, known=known)


def _fit_dataset(args, image_path) -> int:
    from ..report import dataset_lines

    if args.maps and (args.fresnel != "schlick" or args.refine_lights):
        raise InputError("--maps fits Schlick's Fresnel with the dataset's lights; drop --fresnel and --refine-lights")
    if args.maps and os.path.exists(args.maps) and not os.path.isdir(args.maps):
        raise InputError(f"--maps {args.maps} is a file, not a folder; the maps are a folder of files: name a new "
                         "folder (--force replaces a folder of maps, never a file)")
    if args.maps and os.path.exists(args.maps) and not args.force:
        raise InputError(f"{args.maps} already exists; pass --force to replace it")
    if args.maps and not os.path.isdir(os.path.dirname(os.path.abspath(args.maps))):
        raise InputError(f"cannot write --maps {args.maps}: folder {os.path.dirname(os.path.abspath(args.maps))} "
                         "does not exist; create it first")
    if args.maps:
        from ..maps.files import holds
        for source in (args.image, args.scene, args.normals, args.depth):
            if source and holds(args.maps, source):
                raise InputError(f"--maps {args.maps} holds an input of this command ({source}); replacing it "
                                 "would delete it: write the maps to another folder")
    dataset, result = fit_one_dataset(args, args.image)
    print(f"{args.image} ({len(dataset.views)} images): {result.summary()}")
    print(dataset_lines(result))
    if args.maps:
        from ..maps.files import write_maps
        from ..maps.fit import fit_maps
        maps = fit_maps(dataset, model=result.model, geometry=result.geometry, fill=args.fill or "spatial",
                        edge=args.edge, uniform=result)
        write_maps(maps, args.maps, normals=None if dataset.normals is None else dataset.normals.normal,
                   dataset=dataset, force=args.force)
        roughness = maps.names.index("roughness")
        print(f"wrote {args.maps}: {int(maps.mask.sum())} pixels, relative RMS residual {maps.relative_rms:.4f} "
              f"(median pixel {float(np.nanmedian(maps.residual)):.4f}), roughness filled at "
              f"{int(maps.filled[..., roughness].sum())} ({args.fill or 'spatial'}), {maps.seconds:.1f} s")
        if maps.model != "metallic":
            print("pbrfit: warning: no material.gltf for the specular workflow's maps (glTF's core material is "
                  "metallic-roughness); its maps are written; fit with --model metallic for one", file=sys.stderr)
        if maps.holdout:
            print(f"held out ({len(maps.holdout['test_images'])} images): relative RMS of the maps "
                  f"{maps.holdout['relative_rms']:.4f}, of the uniform fit {maps.holdout['uniform_relative_rms']:.4f}")
    if args.plot:
        from ..plot import plot_dataset_fit
        plot_dataset_fit(args.plot, dataset, result, force=args.force)
    if args.lights_plot:
        from ..plot import plot_light_corrections
        plot_light_corrections(args.lights_plot, dataset, result, force=args.force)
    code = _finish_fit(args, None, result, dataset.scene, image_path=image_path)
    if args.maps:       # the uniform fit is the maps' start: whether the maps explain the images decides
        from ..fitting.diagnosis import POOR_FIT
        if maps.relative_rms > POOR_FIT:
            print(f"pbrfit: warning: the maps do not explain the images either (relative RMS residual "
                  f"{maps.relative_rms:.3f})", file=sys.stderr)
            return 3
        return EXIT_OK
    return code


def cmd_export(args) -> int:
    from ..exports import export, format_of, load_result

    check_outputs(args, "output")
    fmt = format_of(args.output, args.to, option="--to")
    warnings = []
    material, data = load_result(args.result, warnings)
    status = data.get("status")
    if status in ("poor fit", "not converged"):
        what = "is a poor fit" if status == "poor fit" else "did not converge"
        why = data.get("poor_fit") or data.get("message")
        warnings.append(f"{args.result} {what} ({why}): the material exported may not be what its images show")
    elif data.get("identifiable") is False:
        warnings.append(f"{args.result}'s parameters are not all identifiable from its images (its warnings say "
                        "which): the material exported is one answer among many")
    warnings += export(material, args.output, fmt, result=data, mitsuba_bsdf=args.mitsuba_bsdf, force=args.force)
    for w in warnings:
        print(f"pbrfit: warning: {w}", file=sys.stderr)
    print(f"wrote {args.output} ({fmt}, {material.model} workflow, roughness {material.roughness:.4f}, "
          f"alpha {material.alpha:.4f})")
    return EXIT_OK


def cmd_convert(args) -> int:
    from .. import conventions as C

    given = [k for k in ("roughness", "alpha", "srgb", "linear", "f0", "ior", "metal_f0", "f82", "eta", "k")
             if getattr(args, k) is not None]
    if not given:
        raise InputError("nothing to convert; pass --roughness, --alpha, --srgb, --linear, --f0, --ior, "
                         "--metal-f0 with --f82, or --eta with --k")
    for k in given:
        if not np.all(np.isfinite(getattr(args, k))):
            raise InputError(f"--{k} must be finite, got {getattr(args, k)}")
    fmt = lambda v: ", ".join(f"{x:.6g}" for x in np.atleast_1d(v))
    if args.roughness is not None and args.alpha is not None:
        raise InputError("pass --roughness or --alpha, not both (alpha = roughness^2: one gives the other)")
    for k in ("srgb", "linear"):
        if getattr(args, k) is not None and min(getattr(args, k)) < 0:
            raise InputError(f"--{k} must be 3 numbers >= 0 (colour values are never negative), "
                             f"got {fmt(getattr(args, k))}")
    if args.srgb is not None and max(args.srgb) > 1:
        raise InputError(f"--srgb takes encoded values in [0, 1], got {fmt(args.srgb)}; for 8-bit codes divide by "
                         f"255 (--srgb {fmt(np.round(np.asarray(args.srgb) / 255, 4))})")
    if args.alpha is not None and not 0 <= args.alpha <= 1:
        raise InputError(f"--alpha must be in [0, 1] (alpha = roughness^2), got {args.alpha:g}")
    if args.roughness is not None or args.alpha is not None:   # (the conventions refuse a roughness outside [0, 1])
        r = args.roughness if args.roughness is not None else float(C.alpha_to_roughness(args.alpha))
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
    _convert_conductor(args, fmt)
    return EXIT_OK


def _convert_conductor(args, fmt) -> None:
    """F0 + F82 <-> eta + ik, per RGB channel (the conversion needs no wavelength: each channel's
    index is the one its colour's reflectance implies)."""
    from .. import brdf

    for a, b in (("metal_f0", "f82"), ("eta", "k")):
        if (getattr(args, a) is None) != (getattr(args, b) is None):
            raise InputError(f"--{a.replace('_', '-')} and --{b} go together; pass both")
    if args.metal_f0 is not None:
        f0, f82 = np.asarray(args.metal_f0), np.asarray(args.f82)
        if f0.min() < 0 or f0.max() >= 1 or f82.min() < 0 or f82.max() > 1:
            raise InputError("--metal-f0 must be in [0, 1) and --f82 in [0, 1] (a conductor's F0 is below 1: "
                             "1 needs an infinite index; pass 0.999 for the nearest)")
        eta, k = (np.asarray(x) for x in brdf.conductor_from_f0_f82(f0, f82))
        reached = np.asarray(brdf.fresnel_conductor(brdf.F82_COS, eta, k))
        if np.abs(reached - f82).max() > 1e-3:      # the nearest conductor, said to be no more than that
            print(f"F0 ({fmt(f0)}), F82 ({fmt(f82)}) -> the nearest conductor: eta ({fmt(eta)}), k ({fmt(k)}), "
                  f"whose F82 is ({fmt(reached)})")
            print(f"pbrfit: warning: no conductor of that F0 reaches F82 ({fmt(f82)}); the nearest reaches "
                  f"({fmt(reached)})", file=sys.stderr)
        else:
            print(f"F0 ({fmt(f0)}), F82 ({fmt(f82)}) -> eta ({fmt(eta)}), k ({fmt(k)})")
    if args.eta is not None:
        eta, k = np.asarray(args.eta), np.asarray(args.k)
        if eta.min() <= 0 or k.min() < 0:
            raise InputError("--eta must be > 0 and --k >= 0")
        f0, tint = (np.asarray(x) for x in brdf.edge_tint_from_conductor(eta, k))
        f82 = np.asarray(brdf.fresnel_conductor(brdf.F82_COS, eta, k))
        f82_tint = f82 / np.asarray(brdf.fresnel_schlick(brdf.F82_COS, f0))
        print(f"eta ({fmt(eta)}), k ({fmt(k)}) -> F0 ({fmt(f0)}), F82 ({fmt(f82)}), F82 tint ({fmt(f82_tint)}), "
              f"edge tint ({fmt(tint)})")


def cmd_calibrate(args) -> int:
    from ..calibrate import calibrate_lights, write_directions

    check_outputs(args, "output")
    if args.principal_px is not None and args.focal_px is None:
        raise InputError("--principal-px goes with --focal-px (the perspective model); add --focal-px")
    directions, images, spread, mask_deg = calibrate_lights(args.folder, encoding=args.encoding, uncertainty=True,
                                                            focal_px=args.focal_px, principal_px=args.principal_px)
    for path, d, u in zip(images, directions, spread):
        print(f"  {os.path.basename(path):<24} {d[0]:+.4f} {d[1]:+.4f} {d[2]:+.4f}   +- {u:.2f} deg")
    write_directions(args.output, directions, force=args.force, uncertainty=spread, names=images, mask_deg=mask_deg)
    print(f"wrote {args.output} ({len(directions)} light directions, camera coordinates)")
    print(f"  +- is the blob's own uncertainty (its threshold's sensitivity, or the angle to a rival blob); a mask "
          f"1 px off would move them by {float(np.median(mask_deg)):.1f} deg (median; up to "
          f"{float(np.max(mask_deg)):.1f}), and a perspective camera read as orthographic by degrees (--focal-px)")
    return EXIT_OK


def _demo(args) -> int:
    from ..fitting import fit
    from ..report import demo_table
    from ..scene import default_scene
    from ..shading import render
    from ..synthetic import add_noise

    check_outputs(args, "json", "plot")
    scene = default_scene()
    truth = Material.from_table("gold", 0.35)
    print("pbrfit demo: rendering gold (roughness 0.35) in the default scene "
          f"({scene.camera.width}x{scene.camera.height}, 3 point lights) with 1% noise, then fitting it")
    image = add_noise(render(truth, scene), 0.01, seed=0)
    result = fit(image, scene, model="metallic")
    print(demo_table(truth, result))
    return _finish_fit(args, image, result, scene, truth)


#: The table formats by the output file's extension.
TABLE_FORMATS = {".md": "md", ".csv": "csv", ".json": "json"}


def _table_format(args) -> str:
    """``--format``, else the output's extension, else Markdown; a file named as another
    format than the one asked for is refused (as ``export`` refuses one)."""
    named = TABLE_FORMATS.get(os.path.splitext(args.output or "")[1].lower())
    if args.format and named and named != args.format:
        raise InputError(f"{args.output} is named as a {named} file but --format {args.format} was asked for; "
                         f"name it .{args.format} or drop --format")
    return args.format or named or "md"


def cmd_table(args) -> int:
    from .. import table as T
    from ..files import write_text

    if args.output == "-":          # standard output, as without -o
        args.output = None
    check_outputs(args, "output", "plot")
    if args.list_sources:
        from ..ior import DEFAULT_SOURCES, list_sources
        default = DEFAULT_SOURCES.get(args.list_sources)
        for name in list_sources(args.list_sources):
            print(name + ("   (default)" if default and name.endswith("/" + default) else ""))
        return EXIT_OK
    if args.from_fits:
        if args.plot or (args.material and len(args.material) > 1):
            raise InputError("--from-fits takes at most one --material (whose measured F82 the fits are compared "
                             "with) and no --plot")
        rows = T.fits_table(args.from_fits, measured=args.material[0] if args.material else None,
                            colourspace=args.colourspace)
    else:
        rows = T.f0_table(args.material or None, colourspace=args.colourspace, clip=args.clip)
    text = T.format_rows(rows, _table_format(args), compare=args.compare)
    if args.output:
        write_text(args.output, text, force=args.force)
        print(f"wrote {args.output} ({len(rows)} rows)")
    else:
        print(text, end="")
    if args.plot:
        T.plot_swatches(args.plot, rows, force=args.force)
    return EXIT_OK
