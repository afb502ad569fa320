"""Image files through OpenImageIO: formats, encodings, clipping, atomic writes."""

import os
import struct
import warnings
import zlib

import numpy as np
import OpenImageIO as oiio
import pytest

from pbrfit import InputError, InputWarning, read_image, write_image


def _ramp(h=8, w=12):
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([x / (w - 1), y / (h - 1), 0.5 * np.ones_like(x, float)], -1).astype(np.float32)


def _write_raw(path, data):
    """Write integer codes as they are, bypassing pbrfit, to test its decoding."""
    h, w, c = data.shape
    fmt = {np.uint8: oiio.UINT8, np.uint16: oiio.UINT16, np.float32: oiio.FLOAT}[data.dtype.type]
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), oiio.ImageSpec(w, h, c, fmt))
    out.write_image(data)
    out.close()


def test_exr_round_trip_is_exact_float32(tmp_path):
    img = _ramp() * 37.5  # HDR values well above 1 survive
    write_image(tmp_path / "a.exr", img)
    back = read_image(tmp_path / "a.exr")
    assert back.pixels.dtype == np.float32 and back.bits == 32
    assert np.array_equal(back.pixels, img)
    assert not back.clipped.any()


def test_float_tiff_and_hdr_round_trip(tmp_path):
    img = _ramp() * 3 + 0.01
    write_image(tmp_path / "a.tif", img, bits=32)
    assert np.array_equal(read_image(tmp_path / "a.tif").pixels, img)
    write_image(tmp_path / "a.hdr", img)
    # RGBE: an 8-bit mantissa per channel under one shared exponent per pixel
    err = np.abs(read_image(tmp_path / "a.hdr").pixels - img)
    assert np.all(err <= img.max(-1, keepdims=True) / 128)


@pytest.mark.parametrize("ext, bits, tol", [(".png", 16, 2e-5), (".png", 8, 6e-3),
                                            (".tif", 16, 2e-5), (".tif", 8, 6e-3)])
def test_integer_formats_round_trip_through_srgb(tmp_path, ext, bits, tol):
    img = _ramp() * 0.9
    write_image(tmp_path / f"a{ext}", img, bits=bits)
    back = read_image(tmp_path / f"a{ext}")
    assert back.bits == bits and back.encoding == "srgb"
    assert np.allclose(back.pixels, img, atol=tol)


def test_srgb_decoding_matches_the_standard(tmp_path):
    # IEC 61966-2-1: code 128/255 -> ((128/255 + 0.055) / 1.055)^2.4; code 10/255 -> (10/255) / 12.92
    codes = np.array([[[128, 10, 255]]], np.uint8)
    _write_raw(tmp_path / "c.png", codes)
    got = read_image(tmp_path / "c.png").pixels[0, 0]
    assert got[0] == pytest.approx(((128 / 255 + 0.055) / 1.055) ** 2.4, rel=1e-6)
    assert got[1] == pytest.approx(10 / 255 / 12.92, rel=1e-6)
    assert got[2] == pytest.approx(1.0)
    linear = read_image(tmp_path / "c.png", encoding="linear").pixels[0, 0]
    assert linear[0] == pytest.approx(128 / 255, rel=1e-6)


def test_srgb_encoding_on_write(tmp_path):
    write_image(tmp_path / "e.png", np.full((1, 1, 3), ((128 / 255 + 0.055) / 1.055) ** 2.4, np.float32), bits=8)
    inp = oiio.ImageInput.open(str(tmp_path / "e.png"))
    codes = inp.read_image(oiio.UINT8)
    inp.close()
    assert codes.ravel().tolist() == [128, 128, 128]
    write_image(tmp_path / "l.png", np.full((1, 1, 3), 0.5, np.float32), bits=8, encoding="linear")
    assert read_image(tmp_path / "l.png", encoding="linear").pixels[0, 0, 0] == pytest.approx(128 / 255)


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _write_png_by_hand(path, codes, *chunks):
    """An 8-bit RGB PNG of ``codes`` with only the colour chunks given (another writer than
    OpenImageIO, which adds the sRGB chunk to every PNG it is not told the encoding of)."""
    h, w, _ = codes.shape
    rows = b"".join(b"\x00" + codes[y].astype(np.uint8).tobytes() for y in range(h))
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                     + b"".join(_png_chunk(k, d) for k, d in chunks)
                     + _png_chunk(b"IDAT", zlib.compress(rows)) + _png_chunk(b"IEND", b""))


