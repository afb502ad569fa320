"""Image files through OpenImageIO, decoded to linear radiance.

* Float formats (EXR, HDR, float TIFF) hold linear radiance and are read and written as is
  (EXR as 32-bit float, never half).
* Integer formats (PNG, TIFF, TGA, JPEG, ... at 8 or 16 bits) are sRGB-encoded unless told
  ``encoding="linear"``; they are decoded and encoded with the sRGB transfer functions
  (IEC 61966-2-1) of :mod:`pbrfit.conventions`. A channel at the maximum code value is
  *clipped*: its true radiance is unknown, so :func:`pbrfit.fit` leaves that channel out (the
  pixel's other channels are fitted); a pixel with any channel clipped counts as a clipped
  pixel. JPEG also rings around a clipped highlight: there, codes within :data:`JPEG_MARGIN`
  of the maximum and :data:`JPEG_RING` pixels around them are clipped too, all three channels,
  with an :class:`~pbrfit.errors.InputWarning` that lossy compression biases the fit.
* One channel (grey) is broadcast to RGB; two channels are grey + alpha and four are RGBA. Alpha
  is ignored: it is neither a mask nor a clipping flag (an opaque alpha at the maximum code
  value marks nothing clipped); pass a mask image to leave pixels out. Channels a file names
  (an EXR's) are found by name, not position: the plain R, G, B, else the one layer that holds
  them (Blender's ``ViewLayer.Combined.R``), else a grey Y, or the ``layer`` asked for; a file
  where that leaves the colour open is refused (:mod:`pbrfit.channels`). :func:`read_data`
  takes a normal or depth map's channels by position.
* An image is its display window: an EXR whose data window is smaller (a render cropped to a
  region) is 0 outside it, and a fit of it leaves those pixels out (``Image.covered``); one
  that is shifted or larger (overscan) is placed by its coordinates.
* A colour-space attribute (``oiio:ColorSpace``) of other primaries than Rec.709's (ACEScg's
  ``lin_ap1_scene``, ...) is not converted: an :class:`~pbrfit.errors.InputWarning` says the
  fit's colours are in that space.
* A file whose content is another format than its extension says (PNG bytes named ``.exr``),
  or no image at all (text, a Git LFS pointer), is refused with a message that says which.
* A PNG records its encoding: pbrfit writes a cICP chunk (and gAMA 1.0 when linear, the sRGB
  chunk when sRGB), and a PNG that records one (cICP, or gAMA 1.0) is read in it unless told
  otherwise; an ``encoding`` that contradicts it wins, with an
  :class:`~pbrfit.errors.InputWarning`. An sRGB chunk alone records nothing (see
  ``_recorded_encoding``); a TIFF cannot record linear.
* Arrays are ``(height, width, 3)`` float32, row 0 at the top of the image.

Every write goes to a temporary file beside the target, renamed into place when complete, so
a failed or interrupted write never leaves a half-written file.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import warnings

import numpy as np
import OpenImageIO as oiio

from .channels import colour_channels, foreign_primaries
from .choices import ENCODING_NAMES, ENCODINGS, check
from .errors import InputError, InputWarning
from .files import atomic_output, missing

__all__ = ["ENCODINGS", "Image", "read_codes", "read_data", "read_image", "read_mask", "write_image"]

_FLOAT_EXTS = {".exr", ".hdr"}
_WRITE_EXTS = {".exr", ".hdr", ".png", ".tif", ".tiff"}

#: File signatures of the formats pbrfit reads, and the extensions each goes by. TGA has no
#: signature, so its files are left to OpenImageIO.
_SIGNATURES = (
    ("PNG", (b"\x89PNG\r\n\x1a\n",), (".png",)),
    ("EXR", (b"\x76\x2f\x31\x01",), (".exr",)),
    ("TIFF", (b"II*\x00", b"MM\x00*"), (".tif", ".tiff")),
    ("HDR", (b"#?RADIANCE", b"#?RGBE"), (".hdr",)),
    ("JPEG", (b"\xff\xd8\xff",), (".jpg", ".jpeg")),
    ("BMP", (b"BM",), (".bmp",)),
    ("PNM", (b"P1", b"P2", b"P3", b"P4", b"P5", b"P6"), (".ppm", ".pnm", ".pgm", ".pbm")),
)


def _check_signature(path: str) -> None:
    """Refuse a file whose first bytes contradict its extension, naming what it holds."""
    ext = os.path.splitext(path)[1].lower()
    expected = next((name for name, _, exts in _SIGNATURES if ext in exts), None)
    if expected is None:   # .tga, or an extension pbrfit does not know: OpenImageIO decides
        return
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError as e:
        raise InputError(f"cannot read image {path} ({e.strerror}); check its permissions") from None
    actual = next((name for name, magics, _ in _SIGNATURES if head.startswith(magics)), None)
    if actual == expected:
        return
    if actual is not None:
        exts = next(exts for name, _, exts in _SIGNATURES if name == actual)
        raise InputError(f"image file {path} holds {actual} data but is named {ext}; rename it to {exts[0]}")
    if head.startswith(b"version https://git-lfs"):
        raise InputError(f"image file {path} is a Git LFS pointer, not the image; fetch it with git lfs pull")
    article = "an" if expected[0] in "AEFHILMNORSX" else "a"        # an EXR, an HDR; a PNG
    raise InputError(f"image file {path} is not {article} {expected} file (it does not start with the {expected} "
                     f"signature); export the image again as {expected}")


@dataclasses.dataclass(frozen=True)
class Image:
    """A decoded image: ``pixels`` (linear, ``(H, W, 3)`` float32), ``clipped`` (``(H, W)``
    bool, True where any channel of an integer image hit its maximum code value), the ``bits``
    per channel of the file (32 for float), its ``encoding`` and ``path``, and
    ``clipped_channels`` (``(H, W, 3)`` bool: which channels hit it, those a fit leaves out;
    a JPEG's ring marks all three; None given: every channel of a ``clipped`` pixel), and
    ``covered`` (``(H, W)`` bool: the pixels the file holds, its data window within its display
    window; None: all of them). ``clipped`` is always ``clipped_channels.any(-1)``; a fit of
    one image leaves out the pixels not ``covered`` (their ``pixels`` are 0)."""

    pixels: np.ndarray
    clipped: np.ndarray
    bits: int
    encoding: str
    path: str
    clipped_channels: np.ndarray | None = None
    covered: np.ndarray | None = None

    def __post_init__(self):
        channels = self.clipped_channels
        if channels is None:
            channels = np.broadcast_to(np.asarray(self.clipped, bool)[..., None], self.pixels.shape)
        else:
            channels = np.asarray(channels, bool)
            object.__setattr__(self, "clipped", channels.any(-1))
        object.__setattr__(self, "clipped_channels", channels)

    @property
    def shape(self) -> tuple[int, int]:
        return self.pixels.shape[:2]

    @property
    def usable(self) -> np.ndarray:
        """``(H, W)`` bool: the pixels a fit may use, those ``covered`` with no channel clipped."""
        return ~self.clipped if self.covered is None else self.covered & ~self.clipped


def _check_encoding(encoding):
    if encoding is not None:
        check("encoding", encoding)


@contextlib.contextmanager
def _quiet_stderr():
    """Silence what C libraries (libpng, libtiff) print to the process's stderr while a file is
    decoded: OpenImageIO reports the same problem through ``geterror``, which we raise."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (e.g. captured): nothing to hide
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def _first_line(geterror, default: str) -> str:
    """The first line of an OpenImageIO error, which quotes the file's own bytes and so may not
    be valid UTF-8 (a damaged header): then a plain description."""
    try:
        text = geterror()
    except UnicodeDecodeError:
        return "its header is damaged"
    return (text.strip().splitlines() or [default])[0]


#: The cICP chunk's transfer characteristics (ITU-T H.273) of pbrfit's two encodings; its
#: colour primaries are BT.709's (1), as sRGB's, matrix 0 (RGB), full range (1).
_CICP_TRANSFER = {"linear": 8, "srgb": 13}
#: The names OpenImageIO gives the colour space of a PNG whose gAMA chunk says gamma 1.0
#: (3.x: lin_rec709_scene; 2.x: linear). It names a PNG with no colour chunk at all sRGB, as
#: one with the sRGB chunk, so only a linear name (or cICP) tells a record apart.
_LINEAR_NAMES = {"lin_rec709_scene", "lin_rec709", "linear", "scene_linear"}


def _recorded_encoding(spec, format_name: str) -> tuple[str, str] | None:
    """The encoding an integer image file records, and where: ``("linear", "its gAMA chunk
    says gamma 1.0")``, ``("srgb", "its cICP chunk")``, ... or None when it records none.

    Only a PNG records one: its cICP chunk (transfer characteristics 8, linear, or 13, sRGB),
    else its gAMA chunk at gamma 1.0 (linear). Its sRGB chunk (and gAMA at 1/2.2) is no record:
    OpenImageIO adds both to every PNG it is not told the encoding of (linear ones included, as
    pbrfit's own were before it wrote cICP), so they say nothing an sRGB default does not.
    ``spec`` is the file's OpenImageIO ``ImageSpec``, ``format_name`` its ``format_name()``."""
    if format_name != "png":
        return None
    cicp = spec.getattribute("CICP")
    if cicp is not None and len(cicp) == 4:
        return next(((enc, "its cICP chunk") for enc, t in _CICP_TRANSFER.items() if cicp[1] == t), None)
    if spec.get_string_attribute("oiio:ColorSpace").lower() in _LINEAR_NAMES:
        return "linear", "its gAMA chunk says gamma 1.0"
    return None


def _choose_encoding(path: str, encoding, default, recorded) -> str:
    """An integer file's encoding: the one asked for (with a warning if the file records another),
    else the file's, else ``default``, else sRGB."""
    if encoding is None:
        return recorded[0] if recorded else (default or "srgb")
    if recorded and recorded[0] != encoding:
        warnings.warn(f"{path} records that it is {ENCODING_NAMES[recorded[0]]} ({recorded[1]}) but is read as "
                      f"{ENCODING_NAMES[encoding]}, as asked; to read it as the file says, drop --encoding {encoding} "
                      f"(encoding=\"{encoding}\" in Python, \"encoding\" in a dataset JSON)", InputWarning,
                      stacklevel=4)
    return encoding


def read_image(path: str | os.PathLike, *, encoding: str | None = None,
               default: str | None = None, layer: str | None = None) -> Image:
    """Read an image file as linear radiance.

    ``encoding`` applies to integer formats (PNG, TIFF, JPEG): ``"srgb"`` or ``"linear"``.
    None (the default) reads a file in the encoding it records (a PNG's cICP chunk, or gAMA
    at gamma 1.0, as :func:`write_image` writes them), and one that records none in
    ``default`` (None: sRGB; a layout's convention, such as DiLiGenT's linear, passes its own).
    An ``encoding`` given always wins; where the file records the other one, an
    :class:`~pbrfit.errors.InputWarning` says so (a PNG's sRGB chunk alone records nothing:
    OpenImageIO writes it into every PNG it is not told the encoding of, linear ones too). Float
    formats (EXR, HDR, float TIFF) are always linear: ``"srgb"`` for one is refused (its values
    were never encoded).

    The colour channels are found by name (:func:`pbrfit.channels.colour_channels`): the plain
    R, G, B, else the one layer of a multi-layer EXR that holds them (``ViewLayer.Combined.R``),
    else a grey Y; ``layer`` picks one (``"diffuse"`` for ``diffuse.R``, ...). The image is its
    display window; pixels outside the file's data window are 0, and not ``covered`` (a fit
    leaves them out). A file that records a colour
    space of other primaries than Rec.709's (ACEScg, ...) is read unconverted, with an
    :class:`~pbrfit.errors.InputWarning`.
    """
    image, colour_space, _ = _read(path, encoding, default, lambda names, p: colour_channels(names, p, layer))
    if foreign_primaries(colour_space):
        warnings.warn(f"{image.path} records the colour space {colour_space}, whose primaries are not Rec.709's "
                      "(sRGB's): pbrfit does not convert colours, so the fit's colours (albedo, F0) and the "
                      "scene's light colours are taken in that space's primaries; convert the image to linear "
                      "Rec.709 first to fit Rec.709 colours", InputWarning, stacklevel=2)
    return image


def read_data(path: str | os.PathLike, *, encoding: str | None = None, default: str | None = None) -> Image:
    """An image file whose channels are data, not colour (a normal map, a depth map, a mask), as
    :func:`read_image` reads it but with its channels taken by position, whatever their names:
    one or two (grey and alpha) broadcast to three, else the first three."""
    return _read(path, encoding, default, _by_position)[0]


def read_codes(path: str | os.PathLike) -> tuple[Image, str | None]:
    """A data file as :func:`read_data` reads it, an integer file's codes taken as they are
    (``code / max``: a normal-map texture's ``n * 0.5 + 0.5``), whatever encoding it records and
    without a warning, and the encoding it records (``"srgb"``, ``"linear"``; None: none, or a
    float file), for the caller to judge."""
    image, _, recorded = _read(path, None, None, _by_position, codes=True)
    return image, recorded


def _by_position(names, path):
    return [0] if len(names) < 3 else [0, 1, 2]


def _read(path, encoding, default, pick, codes: bool = False) -> tuple[Image, str, str | None]:
    """The :class:`Image` of a file, its channels chosen by ``pick(names, path)`` (their indices:
    three, or one broadcast), its colour-space attribute (``""`` if none) and the encoding it
    records (None if none); with ``codes``, an integer file is read as linear codes, silently."""
    _check_encoding(encoding)
    _check_encoding(default)
    path = os.fspath(path)
    if not os.path.exists(path):
        raise missing(path, "image file")
    if os.path.isdir(path):
        raise InputError(f"image file {path} is a folder; pass an image file (or the folder as a dataset)")
    if os.path.getsize(path) == 0:
        raise InputError(f"image file {path} is empty (0 bytes); export the image again")
    _check_signature(path)
    with _quiet_stderr():
        inp = oiio.ImageInput.open(path)
        if inp is None:
            msg = _first_line(oiio.geterror, "unknown format")
            raise InputError(f"cannot read image {path} ({msg}); pass a complete EXR, HDR, PNG or TIFF file")
        try:
            spec = inp.spec()
            jpeg = inp.format_name() == "jpeg"
            is_float = spec.format.basetype in (oiio.FLOAT, oiio.HALF, oiio.DOUBLE)
            native = oiio.FLOAT if is_float else (oiio.UINT16 if spec.format.size() >= 2 else oiio.UINT8)
            recorded = None if is_float else _recorded_encoding(spec, inp.format_name())
            chosen = pick(spec.channelnames, path)
            data = inp.read_image(0, 0, 0, spec.nchannels, native)
            err = _first_line(inp.geterror, "")
        finally:
            inp.close()
    if data is None or err:
        raise InputError(f"cannot read image {path} ({err or 'no pixel data'}); "
                         "the file may be truncated or corrupt")
    data = np.asarray(data)
    if data.ndim == 2:
        data = data[..., None]
    data, covered = _display_window(data[..., chosen if len(chosen) == 3 else chosen * 3], spec)
    colour_space = spec.get_string_attribute("oiio:ColorSpace")
    if is_float:
        if encoding == "srgb":
            raise InputError(f"{path} holds float linear radiance, which is never sRGB-encoded; drop "
                             "--encoding srgb (encoding='srgb' from Python: it applies to PNG and TIFF images)")
        pixels = data.astype(np.float32)
        return Image(pixels, np.zeros(pixels.shape[:2], bool), 32, "linear", path, None, covered), colour_space, None
    maxcode = np.iinfo(data.dtype).max
    channels = data == maxcode
    if jpeg:
        channels = np.broadcast_to(_jpeg_clipped(data, maxcode)[..., None], data.shape)
        warnings.warn(f"{path} is a JPEG: lossy compression biases highlights and colours; pixels within "
                      f"{JPEG_MARGIN} codes of white and {JPEG_RING} pixels around them are left out as clipped; "
                      "use PNG, TIFF or EXR for measurement", InputWarning, stacklevel=3)
    values = data.astype(np.float64) / maxcode
    enc = "linear" if codes else _choose_encoding(path, encoding, default, recorded)
    if enc == "srgb":
        from .conventions import srgb_to_linear
        values = srgb_to_linear(values)
    image = Image(np.asarray(values, np.float32), channels.any(-1), 8 * data.dtype.itemsize, enc, path, channels,
                  covered)
    return image, colour_space, recorded and recorded[0]


def _display_window(data: np.ndarray, spec) -> tuple[np.ndarray, np.ndarray | None]:
    """The pixels ``data`` of a file's data window placed in its display window (``full_x``,
    ``full_y``, ``full_width``, ``full_height``; an EXR's may differ: a render cropped to a
    region, an overscan), 0 where the data window holds none, and which pixels it holds (None:
    all)."""
    x, y, w, h = spec.x, spec.y, spec.width, spec.height
    fx, fy, fw, fh = spec.full_x, spec.full_y, spec.full_width, spec.full_height
    if (x, y, w, h) == (fx, fy, fw, fh) or fw <= 0 or fh <= 0:
        return data, None
    full = np.zeros((fh, fw, data.shape[-1]), data.dtype)
    covered = np.zeros((fh, fw), bool)
    x0, x1, y0, y1 = max(x, fx), min(x + w, fx + fw), max(y, fy), min(y + h, fy + fh)
    if x0 < x1 and y0 < y1:
        full[y0 - fy:y1 - fy, x0 - fx:x1 - fx] = data[y0 - y:y1 - y, x0 - x:x1 - x]
        covered[y0 - fy:y1 - fy, x0 - fx:x1 - fx] = True
    return full, (None if covered.all() else covered)


#: JPEG's ringing around a clipped highlight: codes this close to the maximum count as clipped,
#: and so do pixels this many pixels from them (measured on gold at quality 95: F0 off by 0.31
#: with only the maximum code clipped, 0.004 with both; see tests/test_reliability.py).
JPEG_MARGIN, JPEG_RING = 6, 2


def _jpeg_clipped(data: np.ndarray, maxcode: int) -> np.ndarray:
    from scipy import ndimage

    near = (data >= maxcode - JPEG_MARGIN * (maxcode // 255)).any(-1)
    return ndimage.binary_dilation(near, iterations=JPEG_RING) if near.any() else near


def read_mask(path: str | os.PathLike, shape=None) -> np.ndarray:
    """A boolean mask from an image file: True where the pixel is more than half white.
    Checks that it has the ``(height, width)`` ``shape`` (when given) and any True pixel."""
    path = os.fspath(path)
    mask = read_data(path, default="linear").pixels.mean(-1) > 0.5
    if shape is not None and mask.shape != tuple(shape):
        raise InputError(f"mask {path} is {mask.shape[1]}x{mask.shape[0]} but the images are "
                         f"{shape[1]}x{shape[0]}; use a mask of the images' size")
    if not mask.any():
        raise InputError(f"mask {path} has no pixels (nothing is white); draw the sphere in white")
    return mask


def write_image(path: str | os.PathLike, pixels, *, encoding: str | None = None,
                bits: int | None = None, force: bool = False) -> int:
    """Write linear radiance ``(H, W, 3)`` (or ``(H, W)``) to ``path``; returns how many
    pixels the file clipped (brighter than 1.0 in a channel: 0 in a float file).

    The format follows the extension: ``.exr``/``.hdr`` store float linear radiance;
    ``.png``/``.tif`` store 16-bit (or ``bits=8``) integers, sRGB-encoded unless
    ``encoding="linear"``, clipped to [0, 1]; ``.tif`` with ``bits=32`` stores float. A PNG
    records its encoding, so that :func:`read_image` reads it back in it: a cICP chunk
    (BT.709 primaries; transfer 13, sRGB, or 8, linear) and a gAMA chunk of gamma 1.0 when
    linear, the sRGB chunk when sRGB. A TIFF cannot record linear (OpenImageIO writes no tag
    for it): read one with ``encoding="linear"``. An existing file is only replaced with
    ``force=True``.
    """
    _check_encoding(encoding)
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in _WRITE_EXTS:
        raise InputError(f"cannot write {path}: unsupported extension {ext or '(none)'}; use .exr, .hdr, .png or .tif")
    pixels = np.asarray(pixels, dtype=np.float32)
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    if pixels.ndim != 3 or pixels.shape[-1] not in (1, 3, 4):
        raise InputError(f"cannot write {path}: pixels of shape {pixels.shape}; pass (height, width, 3) or "
                         "(height, width) (channels last)")
    h, w, nch = pixels.shape
    float_out = ext in _FLOAT_EXTS or (ext in {".tif", ".tiff"} and bits == 32)
    if ext in _FLOAT_EXTS and (encoding not in (None, "linear") or bits not in (None, 32)):
        raise InputError(f"{ext} stores 32-bit float linear radiance; drop --bits/--encoding, or write .png/.tif")
    clipped = 0
    if float_out:
        fmt, data = oiio.FLOAT, pixels
    else:
        bits = bits or 16
        if bits not in (8, 16):
            raise InputError(f"cannot write {bits}-bit {ext}; use bits=8 or 16 (or .exr for float)")
        bad = int((~np.isfinite(pixels)).sum())
        if bad:
            raise InputError(f"cannot write {path}: the pixels hold {bad} NaN or Inf values, which an integer "
                             f"{ext} cannot; repair them, or write .exr")
        clipped = int(np.any(pixels > 1.0, axis=-1).sum())
        values = np.clip(pixels.astype(np.float64), 0.0, 1.0)
        if (encoding or "srgb") == "srgb":
            from .conventions import linear_to_srgb
            values = linear_to_srgb(values)
        dtype = np.uint16 if bits == 16 else np.uint8
        fmt = oiio.UINT16 if bits == 16 else oiio.UINT8
        data = np.round(values * np.iinfo(dtype).max).astype(dtype)
    spec = oiio.ImageSpec(w, h, nch, fmt)
    if ext == ".exr":
        spec.attribute("compression", "zip")
    if ext == ".png":   # the encoding, recorded (see _recorded_encoding): for sRGB also the sRGB chunk, as before
        enc = encoding or "srgb"
        spec.attribute("oiio:ColorSpace", "linear" if enc == "linear" else "sRGB")
        spec.attribute("CICP", oiio.TypeDesc("int[4]"), (1, _CICP_TRANSFER[enc], 0, 1))
    with atomic_output(path, force=force) as tmp:
        out = oiio.ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec):
            raise InputError(f"cannot write {path} ({oiio.geterror() or 'open failed'})")
        ok = out.write_image(np.ascontiguousarray(data))
        out.close()
        if not ok:
            raise InputError(f"cannot write {path} ({out.geterror()})")
    return clipped
