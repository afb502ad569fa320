"""Photographs: datasets of one sphere under many lights, where its sphere is, and joint fits.

* :mod:`~pbrfit.photos.layouts`: the DiLiGenT and CSE 455 folders and pbrfit's dataset JSON,
  read into a :class:`Dataset`;
* :mod:`~pbrfit.photos.sphere`: the sphere from a mask (a robust circle fit) and the scene it
  implies (NumPy only);
* :mod:`~pbrfit.photos.refine`: the sphere's centre and radius refined by the images;
* :mod:`~pbrfit.photos.limit`: the best any isotropic BRDF could do (a non-parametric fit);
* :mod:`~pbrfit.photos.joint`: one material fitted to all images, and its held-out error;
* :mod:`~pbrfit.photos.lights`: the images' lights refined with the material.

The names are loaded on first use, so that the NumPy-only modules (and
:mod:`pbrfit.calibrate`) import no JAX.
"""

from ..lazy import lazy_exports

#: public name -> the module of this package that defines it
_EXPORTS = {"Dataset": "layouts", "View": "layouts", "load_dataset": "layouts", "read_directions": "layouts",
            "fit_circle": "sphere", "sphere_scene": "sphere", "fit_dataset": "joint", "lambertian": "joint",
            "relative_rms": "joint", "fit_refining_lights": "lights", "refine_lights": "lights"}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
