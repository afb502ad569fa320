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
import os
import sys

import numpy as np

from .files import write_text
from .imageio import write_image
from .material import F0_TABLE, Material
from .scene import Scene, default_scene
from .shading import render

__all__ = ["NOISE", "ROUGHNESSES", "SIZE", "add_noise", "generate", "truth_files"]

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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pbrfit.synthetic", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder", nargs="?", default="data_synthetic")
    parser.add_argument("--force", action="store_true", help="overwrite existing files")
    args = parser.parse_args(argv)
    from .errors import InputError
    try:
        paths = generate(args.folder, force=args.force)
    except InputError as e:
        print(f"pbrfit: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {len(paths)} materials (EXR, PNG, JSON) to {args.folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
