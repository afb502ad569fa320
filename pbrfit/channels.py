"""Which channels of an image file are its colour, and what its colour-space attribute says.

OpenImageIO names every channel of a file: a file that names none gets its defaults (Y; R, G;
R, G, B; R, G, B, A; then channel4, ...), read by position as ever (one or two channels: grey,
and alpha; three or more: the first three). An EXR may name its channels otherwise, and hold
several layers, ``<layer>.R``: Blender's ``ViewLayer.Combined.R`` beside ``ViewLayer.Depth.Z``,
Nuke's ``diffuse.red``. Its colour is then found by name (R/red, G/green, B/blue, Y, any case):

* the plain R, G, B (no layer), else the one layer that holds all three;
* else a grey Y (the plain one, else the one layer's; not the Y of an X, Y, Z vector);
* ``layer=NAME`` (``--layer NAME``) picks that layer's;
* several layers with R, G, B and no plain ones, or no colour channel at all (depth ``Z``,
  normals ``N.X``), are refused, naming the channels and how to choose.
"""

from __future__ import annotations

from .errors import InputError

__all__ = ["colour_channels", "foreign_primaries"]

_ROLES = {"r": "R", "red": "R", "g": "G", "green": "G", "b": "B", "blue": "B", "y": "Y", "x": "X"}
#: How many channel names a message lists before it says how many there are.
_LISTED = 12


def _default_names(n: int) -> tuple[str, ...]:
    """OpenImageIO's names for the ``n`` channels of a file that names none."""
    return ("Y",) if n == 1 else ("R", "G", "B", "A")[:n] + tuple(f"channel{i}" for i in range(4, n))


def _listing(names) -> str:
    shown = ", ".join(names[:_LISTED])
    return shown if len(names) <= _LISTED else f"{shown}, ... ({len(names)} in all)"


def _layer_name(prefix: str) -> str:
    return prefix or "(plain R, G, B)"


def colour_channels(names, path: str, layer: str | None = None) -> list[int]:
    """The indices of an image's colour channels among its channel ``names`` (OpenImageIO's
    ``spec.channelnames``): R, G, B (three), or grey (one), as the module docstring says;
    ``layer`` picks a layer by name. Refuses, naming the channels, where the names leave it
    open or name no colour."""
    names = tuple(names)
    if layer is None and names == _default_names(len(names)):
        return [0] if len(names) < 3 else [0, 1, 2]
    # one channel, or one and an alpha, is grey whatever its name (R, V, L: as files of one channel were read)
    solid = [i for i, name in enumerate(names) if name.rpartition(".")[2].upper() != "A"]
    if layer is None and len(names) <= 2 and len(solid) == 1:
        return solid
    layers: dict[str, dict[str, int]] = {}
    for i, name in enumerate(names):
        prefix, _, suffix = name.rpartition(".")
        role = _ROLES.get(suffix.lower())
        if role is not None:
            layers.setdefault(prefix, {}).setdefault(role, i)
    rgb = [p for p, roles in layers.items() if {"R", "G", "B"} <= roles.keys()]
    grey = [p for p, roles in layers.items() if "Y" in roles and "X" not in roles and p not in rgb]
    channels = f"its channels: {_listing(names)}"
    if layer is not None:
        if layer in rgb:
            return [layers[layer][c] for c in "RGB"]
        if layer in grey:
            return [layers[layer]["Y"]]
        found = ", ".join(_layer_name(p) for p in rgb + grey) or "none"
        raise InputError(f"{path} has no layer {layer} with R, G, B or Y channels (its colour layers: {found}; "
                         f"{channels}); pass --layer with one of its colour layers (layer= in Python)")
    for candidates in (rgb, grey):
        if "" in candidates or len(candidates) == 1:
            prefix = "" if "" in candidates else candidates[0]
            return [layers[prefix][c] for c in "RGB"] if candidates is rgb else [layers[prefix]["Y"]]
        if candidates:
            raise InputError(f"{path} holds {len(candidates)} colour layers ({', '.join(candidates)}) and no plain "
                             f"R, G, B, so which to fit is unclear ({channels}); choose one with --layer NAME "
                             f"(read_image(path, layer=NAME) in Python), e.g. --layer {candidates[0]}")
    raise InputError(f"{path} has no colour channels by name (R, G, B or Y; {channels}); export the image's "
                     "colour as R, G, B channels")


#: Words of a colour-space name that mean primaries other than Rec.709's (sRGB's).
_OTHER_PRIMARIES = ("ap0", "ap1", "aces", "p3", "2020", "2100", "xyz", "adobe", "prophoto", "awg", "gamut", "dci")
#: Names that say nothing about primaries, or say Rec.709's without the words 709 or sRGB.
_NO_PRIMARIES = {"", "linear", "scene_linear", "scene-linear", "raw", "data", "non-color", "default"}


def foreign_primaries(colour_space: str) -> bool:
    """Whether an image's colour-space name (OpenImageIO's ``oiio:ColorSpace``, e.g.
    ``lin_ap1_scene`` for ACEScg) names primaries other than Rec.709's, or a space pbrfit
    does not know: a linear sRGB, Rec.709 or unnamed space is not foreign."""
    low = colour_space.strip().lower()
    if any(word in low for word in _OTHER_PRIMARIES):
        return True
    return not (low in _NO_PRIMARIES or "709" in low or "srgb" in low)