def _cicp(path):
    inp = oiio.ImageInput.open(str(path))
    cicp = inp.spec().getattribute("CICP")
    inp.close()
    return None if cicp is None else tuple(cicp)


@pytest.mark.parametrize("bits", [8, 16])
def test_a_linear_png_reads_back_linear_without_being_told(tmp_path, bits):
    """The reviewer's 0.5 -> 0.214: a PNG written linear records it (cICP transfer 8, gAMA 1.0),
    so it is read back linear with no encoding given. Tolerance: half a code step (the write
    rounds to the nearest of 2^bits - 1 steps; the read divides by it exactly), plus float32's."""
    img = _ramp() * 0.9
    img[0, 0] = 0.5
    write_image(tmp_path / "l.png", img, encoding="linear", bits=bits)
    assert _cicp(tmp_path / "l.png") == (1, 8, 0, 1)
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputWarning)
        back = read_image(tmp_path / "l.png")
        assert read_image(tmp_path / "l.png", encoding="linear").encoding == "linear"  # agrees: no warning
    step = 1 / (2 ** bits - 1)
    assert back.encoding == "linear" and back.bits == bits
    assert np.abs(back.pixels - img).max() <= step / 2 + 1e-7
    assert back.pixels[0, 0, 0] == pytest.approx(0.5, abs=step / 2 + 1e-7)   # not sRGB-decoded (0.214)


@pytest.mark.parametrize("bits, tol", [(16, 2e-5), (8, 6e-3)])
def test_an_srgb_png_round_trips_as_before_and_records_srgb(tmp_path, bits, tol):
    """The default write is sRGB as before (the same codes, its sRGB chunk as OpenImageIO always
    wrote it) and now also records it in a cICP chunk (transfer 13): read with no encoding, it
    is sRGB; the tolerance is test_integer_formats_round_trip_through_srgb's."""
    img = _ramp() * 0.9
    write_image(tmp_path / "s.png", img, bits=bits)
    assert _cicp(tmp_path / "s.png") == (1, 13, 0, 1)
    back = read_image(tmp_path / "s.png")
    assert back.encoding == "srgb" and np.allclose(back.pixels, img, atol=tol)


@pytest.mark.parametrize("written, asked", [("linear", "srgb"), ("srgb", "linear")])
def test_an_encoding_that_contradicts_the_file_wins_with_a_warning(tmp_path, written, asked):
    write_image(tmp_path / "x.png", np.full((2, 2, 3), 0.5, np.float32), encoding=written, bits=8)
    with pytest.warns(InputWarning) as caught:
        img = read_image(tmp_path / "x.png", encoding=asked)
    name = {"srgb": "sRGB", "linear": "linear"}
    assert [str(w.message) for w in caught] == [
        f"{tmp_path / 'x.png'} records that it is {name[written]} (its cICP chunk) but is read as {name[asked]}, as "
        f"asked; to read it as the file says, drop --encoding {asked} (encoding=\"{asked}\" in Python, \"encoding\" "
        "in a dataset JSON)"]
    assert img.encoding == asked          # the argument wins
    code = 128 / 255 if written == "linear" else ((0.5 ** (1 / 2.4)) * 1.055 - 0.055)
    expected = ((code + 0.055) / 1.055) ** 2.4 if asked == "srgb" else round(code * 255) / 255
    assert img.pixels[0, 0, 0] == pytest.approx(expected, abs=1e-6)


