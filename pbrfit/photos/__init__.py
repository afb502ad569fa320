"""Photographs: datasets of one sphere under many lights, where its sphere is, and joint fits.

* :mod:`~pbrfit.photos.layouts`: the DiLiGenT folder and pbrfit's dataset JSON, read into a
  :class:`Dataset`;
* :mod:`~pbrfit.photos.sphere`: the sphere from a mask (a robust circle fit) and the scene it
  implies (NumPy only);
* :mod:`~pbrfit.photos.joint`: one material fitted to all images, and its held-out error.

The names are loaded on first use, so that the NumPy-only modules (and
:mod:`pbrfit.calibrate`) import no JAX.
"""

import importlib

#: public name -> the module of this package that defines it
_EXPORTS = {"Dataset": "layouts", "View": "layouts", "load_dataset": "layouts", "read_directions": "layouts",
            "fit_circle": "sphere", "sphere_scene": "sphere", "fit_dataset": "joint", "lambertian": "joint",
            "relative_rms": "joint"}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'pbrfit.photos' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
