"""pbrfit: recover physically based material parameters from images of a sphere.

The pipeline, one module each: :mod:`~pbrfit.scene` (camera, sphere, lights) ->
:mod:`~pbrfit.brdf` (the lecture's BRDF terms) -> :mod:`~pbrfit.render` (the point-light
rendering equation) -> :mod:`~pbrfit.fit` (least squares with optimistix) ->
:mod:`~pbrfit.imageio` (EXR/HDR/PNG/TIFF through OpenImageIO) and :mod:`~pbrfit.cli`.

The names below are loaded on first use, so that ``import pbrfit.cli`` (and
``pbrfit --help``) does not import JAX.
"""

import importlib
import sys
import types
from importlib.metadata import PackageNotFoundError, version

#: public name -> the module that defines it
_EXPORTS = {
    "GEOMETRIES": "names", "MODELS": "names", "InputError": "errors",
    "FitFailure": "fit", "FitResult": "fit", "fit": "fit", "fit_batch": "fit",
    "Image": "imageio", "read_image": "imageio", "write_image": "imageio",
    "f0_from_ior": "ior", "F0_TABLE": "material", "Material": "material", "render": "render",
    "Camera": "scene", "Light": "scene", "Scene": "scene", "Sphere": "scene",
    "default_scene": "scene", "load_scene": "scene", "f0_table": "table", "fits_table": "table",
}

__all__ = sorted(_EXPORTS)


class _Package(types.ModuleType):
    """``pbrfit.fit`` and ``pbrfit.render`` are the functions, although modules of the same
    names exist: importing such a module binds the package attribute to the module, and this
    binds it to the module's function of that name instead (the module stays in sys.modules)."""

    def __setattr__(self, name, value):
        if isinstance(value, types.ModuleType) and _EXPORTS.get(name) == name:
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'pbrfit' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


try:
    __version__ = version("pbrfit")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"