def test_pngs_of_other_writers_are_read_as_their_colour_chunks_say(tmp_path):
    """A PNG with no colour chunk, or only the sRGB chunk (OpenImageIO writes it unasked, so
    pbrfit's linear PNGs before they recorded it carry it too) records nothing: sRGB by default
    (a layout's linear where it passes one), and encoding="linear" without a warning. gAMA 1.0
    or cICP transfer 8 (any writer) records linear."""
    codes = np.array([[[128, 64, 20]]], np.uint8)       # above sRGB's linear toe
    _write_png_by_hand(tmp_path / "bare.png", codes)
    _write_raw(tmp_path / "oiio.png", codes)                                  # sRGB chunk, gAMA 1/2.2, cHRM
    _write_png_by_hand(tmp_path / "gamma1.png", codes, (b"gAMA", struct.pack(">I", 100000)))
    _write_png_by_hand(tmp_path / "cicp8.png", codes, (b"cICP", bytes([1, 8, 0, 1])))
    _write_png_by_hand(tmp_path / "gamma22.png", codes, (b"gAMA", struct.pack(">I", 45455)))
    srgb = ((codes[0, 0] / 255 + 0.055) / 1.055) ** 2.4
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputWarning)
        for name in ("bare.png", "oiio.png", "gamma22.png"):
            img = read_image(tmp_path / name)
            assert img.encoding == "srgb" and np.allclose(img.pixels[0, 0], srgb, rtol=1e-6), name
            assert read_image(tmp_path / name, encoding="linear").encoding == "linear"
            assert read_image(tmp_path / name, default="linear").encoding == "linear"
        for name in ("gamma1.png", "cicp8.png"):
            img = read_image(tmp_path / name, default="srgb")
            assert img.encoding == "linear" and np.allclose(img.pixels[0, 0], codes[0, 0] / 255, rtol=1e-6), name


def test_photo_sets_pbrfit_writes_load_in_their_encoding_without_a_warning(tmp_path):
    """The simulator's linear photo sets (a dataset JSON that says "linear", a DiLiGenT folder
    linear by convention) and its sRGB chrome set (DiLiGenT layout, read by calibrate_lights,
    linear by convention) load without a warning; the chrome images, which record sRGB, are now
    read as sRGB (they were read as linear)."""
    from pbrfit.calibrate import calibrate_lights
    from pbrfit.photos import load_dataset
    from pbrfit.synthetic import simulate_chrome, simulate_photos
    simulate_photos(tmp_path / "json", layout="json", n_lights=3, size=32, radius_px=12.0)
    simulate_photos(tmp_path / "dil", n_lights=3, size=32, radius_px=12.0)
    simulate_chrome(tmp_path / "chrome", n_lights=3, size=48, radius_px=18.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputWarning)
        for path in (tmp_path / "json" / "dataset.json", tmp_path / "dil"):
            assert {v.image.encoding for v in load_dataset(path).views} == {"linear"}
        calibrate_lights(tmp_path / "chrome")
    assert read_image(tmp_path / "chrome" / "000.png", default="linear").encoding == "srgb"


def test_clipped_pixels_are_flagged(tmp_path):
    codes = np.zeros((2, 3, 3), np.uint16)
    codes[0, 0] = [65535, 10, 10]      # one channel at the maximum: clipped
    codes[1, 2] = [65534, 65534, 65534]  # just below: not clipped
    _write_raw(tmp_path / "c.png", codes)
    img = read_image(tmp_path / "c.png")
    assert img.clipped.tolist() == [[True, False, False], [False, False, False]]


def test_grey_and_alpha_channels(tmp_path):
    grey = (np.arange(12, dtype=np.uint8) * 20).reshape(3, 4, 1)
    _write_raw(tmp_path / "g.png", grey)
    img = read_image(tmp_path / "g.png", encoding="linear")
    assert img.pixels.shape == (3, 4, 3)
    # each channel the grey code over 255 (read as linear), to float32 rounding
    assert np.allclose(img.pixels, np.repeat(grey / 255.0, 3, -1), rtol=0, atol=1e-6)
    rgba = np.concatenate([_ramp(), np.zeros((8, 12, 1), np.float32)], -1)
    _write_raw(tmp_path / "a.exr", rgba)
    assert np.array_equal(read_image(tmp_path / "a.exr").pixels, _ramp())  # alpha ignored


