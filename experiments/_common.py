"""Helpers shared by the study scripts of experiments/: arguments, results folder, seeded noise,
image files, scenes, tables.

Each study runs as ``python experiments/NAME.py [--quick] [--out DIR]`` and writes its figures
(PNG) and numbers (CSV, JSON) to ``experiments/results/NAME/`` unless told ``--out``.
"""

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from pbrfit import Scene, read_image, write_image  # noqa: E402
from pbrfit.shading import render  # noqa: E402
from pbrfit.synthetic import add_noise  # noqa: E402

#: Reference data beside the checkout (absent in a user's fresh clone: studies that need it skip).
SHARED_DATA = REPO.parent / "shared" / "data"

#: Input files a study can pass its renders through: name -> (extension, bits).
FORMATS = {"png8": (".png", 8), "png16": (".png", 16), "exr": (".exr", None)}


def parse_args(name: str, doc: str, *, quick_help: str = "a few cases, for a smoke test (< 1 min)"):
    """``--quick`` and ``--out DIR`` (default experiments/results/NAME), with the folder made."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument("--out", type=Path, default=REPO / "experiments" / "results" / name,
                        help=f"results folder (default experiments/results/{name})")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    args.started = time.perf_counter()
    return args


def noisy(pixels: np.ndarray, sigma: float, seed: int) -> np.ndarray:
    """Relative Gaussian noise as in pbrfit.synthetic (``sigma`` times each pixel's value)."""
    return add_noise(pixels, sigma, seed) if sigma > 0 else np.asarray(pixels, np.float32)


def through_file(pixels: np.ndarray, fmt: str, folder, name: str = "image"):
    """Write linear radiance as a real file (``png8``/``png16``: sRGB-encoded integers, clipped
    at white; ``exr``: float) and read it back: the :class:`pbrfit.Image` a user's fit sees."""
    ext, bits = FORMATS[fmt]
    path = Path(folder) / f"{name}{ext}"
    write_image(path, pixels, bits=bits, force=True)
    return read_image(path)


def with_exposure(scene: Scene, exposure: float) -> Scene:
    data = scene.to_dict()
    data["camera"]["exposure"] = float(exposure)
    return Scene.from_dict(data, "study scene")


def exposed_for(scene: Scene, material, *, peak: float = 0.8, geometry: str = "schlick-ggx") -> Scene:
    """``scene`` with the camera's exposure set so that the brightest pixel of ``material`` is
    at ``peak`` of white, as a photographer avoiding clipping would (the fit is told it)."""
    raw = render(material, with_exposure(scene, 0.0), geometry=geometry)
    return with_exposure(scene, math.log2(peak / float(raw.max())))


def relative_rms(pred, target) -> float:
    pred, target = np.asarray(pred, np.float64), np.asarray(target, np.float64)
    return float(np.sqrt(np.sum(np.square(pred - target)) / np.sum(np.square(target))))


def write_json(path, data) -> None:
    Path(path).write_text(json.dumps(data, indent=1, default=_jsonable) + "\n")


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return x.name
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def write_csv(path, rows) -> None:
    keys = list(dict.fromkeys(k for row in rows for k in row))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        for row in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})


def print_table(rows, columns, title=None) -> None:
    """A fixed-width table of ``rows`` (dicts) over ``columns`` (key or (key, header))."""
    cols = [(c, c) if isinstance(c, str) else c for c in columns]

    def fmt(v):
        if isinstance(v, float):
            return "nan" if not math.isfinite(v) else (f"{v:.3g}" if abs(v) < 1e-2 or abs(v) >= 1e3 else f"{v:.4f}")
        return "-" if v is None else str(v)

    cells = [[fmt(row.get(k)) for k, _ in cols] for row in rows]
    widths = [max([len(h)] + [len(c[i]) for c in cells]) for i, (_, h) in enumerate(cols)]
    if title:
        print(f"\n{title}")
    print("  ".join(h.ljust(w) for (_, h), w in zip(cols, widths)))
    for c in cells:
        print("  ".join(v.ljust(w) for v, w in zip(c, widths)))


def finish(args, name: str) -> None:
    print(f"\n{name}: {'quick' if args.quick else 'full'} run in {time.perf_counter() - args.started:.0f} s; "
          f"results in {args.out}", flush=True)
