"""The maps on disk: textures a renderer reads, ``maps.json``, and a glTF material.

``write_maps(maps, folder)`` writes, for each map NAME (``albedo``, ``metallic``, ``roughness``
of the metallic workflow, ``f0``, ``diffuse`` of both):

* ``NAME.exr`` (linear float, NaN-free: 0 off the mask; one channel, Y, for the single-value
  maps: metallic, roughness, their standard errors, the residual) and ``NAME.png`` (8-bit; colour maps
  sRGB-encoded, ``metallic`` and ``roughness`` linear, as glTF expects), ``NAME_stderr.exr``;
* ``residual.exr`` (each pixel's relative RMS residual), ``mask.png``, ``filled.png`` (white
  where the fill gave the roughness) and ``shared.png`` (white where the pixel took the
  uniform material; :mod:`pbrfit.maps.fit`);
* ``maps.json``: model, geometry, camera scale, the uniform fit, pixel counts, file names and
  each PNG's encoding (``png_encoding``: ``"srgb"`` for the colour maps, ``"linear"`` for the
  others);
* ``maps.png`` (given the dataset): the maps side by side, and photo / render / residual for
  three of its images;
* ``material.gltf`` (with ``quad.bin``): a quad the size of the image whose
  ``pbrMetallicRoughness`` uses ``albedo.png`` as base colour and ``metal_rough.png``
  (glTF's packing: roughness in G, metallic in B), and ``normal.png`` as ``normalTexture``
  (tangent space of the quad: x right, y up, the camera's axes). Metallic workflow only.

The folder is written whole or not at all: into a temporary folder beside it, renamed at
the end; an existing folder is replaced only with ``force``.
"""

from __future__ import annotations

import os
import shutil
import tempfile

import numpy as np

from ..errors import InputError
from ..imageio import write_image
from ..jsonfile import dump_json
from .fit import Maps

__all__ = ["holds", "write_maps"]

_LINEAR_PNG = ("metallic", "roughness")


def holds(folder: str, path: str) -> bool:
    """Whether ``path`` is ``folder`` or lies inside it (links followed)."""
    folder, path = os.path.realpath(folder), os.path.realpath(path)
    return os.path.commonpath([folder, path]) == folder


def _zeros(x):
    return np.where(np.isfinite(x), x, 0.0).astype(np.float32)


