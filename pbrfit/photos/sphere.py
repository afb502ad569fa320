"""Where the sphere is in a photograph: a circle fitted to a mask, and the scene it implies.

NumPy only. With the sphere in pixels (x right, y down from the image's top-left corner,
pixel centres at +0.5), world units are sphere radii from the image centre (x right, y up),
and the orthographic sphere model gives every pixel's normal.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from ..scene import Scene, is_finite, parse_scene, show_json

__all__ = ["fit_circle", "fit_cone", "lit_region", "pinhole_scene", "pixel_rays", "place_sphere", "sphere_scene",
           "sphere_world"]


#: What the convex hull of a digitised disc's pixel centres lacks of its radius, in pixels
#: (measured on discs of radius 20 to 150 px: 0.06 to 0.13).
HULL_OFFSET = 0.1


#: The least of a circle's rim, in degrees, that must be in the image for :func:`fit_circle` to
#: fit it where the image border cuts the sphere (ragged masks of radius 26 and 40 px, the worst
#: of six: within 0.2 px above 240 degrees, 0.5 px above 150, 0.6 px at 140, 1 to 4 px at 90 to 120).
MIN_ARC = 135.0
#: How near the image border, in pixels, a hull vertex of a cut sphere's rim is left out.
BORDER = 3.0

_CUT = ("the mask's sphere is cut by the image border and too little of its rim is left in the image to find "
        "its circle; frame more of the sphere, or give the sphere in pixels (a dataset JSON's \"sphere\": "
        "{\"center_px\", \"radius_px\"})")


def fit_circle(mask: np.ndarray) -> tuple[float, float, float]:
    """Centre ``(x, y)`` and radius of the disc in a boolean mask, in pixels (x right, y down,
    pixel centres at +0.5).

    First a least-squares circle (Kasa) through the boundary pixels, refitted three times
    without the boundary points more than 3 robust deviations off it (specks of dust, notches).
    Then, since a hand-drawn or thresholded mask loses pixels along its rim far more often than
    it gains them, the circle through the vertices of the convex hull of the mask's pixels
    near that circle (bites out of the rim do not move a hull), plus :data:`HULL_OFFSET`: a
    ragged rim that drops 40% of its outer 1.5 px biases the first circle by -0.6 px and this
    one by -0.1 px.

    Where the image border cuts the sphere, the mask's pixels on the border are not its rim and
    are left out, as are the hull's vertices within :data:`BORDER` px of the border (the ends
    of the arc, a hull's wherever they are); a mask with less than :data:`MIN_ARC` degrees of
    its rim in the image is refused, and so is one mostly outside its circle (inverted: the
    sphere black, the rest white)."""
    from scipy.spatial import ConvexHull, QhullError

    inner = mask.copy()
    inner[1:-1, 1:-1] &= mask[:-2, 1:-1] & mask[2:, 1:-1] & mask[1:-1, :-2] & mask[1:-1, 2:]
    # a mask pixel on the image border is left out (there the border cuts the sphere: its edge is not the sphere's)
    cut = bool(mask[[0, -1], :].any() or mask[:, [0, -1]].any())
    inner[[0, -1], :] = True
    inner[:, [0, -1]] = True
    ys, xs = np.nonzero(mask & ~inner)
    if len(xs) < 8:
        raise InputError(_CUT if cut else
                         "the mask's sphere is too small to fit a circle to (fewer than 8 edge pixels)")
    x, y = xs + 0.5, ys + 0.5
    cx, cy, r = _robust_circle(x, y)
    if cut and _arc_degrees(x, y, cx, cy) < MIN_ARC:
        raise InputError(_CUT)
    if cut:
        my, mx = np.nonzero(mask)
        inside = float(np.mean(np.hypot(mx + 0.5 - cx, my + 0.5 - cy) <= r + 1.5))
        if inside < 0.5:
            raise InputError(f"the mask is white around its circle, not in it ({100 * (1 - inside):.0f} % of its "
                             "pixels are outside it): is it inverted? draw the sphere white and the rest black")
    near = np.abs(np.hypot(x - cx, y - cy) - r) <= 1.5
    try:
        hull = ConvexHull(np.stack([x[near], y[near]], 1))
    except (QhullError, ValueError):
        return float(cx), float(cy), float(r + 0.5)
    v = hull.points[hull.vertices]
    if cut:     # the arc's ends are the hull's wherever they are, inside the circle on a ragged rim
        h, w = mask.shape
        v = v[(v[:, 0] > BORDER) & (v[:, 0] < w - BORDER) & (v[:, 1] > BORDER) & (v[:, 1] < h - BORDER)]
    if len(v) < 8:
        return float(cx), float(cy), float(r + 0.5)
    hx, hy, hr = _kasa(v[:, 0], v[:, 1])
    return float(hx), float(hy), float(hr + HULL_OFFSET)


def pixel_rays(x, y, focal_px: float, principal_px) -> np.ndarray:
    """Unit rays ``(N, 3)`` from a pinhole at the origin (looking along -z, y up) through the
    image positions ``x``, ``y`` (pixels, x right, y down; a pixel's centre is ``i + 0.5``)."""
    rays = np.stack([(np.asarray(x) - principal_px[0]) / focal_px, -(np.asarray(y) - principal_px[1]) / focal_px,
                     -np.ones(len(x))], 1)
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def fit_cone(mask: np.ndarray, focal_px: float, principal_px) -> tuple[np.ndarray, float]:
    """The sphere a pinhole camera (``focal_px``, principal point ``principal_px``, pixels x
    right, y down) sees as the disc-like region of ``mask``: the unit direction of its centre
    (camera coordinates: x right, y up, z towards the camera, so ``z < 0``) and ``R / D``, its
    radius over its distance.

    A sphere's silhouette is where the camera's rays graze it: a circular cone of half-angle
    ``asin(R / D)`` about the centre's direction ``c``, so every rim ray ``r`` has ``r . c``
    equal. ``c`` is the least-squares answer, the eigenvector of the rim rays' covariance with
    the smallest eigenvalue (an ellipse in the image, whatever its shape). The rim points are
    the convex hull's vertices of the mask's pixels (bites out of the rim do not move a hull),
    pushed out by :data:`HULL_OFFSET` from the region's centroid, as :func:`fit_circle` does. A
    mask that touches the image border is refused (its rim is the border's, not the sphere's)."""
    from scipy.spatial import ConvexHull, QhullError

    ys, xs = np.nonzero(mask)
    if len(xs) < 20:
        raise InputError("the mask's sphere is too small to find (fewer than 20 pixels)")
    if mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any():
        raise InputError("the mask's sphere touches the image border, so its silhouette is cut and the sphere "
                         "cannot be found from it under perspective; frame the whole sphere, or give it in world units")
    points = np.stack([xs + 0.5, ys + 0.5], 1)
    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError):
        raise InputError("the mask's sphere is too thin to find; check the mask") from None
    v = points[hull.vertices]
    mid = points.mean(0)
    out = v - mid
    v = v + HULL_OFFSET * out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)
    rays = pixel_rays(v[:, 0], v[:, 1], focal_px, principal_px)
    _, vectors = np.linalg.eigh(np.cov(rays.T))
    c = vectors[:, 0] * np.sign(vectors[:, 0] @ rays.mean(0))
    cos_half = float(np.clip(np.mean(rays @ c), -1.0, 1.0))
    return c, math.sqrt(max(1.0 - cos_half * cos_half, 1e-12))