# Unreadable files (missing, empty, truncated, wrong extension, not an image): test_catalogue.py.


def test_writes_never_overwrite_or_leave_partial_files(tmp_path):
    path = tmp_path / "out.png"
    write_image(path, _ramp())
    before = path.read_bytes()
    with pytest.raises(InputError, match="already exists; pass --force"):
        write_image(path, _ramp() * 0.5)
    assert path.read_bytes() == before
    write_image(path, _ramp() * 0.5, force=True)
    assert path.read_bytes() != before
    with pytest.raises(InputError, match="stores 32-bit float linear radiance"):
        write_image(tmp_path / "x.exr", _ramp(), bits=8)
    with pytest.raises(InputError, match="unsupported extension .jpg2"):
        write_image(tmp_path / "x.jpg2", _ramp())
    with pytest.raises(InputError, match="folder .* does not exist"):
        write_image(tmp_path / "no" / "x.exr", _ramp())
    assert sorted(os.listdir(tmp_path)) == ["out.png"]  # no temporary left behind


def test_a_forced_write_goes_through_a_link_and_never_onto_a_pipe(tmp_path):
    """``force`` through a symbolic link replaces the file it names and keeps the link (the link
    itself became the new file, the target left as it was); a named pipe (or a device) is
    refused by name, not replaced by a file."""
    target, link = tmp_path / "target.png", tmp_path / "link.png"
    write_image(target, _ramp())
    before = target.read_bytes()
    link.symlink_to(target)
    write_image(link, _ramp() * 0.5, force=True)
    assert link.is_symlink() and os.path.samefile(link, target) and target.read_bytes() != before
    pipe = tmp_path / "pipe.png"
    os.mkfifo(pipe)
    with pytest.raises(InputError, match="is not a regular file"):
        write_image(pipe, _ramp(), force=True)
    assert not pipe.is_file() and sorted(p.name for p in tmp_path.iterdir()) == ["link.png", "pipe.png", "target.png"]


# --- channels by name, the display window, colour spaces ---------------------------------------

RED = ((0.8, 0.2, 0.1), 0.0, 0.4)       # red plastic: albedo, metallic, roughness


@pytest.fixture(scope="module")
def red():
    """The 64x64 default scene and its render of red plastic (linear float32)."""
    from pbrfit import Material, default_scene, render
    scene = default_scene(64)
    return scene, np.asarray(render(Material.metallic_workflow(*RED), scene), np.float32)


def _write_exr(path, data, names=None, x=0, y=0, full=None, colour_space=None):
    """Float channels written with OpenImageIO as they are: their names, a data window at
    (``x``, ``y``) in a display window of ``full`` (width, height), a colour-space attribute."""
    h, w, c = data.shape
    spec = oiio.ImageSpec(w, h, c, oiio.FLOAT)
    if names:
        spec.channelnames = names
    spec.x, spec.y = x, y
    if full:
        spec.full_x, spec.full_y, spec.full_width, spec.full_height = 0, 0, *full
    if colour_space:
        spec.attribute("oiio:ColorSpace", colour_space)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec), oiio.geterror()
    assert out.write_image(np.ascontiguousarray(data, np.float32))
    out.close()
    return path


def _fitted(image, scene):
    from pbrfit import fit
    m = fit(image, scene).material
    return np.array([*m.albedo, m.metallic, m.roughness])


