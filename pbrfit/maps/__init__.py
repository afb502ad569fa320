"""Spatially varying materials: per-pixel parameter maps, fitted and written as textures.

* :mod:`~pbrfit.maps.solve`: every pixel's small least-squares problem, thousands in one program;
* :mod:`~pbrfit.maps.fit`: :func:`fit_maps` (the uniform fit, the pixels, the fill of what a
  pixel's images cannot tell) and :class:`Maps`;
* :mod:`~pbrfit.maps.files`: the maps as EXR/PNG textures, ``maps.json``, a glTF material;
* :mod:`~pbrfit.maps.objects`: synthetic objects that are not spheres (bumps, a cylinder),
  painted with varying materials: the maps' test objects.
"""

from ..lazy import lazy_exports

#: public name -> the module of this package that defines it
_EXPORTS = {"Maps": "fit", "fit_maps": "fit", "map_samples": "fit", "write_maps": "files", "render_pixels": "solve"}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