def pinhole_scene(width: int, height: int, mask, focal_px: float, principal_px, radius: float = 1.0,
                  exposure: float = 0.0) -> Scene:
    """The scene of a photograph by a calibrated pinhole (camera at the origin looking along -z,
    up +y: camera coordinates are world coordinates), its sphere of ``radius`` found from the
    mask by :func:`fit_cone`."""
    c, ratio = fit_cone(mask, focal_px, principal_px)
    fov = math.degrees(2.0 * math.atan(min(width, height) / 2.0 / focal_px))
    return parse_scene({"camera": {"projection": "perspective", "fov": fov, "position": [0, 0, 0],
                                   "target": [0, 0, -1], "up": [0, 1, 0], "width": width, "height": height,
                                   "principal_px": [float(principal_px[0]), float(principal_px[1])],
                                   "exposure": exposure},
                        "sphere": {"center": (c * radius / ratio).tolist(), "radius": radius},
                        "lights": [{"type": "directional", "direction": [0, 0, 1], "irradiance": 1}]},
                       "dataset sphere")


def _kasa(x, y):
    a = np.stack([2 * x, 2 * y, np.ones(len(x))], 1)
    (cx, cy, c), *_ = np.linalg.lstsq(a, x ** 2 + y ** 2, rcond=None)
    return cx, cy, math.sqrt(max(c + cx * cx + cy * cy, 1e-12))


