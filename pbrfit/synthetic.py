"""The synthetic data set: the lecture's ten materials at four roughnesses.

Regenerate it (bit for bit on the machine that made it, within float32 rounding on
another CPU) with::

    python -m pbrfit.synthetic data_synthetic --force

Each material x roughness gives three files in the folder:

* ``NAME_rR.exr``: the render in the default scene at 128x128, float32 linear radiance,
  recorded with the camera's exposure at -9 stops (x 1/512) so that no highlight clips;
* ``NAME_rR.png``: the same render with 1% Gaussian noise (standard deviation 0.01 times
  each pixel's linear value, seeded), then sRGB-encoded at 16 bits;
* ``NAME_rR.json``: the ground truth (material, noise, seed, file names).

``scene.json`` is the scene all of them were rendered in.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

from .choices import check
from .errors import InputError
from .files import write_text
from .imageio import write_image
from .material import F0_TABLE, Material
from .scene import Scene, default_scene
from .shading import render

__all__ = ["NOISE", "PHOTO_LAYOUTS", "ROUGHNESSES", "SHINY_PLASTIC", "SIZE", "add_noise", "generate", "simulate_chrome",
           "light_directions", "noise_floor", "simulate_photos", "truth_files"]

ROUGHNESSES = (0.1, 0.3, 0.5, 0.8)
SIZE = 128
NOISE = 0.01
EXPOSURE = -9.0


def add_noise(pixels: np.ndarray, sigma: float, seed: int) -> np.ndarray:
    """Linear radiance times ``1 + sigma * N(0, 1)``: Gaussian noise whose standard deviation
    is the fraction ``sigma`` of each pixel's value (NumPy's PCG64, seeded, so the same seed
    gives the same noise on every machine)."""
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, 1.0, size=pixels.shape)
    return (pixels.astype(np.float64) * (1.0 + sigma * noise)).astype(np.float32)


def _write_json(path: str, data, force: bool) -> None:
    write_text(path, json.dumps(data, indent=2) + "\n", force=force)


def synthetic_scene() -> Scene:
    """The default scene at 128x128 with the camera's exposure at -9 stops, so that no
    highlight of the set clips in the PNG files (the brightest, silver at roughness 0.1,
    peaks at 0.8)."""
    data = default_scene(SIZE).to_dict()
    data["camera"]["exposure"] = EXPOSURE
    return Scene.from_dict(data, "synthetic scene")


def generate(folder: str | os.PathLike, *, force: bool = False) -> list[str]:
    """Render the whole set into ``folder``; returns the ground-truth JSON paths."""
    folder = os.fspath(folder)
    os.makedirs(folder, exist_ok=True)
    scene = synthetic_scene()
    _write_json(os.path.join(folder, "scene.json"), scene.to_dict(), force)
    written = []
    for i, name in enumerate(F0_TABLE):
        for j, roughness in enumerate(ROUGHNESSES):
            material = Material.from_table(name, roughness)
            stem = f"{name}_r{roughness:.1f}"
            seed = 1000 + 10 * i + j
            clean = render(material, scene)
            write_image(os.path.join(folder, stem + ".exr"), clean, force=force)
            write_image(os.path.join(folder, stem + ".png"), add_noise(clean, NOISE, seed),
                        bits=16, force=force)
            truth = {"material": name, "truth": material.to_dict(), "scene": "scene.json",
                     "exr": stem + ".exr", "png": stem + ".png",
                     "png_noise": {"sigma": NOISE, "seed": seed,
                                   "note": "Gaussian, sigma times each pixel's linear value, added before sRGB "
                                           "encoding"}}
            path = os.path.join(folder, stem + ".json")
            _write_json(path, truth, force)
            written.append(path)
    return written


def truth_files(folder: str | os.PathLike) -> list[str]:
    """The ground-truth JSON files of a generated set, in table order."""
    folder = os.fspath(folder)
    return [os.path.join(folder, f"{name}_r{r:.1f}.json") for name in F0_TABLE for r in ROUGHNESSES]


# --- photographs -----------------------------------------------------------------------------

#: The simulator's default material: a shiny red plastic whose highlight is 3-6 pixels wide on
#: a sphere of radius 40 px (alpha = 0.09).
SHINY_PLASTIC = Material.metallic_workflow((0.62, 0.21, 0.09), 0.0, 0.3)

#: The simulated layouts: DiLiGenT folder, CSE 455 folder (NAME.N.png, NAME.mask.png, lights.txt),
#: and pbrfit's dataset JSON.
PHOTO_LAYOUTS = ("diligent", "cse455", "json")


def light_directions(n: int) -> np.ndarray:
    """``n`` unit light directions spread like a photometric-stereo dome's: golden-angle
    azimuths, 12 to 60 degrees from the view axis (camera coordinates, towards the light)."""
    i = np.arange(n) + 0.5
    azimuth = i * np.pi * (3.0 - np.sqrt(5.0))
    theta = np.radians(12.0 + 48.0 * np.sqrt(i / n))
    return np.stack([np.sin(theta) * np.cos(azimuth), np.sin(theta) * np.sin(azimuth), np.cos(theta)], 1)


def simulate_photos(folder: str | os.PathLike, material: Material = SHINY_PLASTIC, *, layout: str = "diligent",
                    n_lights: int = 96, size: int = 112, radius_px: float = 40.0, bits: int = 16,
                    exposure: float = 2.2, white_balance=(1.0, 1.0, 1.0), full_well: float = 20000.0,
                    read_noise: float = 1e-4, seed: int = 0, near: float | None = None, falloff: float = 2.0,
                    force: bool = False) -> dict:
    """Write a photograph set of ``material`` as a camera would record it, and return its truth.

    One directional light per image (:func:`light_directions`); with ``near``, an LED instead,
    ``near`` sphere radii from the sphere's centre in that direction, facing 10 degrees off the
    centre with ``cos^falloff`` (intensity ``near^2``: about unit irradiance; in the DiLiGenT
    layout ``light_positions.txt`` and ``light_axes.txt``, not in the CSE 455 one). Each of a slightly different
    RGB intensity (written to ``light_intensities.txt`` in the DiLiGenT layout, folded into the
    light's colour in the JSON layout, and left unknown in the CSE 455 layout, where it is 1);
    a sphere of ``radius_px`` off the image centre; the camera records ``exposure *
    white_balance * radiance`` (both unknown to a fit) with shot noise (``full_well``
    electrons at white) and read noise (standard deviation ``read_noise`` of white), clips at
    white, and quantises to ``bits`` (linear PNG). The mask has a ragged edge (pixels within
    1.5 px of the rim dropped at random). The truth JSON (``truth.json``, also returned) holds
    the material, the camera and, per image, the sums of the expected noise variance and of
    the squared signal over the unclipped mask pixels within 0.95 of the radius: the noise
    floor of a held-out relative RMS is ``sqrt(sum noise / sum signal)`` over the held-out
    images.
    """
    from .photos.sphere import sphere_scene

    check("layout", layout, PHOTO_LAYOUTS)
    folder = os.fspath(folder)
    os.makedirs(folder, exist_ok=True)
    rng = np.random.default_rng(seed)
    center = (size / 2 + 3.3, size / 2 - 2.1)
    base = sphere_scene(size, size, center, radius_px)
    dirs = light_directions(n_lights)
    intensities = rng.uniform(0.8, 1.2, (n_lights, 3)) if layout != "cse455" else np.ones((n_lights, 3))
    geom_mask, radial = _sphere_pixels(base)
    mask = _ragged(geom_mask, center, radius_px, rng)
    counted = mask & (radial <= 0.95)
    gain = exposure * np.asarray(white_balance, float)
    maxcode = 2 ** bits - 1
    stem = {"diligent": "{i:03d}.png", "cse455": "sphere.{i}.png", "json": "view{i:03d}.png"}[layout]
    if near is not None and layout == "cse455":
        raise InputError("the CSE 455 layout holds light directions only; simulate near lights with layout "
                         "\"diligent\" or \"json\"")
    lights = [{"type": "directional", "direction": d.tolist(), "irradiance": 1.0} for d in dirs] if near is None \
        else _leds(dirs, np.asarray(base.sphere.center), near, falloff, rng)
    names, stats = [], []
    for i, light in enumerate(lights):
        scene = Scene.from_dict({**base.to_dict(), "lights": [light]}, "simulated scene")
        clean = render(material, scene).astype(np.float64) * intensities[i] * gain
        var = clean / full_well + read_noise ** 2 + 1.0 / (12.0 * maxcode ** 2)
        recorded = np.round(np.clip(clean + rng.normal(size=clean.shape) * np.sqrt(var - 1.0 / (12.0 * maxcode ** 2)),
                                    0.0, 1.0) * maxcode) / maxcode
        unclipped = counted & (clean < 1.0).all(-1) & (recorded < 1.0).all(-1)
        names.append(stem.format(i=i))
        write_image(os.path.join(folder, names[-1]), recorded, encoding="linear", bits=bits, force=force)
        stats.append({"file": names[-1], "noise_sq": float(var[unclipped].sum()),
                      "signal_sq": float(np.square(clean[unclipped]).sum()),
                      "clipped": int((counted & ~unclipped).sum())})
    mask_name = {"diligent": "mask.png", "cse455": "sphere.mask.png", "json": "mask.png"}[layout]
    write_image(os.path.join(folder, mask_name), mask.astype(np.float32), encoding="linear", bits=8, force=force)
    if layout == "diligent":
        write_text(os.path.join(folder, "filenames.txt"), "".join(n + "\n" for n in names), force=force)
        if near is None:
            write_text(os.path.join(folder, "light_directions.txt"), _rows(dirs), force=force)
        else:
            write_text(os.path.join(folder, "light_positions.txt"), _rows([l["position"] for l in lights]),
                       force=force)
            write_text(os.path.join(folder, "light_axes.txt"), _rows([[*l["axis"], l["falloff"]] for l in lights]),
                       force=force)
        write_text(os.path.join(folder, "light_intensities.txt"), _rows(intensities), force=force)
    elif layout == "cse455":
        write_text(os.path.join(folder, "lights.txt"), f"{n_lights}\n" + _rows(dirs), force=force)
    else:
        spec = {"images": [{"file": n, "lights": [{**light, "color": c.tolist()}]}
                           for n, light, c in zip(names, lights, intensities)],
                "mask": mask_name, "encoding": "linear"}
        _write_json(os.path.join(folder, "dataset.json"), spec, force)
    truth = {"material": material.to_dict(), "layout": layout, "near": near, "exposure": exposure,
             "white_balance": list(white_balance), "bits": bits, "full_well": full_well,
             "read_noise": read_noise, "center_px": list(center), "radius_px": radius_px, "images": stats}
    _write_json(os.path.join(folder, "truth.json"), truth, force)
    return truth


def _leds(dirs, center, near: float, falloff: float, rng) -> list[dict]:
    """LEDs ``near`` radii from ``center`` along ``dirs``, each facing 10 degrees off the centre
    (towards a random side), of intensity ``near^2``."""
    out = []
    for d in dirs:
        side = np.cross(d, rng.normal(size=3))
        side /= np.linalg.norm(side)
        axis = -np.cos(np.radians(10.0)) * d + np.sin(np.radians(10.0)) * side
        out.append({"type": "point", "position": (center + near * d).tolist(), "intensity": near ** 2,
                    "axis": axis.tolist(), "falloff": falloff})
    return out


def simulate_chrome(folder: str | os.PathLike, *, n_lights: int = 24, size: int = 96, radius_px: float = 40.0,
                    roughness: float = 0.15, overexposure: float = 50.0, seed: int = 0, fov: float | None = None,
                    distance: float = 4.0, force: bool = False) -> dict:
    """Write a chrome-sphere calibration set as an 8-bit sRGB camera records it (DiLiGenT
    layout: ``filenames.txt``, ``NNN.png``, ``mask.png``) and return its truth (the light
    directions, camera coordinates). One directional light per image (:func:`light_directions`);
    the sphere (off the image centre) a near-mirror metal of ``roughness``, each pixel its
    square's average (``supersample=4``), exposed so that the highlight's peak is
    ``overexposure`` times white: a clipped blob of a few pixels, as chrome balls are shot.
    With ``fov`` (degrees) the camera is a pinhole at the origin looking along -z, the unit
    sphere ``distance`` away a little off the axis (``radius_px`` unused); the truth then holds
    its ``focal_px`` and ``principal_px``."""
    from .photos.sphere import sphere_scene

    folder = os.fspath(folder)
    os.makedirs(folder, exist_ok=True)
    rng = np.random.default_rng(seed)
    center = (size / 2 + 2.4, size / 2 - 1.7)
    camera = {}
    if fov is None:
        base = sphere_scene(size, size, center, radius_px)
    else:
        off = np.array([0.06, -0.04, -1.0])
        base = Scene.from_dict({"camera": {"projection": "perspective", "fov": fov, "position": [0, 0, 0],
                                           "target": [0, 0, -1], "width": size, "height": size},
                                "sphere": {"center": (distance * off / np.linalg.norm(off)).tolist(), "radius": 1.0},
                                "lights": [{"type": "directional", "direction": [0, 0, 1], "irradiance": 1.0}]},
                               "simulated chrome")
        camera = {"focal_px": size / 2 / math.tan(math.radians(fov) / 2), "principal_px": [size / 2, size / 2]}
    chrome = Material.metallic_workflow((0.9, 0.9, 0.9), 1.0, roughness)
    dirs = light_directions(n_lights)
    names = []
    for i, d in enumerate(dirs):
        scene = Scene.from_dict({**base.to_dict(), "lights": [
            {"type": "directional", "direction": d.tolist(), "irradiance": 1.0}]}, "simulated chrome")
        clean = render(chrome, scene, supersample=4).astype(np.float64)
        clean *= overexposure / clean.max()
        noisy = np.clip(clean + rng.normal(scale=2e-3, size=clean.shape), 0.0, 1.0)
        names.append(f"{i:03d}.png")
        write_image(os.path.join(folder, names[-1]), noisy.astype(np.float32), encoding="srgb", bits=8, force=force)
    mask, _ = _sphere_pixels(base)
    write_image(os.path.join(folder, "mask.png"), mask.astype(np.float32), encoding="linear", bits=8, force=force)
    write_text(os.path.join(folder, "filenames.txt"), "".join(n + "\n" for n in names), force=force)
    truth = {"directions": dirs.tolist(), "center_px": list(center), "radius_px": radius_px, "roughness": roughness,
             "overexposure": overexposure, **camera}
    _write_json(os.path.join(folder, "truth.json"), truth, force)
    return truth


def noise_floor(truth: dict, files=None) -> float:
    """The relative RMS a perfect model would score on ``files`` (all images when None) of a
    :func:`simulate_photos` set: ``sqrt(sum noise / sum signal)``."""
    rows = [im for im in truth["images"] if files is None or im["file"] in set(files)]
    return float(np.sqrt(sum(r["noise_sq"] for r in rows) / sum(r["signal_sq"] for r in rows)))


def _sphere_pixels(scene: Scene):
    from .geometry import pixel_geometry
    geom = pixel_geometry(scene, np.float64)
    return geom.mask, np.hypot(geom.normal[..., 0], geom.normal[..., 1])


def _ragged(mask, center, radius_px, rng) -> np.ndarray:
    h, w = mask.shape
    ys, xs = np.mgrid[0:h, 0:w]
    rim = np.hypot(xs + 0.5 - center[0], ys + 0.5 - center[1]) > radius_px - 1.5
    return mask & ~(rim & (rng.random(mask.shape) < 0.4))


def _rows(values) -> str:
    return "".join(" ".join(f"{v:.6f}" for v in row) + "\n" for row in np.asarray(values))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pbrfit.synthetic", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", nargs="?", default="data_synthetic")
    parser.add_argument("--force", action="store_true", help="overwrite existing files")
    args = parser.parse_args(argv)
    try:
        paths = generate(args.folder, force=args.force)
    except InputError as e:
        print(f"pbrfit: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {len(paths)} materials (EXR, PNG, JSON) to {args.folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
