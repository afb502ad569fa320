"""Reference renders of pbrfit's scenes by Mitsuba 3 (the test extra): an independent renderer
to measure pbrfit's model and fits against.

The scene is pbrfit's: the orthographic camera on +z or the pinhole camera (Mitsuba's
``perspective`` sensor, ``fov_axis: "smaller"``), the sphere, the point and directional lights
(a directional light's ``direction`` points towards the light in pbrfit and along its travel in
Mitsuba: it is negated). Each light is rendered alone and the images summed, because
Mitsuba's direct integrator picks one emitter at random per sample. A pixel is sampled near
its centre (``footprint="centre"``: a narrow Gaussian filter), as pbrfit renders it by default,
or averaged over its square (``"area"``: a box filter and stratified samples), as a camera's
pixel records it and as pbrfit's ``supersample`` renders and fits it; the two differ at the
silhouette and at highlights of a few pixels.
"""

from __future__ import annotations

import numpy as np

from .scene import Scene

__all__ = ["F82_LIGHTS", "grazing_scene", "mitsuba_render"]

#: Lights for the F82 curve (:func:`grazing_scene`'s ``thetas``): half vectors at 10, 22.5, 35
#: and 82 degrees, where Hoffman's curve meets a metal's (head-on and at its tint's angle), none
#: between 47 and 80 where it departs (:data:`pbrfit.fitting.diagnosis.F82_DEPARTS`). The
#: fourth, behind the sphere, lights a crescent at n.v 0.1-0.28: at least 64 pixels across.
F82_LIGHTS = (20, 45, 70, 164)


def grazing_scene(size: int = 64, thetas=(25, 70, 120, 150)) -> Scene:
    """Four directional lights at ``thetas`` degrees from the view axis (by default 25, 70, 120
    and 150: half vectors down to cos 75 degrees, where the Fresnel curves differ; lights near
    the camera see none of it), at azimuths 30, 160, 280 and 45 degrees."""
    lights = []
    for theta, phi, e in zip(thetas, (30, 160, 280, 45), (2.0, 2.5, 3.0, 3.0)):
        t, p = np.radians(theta), np.radians(phi)
        lights.append({"type": "directional", "irradiance": e,
                       "direction": [float(np.sin(t) * np.cos(p)), float(np.sin(t) * np.sin(p)), float(np.cos(t))]})
    return Scene.from_dict({"camera": {"width": size, "height": size, "extent": 1.05}, "lights": lights},
                           "grazing scene")


def mitsuba_render(bsdf, scene: Scene, *, spp: int = 256, variant: str = "scalar_rgb",
                   footprint: str = "centre") -> np.ndarray:
    """Mitsuba 3's image ``(height, width, 3)`` float32 of the scene's sphere made of ``bsdf``
    (a Mitsuba plugin dict, or a loaded BSDF), with its ``direct`` integrator; ``footprint``
    ``"centre"`` or ``"area"`` (``spp`` then rounded to a square, the sub-squares of the grid)."""
    import mitsuba as mi

    if footprint not in ("centre", "area"):
        raise ValueError(f"footprint must be 'centre' or 'area', got {footprint!r}")
    rfilter, sampler = {"type": "gaussian", "stddev": 0.1}, {"type": "independent", "sample_count": spp}
    if footprint == "area":
        rfilter, sampler = {"type": "box"}, {"type": "stratified", "sample_count": spp}

    mi.set_variant(variant)              # before the names that depend on it
    T = mi.ScalarTransform4f
    cam = scene.camera
    total = np.zeros((cam.height, cam.width, 3), np.float64)
    for light in scene.lights:
        if light.type == "point":
            emitter = {"type": "point", "position": list(light.position),
                       "intensity": {"type": "rgb", "value": list(light.power)}}
        else:
            emitter = {"type": "directional", "direction": [-x for x in light.direction],
                       "irradiance": {"type": "rgb", "value": list(light.power)}}
        if light.axis is not None and light.falloff > 0:
            raise ValueError("Mitsuba has no cos^falloff LED; render isotropic point lights")
        if cam.projection == "perspective" and cam.principal_px not in (None, (cam.width / 2, cam.height / 2)):
            raise ValueError("this reference renders pinholes whose principal point is the image centre")
        if cam.projection == "perspective":
            sensor = {"type": "perspective", "fov": cam.fov, "fov_axis": "smaller",
                      "to_world": T().look_at(origin=list(cam.position), target=list(cam.target), up=list(cam.up))}
        else:
            sensor = {"type": "orthographic",
                      "to_world": T().look_at(origin=[0, 0, 10], target=[0, 0, 0], up=[0, 1, 0])
                      @ T().scale([cam.extent, cam.extent, 1])}
        sensor.update(film={"type": "hdrfilm", "width": cam.width, "height": cam.height, "rfilter": rfilter,
                            "pixel_format": "rgb"}, sampler=sampler)
        d = {"type": "scene", "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0},
             "sensor": sensor,
             "sphere": {"type": "sphere", "center": list(scene.sphere.center), "radius": scene.sphere.radius,
                        "bsdf": bsdf},
             "light": emitter}
        total += np.array(mi.render(mi.load_dict(d)))
    return (total * 2.0 ** cam.exposure).astype(np.float32)