def _arc_degrees(x, y, cx, cy) -> float:
    """How much of the circle about ``(cx, cy)`` the points ``x``, ``y`` cover, in degrees: 360
    less the widest gap between their angles."""
    a = np.sort(np.arctan2(y - cy, x - cx))
    gaps = np.diff(np.concatenate([a, a[:1] + 2 * np.pi]))
    return float(np.degrees(2 * np.pi - gaps.max()))


def _robust_circle(x, y):
    keep = np.ones(len(x), bool)
    for _ in range(4):
        cx, cy, r = _kasa(x[keep], y[keep])
        dev = np.abs(np.hypot(x - cx, y - cy) - r)
        mad = 1.4826 * np.median(dev[keep])
        keep = dev <= max(3 * mad, 1.0)
    return cx, cy, r


def sphere_world(width: int, height: int, center_px, radius_px):
    """``(extent, (x, y))``: the camera's extent and the sphere's centre in world units (sphere
    radii, the origin at the image centre, y up) of a sphere seen at ``center_px`` (x right, y
    down) with ``radius_px``; plain arithmetic, so traced values pass (the refinement's)."""
    cx, cy = center_px
    return min(width, height) / (2.0 * radius_px), ((cx - width / 2) / radius_px, (height / 2 - cy) / radius_px)


def sphere_scene(width: int, height: int, center_px, radius_px: float) -> Scene:
    """The scene of a sphere seen at ``center_px`` with ``radius_px`` in a ``width x height``
    photograph: world units are sphere radii, the origin at the image centre (:func:`sphere_world`)."""
    if radius_px <= 0:
        raise InputError(f"sphere radius_px must be > 0, got {radius_px:g}")
    extent, (x, y) = sphere_world(width, height, center_px, radius_px)
    return Scene.from_dict({
        "camera": {"width": width, "height": height, "extent": extent},
        "sphere": {"center": [x, y, 0.0], "radius": 1.0},
        "lights": [{"type": "directional", "direction": [0, 0, 1], "irradiance": 1.0}],
    }, "dataset sphere")


def lit_region(views) -> np.ndarray:
    """Where the brightest of the images is above 5% of its maximum: the sphere, roughly."""
    brightest = np.max([v.image.pixels.mean(-1) for v in views], axis=0)
    return brightest > 0.05 * float(brightest.max())


