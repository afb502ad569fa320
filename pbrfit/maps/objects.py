"""Synthetic objects that are not spheres, painted with spatially varying materials, rendered
by pbrfit under many lights: the test objects of the maps (known normals, known maps).

Shapes (normal maps, camera coordinates: x right, y up, z towards the camera):
:func:`bumps` (a height field of Gaussian bumps on a square) and :func:`cylinder` (a vertical
cylinder seen side-on). Paint: :func:`painted` (gold lettering on red plastic on white paint
whose roughness rises smoothly from left to right) and :func:`uniform` (one material).
"""

from __future__ import annotations

import os

import numpy as np

from ..fitting.options import PARAMETRISATIONS
from ..geometry import surface_geometry
from ..imageio import write_image
from ..material import Material
from ..normals import NormalMap
from ..photos import Dataset
from ..scene import Light, default_scene
from ..synthetic import add_noise, light_directions
from .fit import view_incidence
from .solve import render_pixels

__all__ = ["GOLD", "RED_PLASTIC", "WHITE_PAINT", "bumps", "cylinder", "painted", "simulate_object", "uniform",
           "write_diligent"]

#: The paints of :func:`painted` (metallic workflow: albedo RGB, metallic, roughness).
GOLD = (1.0, 0.766, 0.336, 1.0, 0.3)
RED_PLASTIC = (0.7, 0.08, 0.06, 0.0, 0.35)
WHITE_PAINT = (0.85, 0.85, 0.8, 0.0, 0.3)        # roughness 0.3 at the left edge, 0.7 at the right


def bumps(size: int = 64, n_bumps: int = 9, height: float = 0.35, seed: int = 0) -> NormalMap:
    """A square height field ``z(x, y)`` of ``n_bumps`` Gaussian bumps (heights up to
    ``height`` of the square's half-side), filling a ``size`` x ``size`` image but a 2-pixel rim."""
    rng = np.random.default_rng(seed)
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, y = np.meshgrid(c, -c)
    hx, hy = np.zeros_like(x), np.zeros_like(x)
    for _ in range(n_bumps):
        cx, cy = rng.uniform(-0.8, 0.8, 2)
        s = rng.uniform(0.15, 0.35)
        a = height * rng.uniform(0.5, 1.0) * rng.choice([-1.0, 1.0])
        g = a * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * s * s))
        hx += -g * (x - cx) / (s * s)
        hy += -g * (y - cy) / (s * s)
    n = np.stack([-hx, -hy, np.ones_like(x)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    rim = np.zeros((size, size), bool)
    rim[2:-2, 2:-2] = True
    return NormalMap.from_array(np.where(rim[..., None], n, 0.0), "bumps")


def cylinder(size: int = 64, radius: float = 0.8) -> NormalMap:
    """A vertical cylinder of ``radius`` (of the half-width) seen side-on, its rows 10% to 90%
    of the image."""
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x = np.broadcast_to(c, (size, size))
    on = (np.abs(x) < radius * 0.97)
    on[: size // 10], on[size - size // 10:] = False, False
    nx = np.where(on, x / radius, 0.0)
    n = np.stack([nx, np.zeros_like(nx), np.sqrt(np.clip(1 - nx * nx, 0, None))], -1)
    return NormalMap.from_array(np.where(on[..., None], n, 0.0), "cylinder")


def painted(size: int = 64) -> np.ndarray:
    """Metallic-workflow parameters ``(size, size, 5)``: white paint (top third, roughness
    0.3 to 0.7 left to right), red plastic (below it), gold letters (bars in the plastic)."""
    rows, cols = np.mgrid[0:size, 0:size] / size
    p = np.empty((size, size, 5))
    p[:] = WHITE_PAINT
    p[..., 4] = 0.3 + 0.4 * cols
    plastic = rows >= 1 / 3
    p[plastic] = RED_PLASTIC
    letters = plastic & (rows > 0.45) & (rows < 0.85) & (((cols * 8) % 2) < 0.9) & (cols > 0.1) & (cols < 0.9)
    p[letters] = GOLD
    return p


def uniform(material: Material, size: int = 64) -> np.ndarray:
    """One material's parameter vector at every pixel ``(size, size, P)``."""
    return np.broadcast_to(PARAMETRISATIONS[material.model].vector(material), (size, size, 5)).copy()


def simulate_object(normals: NormalMap, params, *, model: str = "metallic", n_lights: int = 48, noise: float = 0.0,
                    seed: int = 0, directions=None) -> tuple[Dataset, np.ndarray]:
    """Render the per-pixel ``params`` ``(H, W, P)`` on the surface ``normals`` under
    ``n_lights`` directional lights of irradiance 1 (:func:`pbrfit.synthetic.light_directions`,
    or ``directions``), with Gaussian noise of ``noise`` times each pixel's value (:func:`pbrfit.synthetic.add_noise`):
    a :class:`~pbrfit.photos.Dataset` (with its normal map) and the noise-free images."""
    h, w = normals.valid.shape
    scene = default_scene(w, h)
    dirs = light_directions(n_lights) if directions is None else np.asarray(directions, float)
    lights = [(Light("directional", (1.0, 1.0, 1.0), direction=tuple(d), irradiance=1.0),) for d in dirs]
    geom = surface_geometry(scene, normals, dtype=np.float32)
    idx = np.flatnonzero(geom.mask)
    inc = view_incidence(scene, geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx], lights)
    pred = render_pixels(np.asarray(params, np.float32).reshape(-1, params.shape[-1])[idx], inc, model=model)
    clean = np.zeros((len(dirs), h * w, 3), np.float32)
    clean[:, idx] = np.transpose(pred, (2, 0, 1))
    clean = clean.reshape(len(dirs), h, w, 3)
    images = clean
    if noise > 0:
        images = np.stack([add_noise(im, noise, seed + i) for i, im in enumerate(clean)])
    data = Dataset.from_arrays(images, [lt[0] for lt in lights], normals=normals, mask=geom.mask, name="object")
    return data, clean


def write_diligent(dataset: Dataset, folder, *, normals: str = "normals.exr") -> None:
    """Write a dataset of directional lights (one per image) as a DiLiGenT object folder:
    ``000.exr``, ... with ``filenames.txt``, ``light_directions.txt``, ``mask.png`` and its
    normal map as ``normals`` (``normals.exr``, or ``Normal_gt.mat`` as DiLiGenT ships it)."""
    import scipy.io

    folder = os.fspath(folder)
    names = [f"{i:03d}.exr" for i in range(len(dataset.views))]
    for name, view in zip(names, dataset.views):
        write_image(os.path.join(folder, name), view.image.pixels)
    with open(os.path.join(folder, "filenames.txt"), "w") as f:
        f.write("\n".join(names) + "\n")
    np.savetxt(os.path.join(folder, "light_directions.txt"), [v.lights[0].direction for v in dataset.views])
    mask = dataset.mask if dataset.mask is not None else dataset.normals.valid
    write_image(os.path.join(folder, "mask.png"), mask.astype(np.float32), bits=8, encoding="linear")
    n = np.where(dataset.normals.valid[..., None], dataset.normals.normal, 0.0)
    if normals.endswith(".mat"):
        scipy.io.savemat(os.path.join(folder, normals), {"Normal_gt": n})
    else:
        write_image(os.path.join(folder, normals), n)
