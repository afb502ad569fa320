"""pbrfit: recover physically based material parameters from images of a sphere.

The pipeline, one module each: :mod:`~pbrfit.scene` (camera, sphere, lights) ->
:mod:`~pbrfit.brdf` (the lecture's BRDF terms) -> :mod:`~pbrfit.render` (the point-light
rendering equation) -> :mod:`~pbrfit.fit` (least squares with optimistix) ->
:mod:`~pbrfit.imageio` (EXR/HDR/PNG/TIFF through OpenImageIO) and :mod:`~pbrfit.cli`.
"""

from importlib.metadata import PackageNotFoundError, version

from .brdf import GEOMETRIES as GEOMETRIES
from .errors import InputError as InputError
from .fit import FitResult as FitResult
from .fit import fit as fit
from .imageio import Image as Image
from .imageio import read_image as read_image
from .imageio import write_image as write_image
from .ior import f0_from_ior as f0_from_ior
from .material import F0_TABLE as F0_TABLE
from .material import MODELS as MODELS
from .material import Material as Material
from .render import render as render
from .scene import Camera as Camera
from .scene import Light as Light
from .scene import Scene as Scene
from .scene import Sphere as Sphere
from .scene import default_scene as default_scene
from .scene import load_scene as load_scene
from .table import f0_table as f0_table
from .table import fits_table as fits_table

try:
    __version__ = version("pbrfit")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"