def test_a_layered_exr_is_read_by_its_channel_names(tmp_path, red):
    """Its first channels are not its colour: depth first, Blender's one view layer with a
    depth pass. Before, the fit took depth as red (albedo 0, 0.84, 0.21, "converged")."""
    scene, img = red
    depth = np.full(img.shape[:2] + (1,), 7.0, np.float32)
    layered = _write_exr(tmp_path / "layered.exr", np.dstack([depth, img]),
                         ("depth.Z", "diffuse.R", "diffuse.G", "diffuse.B"))
    blender = _write_exr(tmp_path / "blender.exr", np.dstack([img, depth * 0 + 1, depth]),
                         ("ViewLayer.Combined.R", "ViewLayer.Combined.G", "ViewLayer.Combined.B",
                          "ViewLayer.Combined.A", "ViewLayer.Depth.Z"))
    for path in (layered, blender):
        assert np.array_equal(read_image(path).pixels, img), path
    # the truth, to the solver's precision on a noise-free render
    assert np.allclose(_fitted(read_image(layered), scene), [*RED[0], RED[1], RED[2]], atol=2e-3)


def test_a_file_whose_names_leave_its_colour_open_is_refused_or_chosen_by_layer(tmp_path, red):
    _, img = red
    two = _write_exr(tmp_path / "two.exr", np.dstack([img * 0.5, img]),
                     ("diffuse.R", "diffuse.G", "diffuse.B", "specular.R", "specular.G", "specular.B"))
    with pytest.raises(InputError) as info:
        read_image(two)
    assert str(info.value) == (
        f"{two} holds 2 colour layers (diffuse, specular) and no plain R, G, B, so which to fit is unclear (its "
        "channels: diffuse.R, diffuse.G, diffuse.B, specular.R, specular.G, specular.B); choose one with --layer "
        "NAME (read_image(path, layer=NAME) in Python), e.g. --layer diffuse")
    assert np.array_equal(read_image(two, layer="specular").pixels, img)
    assert np.array_equal(read_image(two, layer="diffuse").pixels, img * 0.5)
    with pytest.raises(InputError) as info:
        read_image(two, layer="beauty")
    assert str(info.value).startswith(f"{two} has no layer beauty with R, G, B or Y channels (its colour layers: "
                                      "diffuse, specular; its channels: diffuse.R")
    normals = _write_exr(tmp_path / "n.exr", img, ("N.X", "N.Y", "N.Z"))
    with pytest.raises(InputError) as info:
        read_image(normals)
    assert str(info.value) == (f"{normals} has no colour channels by name (R, G, B or Y; its channels: N.X, N.Y, "
                               "N.Z); export the image's colour as R, G, B channels")
    # plain R, G, B beside other layers are the image's; so are a grey Y and unnamed channels, as before
    beside = _write_exr(tmp_path / "b.exr", np.dstack([img * 0.5, img]),
                        ("R", "G", "B", "spec.R", "spec.G", "spec.B"))
    assert np.array_equal(read_image(beside).pixels, img * 0.5)
    grey = _write_exr(tmp_path / "y.exr", np.dstack([img[..., 1:2] + 3, img[..., 1:2]]), ("Z", "Y"))
    assert np.array_equal(read_image(grey).pixels, np.repeat(img[..., 1:2], 3, -1))


def test_an_exr_is_read_in_its_display_window(tmp_path, red):
    """A data window cropped to (8, 8)-(56, 56) of a 64x64 display window was refused as 48x48
    pixels; one shifted by 5 pixels was read as if at (0, 0) and fitted a displaced sphere
    (a poor fit). Pixels outside the data window are 0 and left out of the fit."""
    scene, img = red
    crop = _write_exr(tmp_path / "crop.exr", img[8:56, 8:56], x=8, y=8, full=(64, 64))
    shifted = np.zeros_like(img)
    shifted[:, :-5] = img[:, 5:]
    shift = _write_exr(tmp_path / "shift.exr", shifted, x=5, full=(64, 64))
    over = np.zeros((70, 70, 3), np.float32)
    over[3:67, 3:67] = img
    overscan = _write_exr(tmp_path / "over.exr", over, x=-3, y=-3, full=(64, 64))
    image = read_image(crop)
    assert image.shape == (64, 64) and np.array_equal(image.pixels[8:56, 8:56], img[8:56, 8:56])
    assert not image.pixels[:8].any() and image.usable.sum() == 48 * 48
    assert np.array_equal(read_image(shift).pixels[:, 5:], img[:, 5:])
    assert np.array_equal(read_image(overscan).pixels, img) and read_image(overscan).covered is None
    for path in (crop, shift):
        assert np.allclose(_fitted(read_image(path), scene), [*RED[0], RED[1], RED[2]], atol=2e-3), path