def place_sphere(views, mask, sphere_spec, camera_spec, where) -> Scene:
    """The scene (camera and sphere) of a dataset: from ``sphere_spec`` in pixels or in world
    units (with ``camera_spec``), else from the mask's circle, else from the lit region."""
    h, w = views[0].image.shape
    if sphere_spec is not None and not isinstance(sphere_spec, dict):
        raise InputError(f"{where}: sphere must be an object with center_px and radius_px (or center and radius)")
    if sphere_spec and "center_px" in sphere_spec:
        if camera_spec:
            raise InputError(f"{where}: with the sphere in pixels the camera follows from it; drop \"camera\"")
        unknown = sorted(set(sphere_spec) - {"center_px", "radius_px"})
        if unknown:
            raise InputError(f"{where}: sphere has unknown field {unknown[0]!r} beside center_px; "
                             "allowed: center_px, radius_px")
        center, r = sphere_spec["center_px"], sphere_spec.get("radius_px")
        if not (isinstance(center, list) and len(center) == 2 and all(_is_number(v) for v in center)):
            raise InputError(f"{where}: sphere.center_px must be [x, y], two finite numbers of pixels, "
                             f"got {show_json(center)}")
        if "radius_px" not in sphere_spec:
            raise InputError(f"{where}: missing field sphere.radius_px; add the sphere's radius in pixels")
        if not _is_number(r):
            raise InputError(f"{where}: sphere.radius_px must be a finite number of pixels, got {show_json(r)}")
        if r <= 0:
            raise InputError(f"{where}: sphere.radius_px must be > 0, got {r:g}")
        return sphere_scene(w, h, (float(center[0]), float(center[1])), float(r))
    if camera_spec is not None and (not isinstance(camera_spec, dict) or {"width", "height"} & set(camera_spec)):
        raise InputError(f"{where}: camera may not hold width or height (its size is the images' size)")
    if isinstance(camera_spec, dict) and "focal_px" in camera_spec:
        return _calibrated(views, mask, sphere_spec, camera_spec, where)
    if not sphere_spec and isinstance(camera_spec, dict) and camera_spec.get("projection") == "perspective":
        raise InputError(f"{where}: a perspective camera needs the sphere in world units (\"sphere\": {{\"center\", "
                         "\"radius\"}}); pbrfit does not yet find it from the mask under perspective")
    if sphere_spec:   # world units, as in a scene file
        scene = parse_scene({"camera": {"width": w, "height": h, **(camera_spec or {})},
                              "sphere": sphere_spec,
                              "lights": [{"type": "directional", "direction": [0, 0, 1], "irradiance": 1}]},
                             where)
        return scene
    region = mask if mask is not None else lit_region(views)
    cx, cy, r = fit_circle(region)
    return sphere_scene(w, h, (cx, cy), r)


def _calibrated(views, mask, sphere_spec, camera_spec, where) -> Scene:
    """The scene of a dataset whose camera gives its intrinsics (``focal_px``, optionally
    ``principal_px``, the image centre by default): the sphere from the mask's silhouette."""
    h, w = views[0].image.shape
    unknown = sorted(set(camera_spec) - {"focal_px", "principal_px", "exposure"})
    if unknown:
        raise InputError(f"{where}: camera has unknown field {unknown[0]!r} beside focal_px; allowed: focal_px, "
                         "principal_px, exposure")
    f, principal = camera_spec["focal_px"], camera_spec.get("principal_px", [w / 2, h / 2])
    if not _is_number(f) or f <= 0:
        raise InputError(f"{where}: camera.focal_px must be a positive number of pixels, got {show_json(f)}")
    if not (isinstance(principal, list) and len(principal) == 2 and all(_is_number(v) for v in principal)):
        raise InputError(f"{where}: camera.principal_px must be [x, y], two finite numbers of pixels, got "
                         f"{show_json(principal)}")
    if sphere_spec and set(sphere_spec) - {"radius"}:
        raise InputError(f"{where}: with the camera's intrinsics the sphere is found from the mask; give only "
                         "sphere.radius (world units, for point lights)")
    radius = (sphere_spec or {}).get("radius", 1.0)
    if not _is_number(radius) or radius <= 0:
        raise InputError(f"{where}: sphere.radius must be a positive number, got {show_json(radius)}")
    if mask is None:
        raise InputError(f"{where}: with the camera's intrinsics the sphere is found from the mask; add \"mask\"")
    exposure = camera_spec.get("exposure", 0.0)
    return pinhole_scene(w, h, mask, float(f), principal, float(radius), float(exposure) if _is_number(exposure)
                         else exposure)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and is_finite(value)
