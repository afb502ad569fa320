"""pbrfit: recover physically based material parameters from images of a sphere.

The pipeline, one module (or package) each: :mod:`~pbrfit.scene` (camera, sphere, lights) ->
:mod:`~pbrfit.geometry` (rays, normals, light paths) -> :mod:`~pbrfit.brdf` (the lecture's
BRDF terms) -> :mod:`~pbrfit.shading` (the point-light rendering equation, :func:`render`) ->
:mod:`~pbrfit.fitting` (least squares with optimistix: :func:`fit`, :func:`fit_batch`, and the
seam for inverse-rendering experiments) -> :mod:`~pbrfit.result` and :mod:`~pbrfit.report`;
photographs in :mod:`~pbrfit.photos`; known surfaces in :mod:`~pbrfit.normals` and per-pixel
material maps in :mod:`~pbrfit.maps`; files through :mod:`~pbrfit.imageio` and
:mod:`~pbrfit.files`; tables, exports and figures in :mod:`~pbrfit.table`,
:mod:`~pbrfit.exports` and :mod:`~pbrfit.plot`; the command line in :mod:`~pbrfit.cli`.

The names below are loaded on first use, so that ``import pbrfit.cli`` (and
``pbrfit --help``) does not import JAX.
"""

from importlib.metadata import PackageNotFoundError, version

from .lazy import lazy_exports

#: public name -> the module that defines it
_EXPORTS = {
    "ENCODINGS": "choices", "FRESNELS": "choices", "GEOMETRIES": "choices", "LOSSES": "choices", "MODELS": "choices",
    "SCALES": "choices",
    "InputError": "errors", "InputWarning": "errors", "FitFailure": "result", "FitResult": "result", "Status": "result",
    "fit": "fitting", "fit_batch": "fitting", "Options": "fitting",
    "Dataset": "photos", "fit_dataset": "photos", "load_dataset": "photos",
    "Maps": "maps", "fit_maps": "maps", "write_maps": "maps", "NormalMap": "normals", "read_normals": "normals",
    "Image": "imageio", "read_image": "imageio", "write_image": "imageio",
    "f0_from_ior": "ior", "F0_TABLE": "material", "Material": "material", "render": "shading",
    "Camera": "scene", "Light": "scene", "Scene": "scene", "Sphere": "scene",
    "default_scene": "scene", "load_scene": "scene", "f0_table": "table", "fits_table": "table",
    "export": "exports", "load_result": "exports", "calibrate_lights": "calibrate",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)


try:
    __version__ = version("pbrfit")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"