def test_a_colour_space_of_other_primaries_is_named_not_converted(tmp_path, red):
    _, img = red
    aces = _write_exr(tmp_path / "aces.exr", img, colour_space="ACEScg")
    with pytest.warns(InputWarning) as record:
        image = read_image(aces)
    assert [str(w.message) for w in record] == [
        f"{aces} records the colour space lin_ap1_scene, whose primaries are not Rec.709's (sRGB's): pbrfit does "
        "not convert colours, so the fit's colours (albedo, F0) and the scene's light colours are taken in that "
        "space's primaries; convert the image to linear Rec.709 first to fit Rec.709 colours"]
    assert np.array_equal(image.pixels, img)
    for space in ("lin_rec709_scene", "linear", None):
        path = _write_exr(tmp_path / f"{space}.exr", img, colour_space=space)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            read_image(path)


def test_fit_takes_arrays_of_the_channel_counts_files_have_and_names_a_wrong_dtype(red):
    """Grey (H, W, 1), grey + alpha (H, W, 2) and RGBA (H, W, 4), as from a file; before, each
    was refused. A dtype that is not real floats is named with its conversion."""
    import jax.numpy as jnp

    from pbrfit import fit
    scene, img = red
    grey = np.repeat(img[..., 1:2], 3, -1)
    alpha = np.ones(img.shape[:2] + (1,), np.float32)
    expected = _fitted(grey, scene)
    for array in (img[..., 1:2], np.dstack([img[..., 1:2], alpha])):
        assert np.array_equal(_fitted(array, scene), expected)
    assert np.allclose(_fitted(np.dstack([img, alpha]), scene), [*RED[0], RED[1], RED[2]], atol=2e-3)
    with pytest.raises(InputError) as info:
        fit(np.zeros((64, 64, 5), np.float32), scene)
    assert str(info.value) == ("the image has shape (64, 64, 5); pass (height, width, 3) RGB, (height, width) or "
                               "(height, width, 1) grey, (height, width, 2) grey + alpha or (height, width, 4) "
                               "RGBA (alpha is ignored)")
    cases = [(jnp.asarray(img, jnp.bfloat16), "fit() takes linear radiance as float16, float32 or float64, got "
              "bfloat16 values (ArrayImpl); convert it with image.astype(np.float32)"),
             (img.astype(object), "fit() takes linear radiance as float16, float32 or float64, got object "
              "values (ndarray); convert it with image.astype(np.float32)"),
             (img.astype(complex), "fit() takes real linear radiance, got a complex array (complex128); pass the "
              "radiance as real floats (image.real.astype(np.float32) if the imaginary part is 0)")]
    for array, message in cases:
        with pytest.raises(InputError) as info:
            fit(array, scene)
        assert str(info.value) == message


@pytest.mark.parametrize("names", [("R",), ("V",), ("L", "A")])
def test_a_lone_channel_is_grey_whatever_its_name(tmp_path, names):
    """One channel (or one and an alpha) is unambiguous: an EXR whose channel is named R or V
    (Blender's BW output), or L with an alpha, was read as grey before channels were found by
    name, and was then refused as having "no colour channels by name"."""
    path = str(tmp_path / "grey.exr")
    spec = oiio.ImageSpec(8, 8, len(names), "float")
    spec.channelnames = names
    values = np.zeros((8, 8, len(names)), np.float32)
    values[..., 0] = 0.5
    if len(names) == 2:
        values[..., 1] = 0.25          # the alpha, which is ignored
    out = oiio.ImageOutput.create(path)
    out.open(path, spec)
    out.write_image(values)
    out.close()
    np.testing.assert_array_equal(read_image(path).pixels, np.full((8, 8, 3), 0.5, np.float32))