def write_maps(maps: Maps, folder: str | os.PathLike, *, normals=None, dataset=None, force: bool = False) -> list[str]:
    """Write ``maps`` into ``folder`` (see the module docstring); ``normals`` (an ``(H, W, 3)``
    array, camera coordinates) for the glTF's normal texture; with the ``dataset`` they were
    fitted to, also ``maps.png`` (:func:`pbrfit.plot.plot_maps`). Returns the files written."""
    folder = os.fspath(folder)
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise InputError(f"{folder} is a file, not a folder; the maps are a folder of files: name a new folder "
                         "(force replaces a folder of maps, never a file)")
    if os.path.exists(folder) and not force:
        raise InputError(f"{folder} already exists; pass --force to replace it (force=True from Python)")
    for view in dataset.views if dataset is not None and os.path.isdir(folder) else ():
        if view.image.path and holds(folder, view.image.path):
            raise InputError(f"{folder} holds the images the maps were fitted to ({view.image.path}); replacing it "
                             "would delete them: write the maps to another folder")
    parent = os.path.dirname(os.path.abspath(folder))
    if not os.path.isdir(parent):
        raise InputError(f"cannot write {folder}: its parent folder {parent} does not exist; create it first")
    tmp = tempfile.mkdtemp(prefix=".maps-", dir=parent)
    try:
        files = _write_all(maps, tmp, normals)
        if dataset is not None:
            from ..plot import plot_maps
            plot_maps(os.path.join(tmp, "maps.png"), maps, dataset)
            files = sorted(files + ["maps.png"])
        if os.path.exists(folder):
            shutil.rmtree(folder)
        os.rename(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return files


def _write_all(maps: Maps, out: str, normals) -> list[str]:
    files = []
    png_encoding = {}       # as each PNG is written (write_image's default: sRGB)

    def image(name, pixels, **kw):
        write_image(os.path.join(out, name), pixels, **kw)
        files.append(name)
        if name.endswith(".png"):
            png_encoding[name] = kw.get("encoding") or "srgb"

    for name in maps.map_names():
        values, se = maps[name], maps[name + "_stderr"]
        image(f"{name}.exr", _zeros(values))
        image(f"{name}_stderr.exr", _zeros(se))
        image(f"{name}.png", np.clip(_zeros(values), 0, 1), bits=8,
              encoding="linear" if name in _LINEAR_PNG else None)
    image("residual.exr", _zeros(maps.residual))
    image("mask.png", maps.mask.astype(np.float32), bits=8, encoding="linear")
    roughness = maps.names.index("roughness")
    image("filled.png", maps.filled[..., roughness].astype(np.float32), bits=8, encoding="linear")
    image("shared.png", maps.shared.astype(np.float32), bits=8, encoding="linear")
    if maps.model == "metallic":
        files += _gltf(maps, out, normals, image)
    u = maps.uniform
    data = {"model": maps.model, "geometry": maps.geometry, "fill": maps.fill,
            "camera_scale": [float(x) for x in maps.camera_scale],
            "relative_rms": maps.relative_rms,
            "exposure": u.exposure, "white_balance": None if u.white_balance is None else list(u.white_balance),
            "pixels": int(maps.mask.sum()), "pixels_filled": int(maps.filled[..., roughness].sum()),
            "pixels_shared": int(maps.shared.sum()),
            "size": [int(maps.mask.shape[1]), int(maps.mask.shape[0])],
            "median_relative_residual": float(np.nanmedian(maps.residual)),
            "seconds": maps.seconds, "holdout": maps.holdout, "uniform_fit": u.to_dict(),
            "png_encoding": png_encoding,
            "files": sorted(files + ["maps.json"])}
    with open(os.path.join(out, "maps.json"), "w", encoding="utf-8") as f:
        f.write(dump_json(data, indent=2) + "\n")
    return sorted(files + ["maps.json"])


def _gltf(maps: Maps, out: str, normals, image) -> list[str]:
    import pygltflib as g

    h, w = maps.mask.shape
    mr = np.zeros((h, w, 3), np.float32)
    mr[..., 1], mr[..., 2] = _zeros(maps["roughness"]), _zeros(maps["metallic"])
    image("metal_rough.png", np.clip(mr, 0, 1), bits=8, encoding="linear")
    n = np.zeros((h, w, 3)) + [0.0, 0.0, 1.0] if normals is None else np.asarray(normals, float)
    image("normal.png", np.clip(n * 0.5 + 0.5, 0, 1).astype(np.float32), bits=8, encoding="linear")
    # a quad in the image's aspect, facing +z; uv (0, 0) at the image's top-left corner
    sx, sy = w / max(w, h), h / max(w, h)
    pos = np.array([[-sx, -sy, 0], [sx, -sy, 0], [sx, sy, 0], [-sx, sy, 0]], np.float32)
    nor = np.tile(np.float32([0, 0, 1]), (4, 1))
    tan = np.tile(np.float32([1, 0, 0, 1]), (4, 1))
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)
    idx = np.array([0, 1, 2, 0, 2, 3], np.uint16)
    blobs = [pos.tobytes(), nor.tobytes(), tan.tobytes(), uv.tobytes(), idx.tobytes()]
    offsets = np.cumsum([0] + [len(b) for b in blobs])
    with open(os.path.join(out, "quad.bin"), "wb") as f:
        f.write(b"".join(blobs))
    views = [g.BufferView(buffer=0, byteOffset=int(o), byteLength=len(b),
                          target=g.ELEMENT_ARRAY_BUFFER if i == 4 else g.ARRAY_BUFFER)
             for i, (o, b) in enumerate(zip(offsets, blobs))]
    acc = [g.Accessor(bufferView=0, componentType=g.FLOAT, count=4, type=g.VEC3, min=pos.min(0).tolist(),
                      max=pos.max(0).tolist()),
           g.Accessor(bufferView=1, componentType=g.FLOAT, count=4, type=g.VEC3),
           g.Accessor(bufferView=2, componentType=g.FLOAT, count=4, type=g.VEC4),
           g.Accessor(bufferView=3, componentType=g.FLOAT, count=4, type=g.VEC2),
           g.Accessor(bufferView=4, componentType=g.UNSIGNED_SHORT, count=6, type=g.SCALAR)]
    material = g.Material(name="pbrfit maps", pbrMetallicRoughness=g.PbrMetallicRoughness(
        baseColorTexture=g.TextureInfo(index=0), metallicRoughnessTexture=g.TextureInfo(index=1),
        metallicFactor=1.0, roughnessFactor=1.0), normalTexture=g.NormalMaterialTexture(index=2))
    doc = g.GLTF2(
        asset=g.Asset(version="2.0", generator="pbrfit"), scene=0, scenes=[g.Scene(nodes=[0])],
        nodes=[g.Node(mesh=0, name="quad")],
        meshes=[g.Mesh(primitives=[g.Primitive(attributes=g.Attributes(POSITION=0, NORMAL=1, TANGENT=2, TEXCOORD_0=3),
                                               indices=4, material=0)])],
        materials=[material], buffers=[g.Buffer(uri="quad.bin", byteLength=int(offsets[-1]))], bufferViews=views,
        accessors=acc, images=[g.Image(uri="albedo.png"), g.Image(uri="metal_rough.png"), g.Image(uri="normal.png")],
        samplers=[g.Sampler(magFilter=g.LINEAR, minFilter=g.LINEAR)],
        textures=[g.Texture(source=i, sampler=0) for i in range(3)])
    doc.save(os.path.join(out, "material.gltf"))
    return ["quad.bin", "material.gltf"]
