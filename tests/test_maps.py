"""Spatially varying materials (pbrfit.maps): per-pixel maps of objects that are not spheres,
recovered from renders with noise, their standard errors checked against the truth, and the
maps written as textures and a glTF material that the Khronos validator accepts."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

from pbrfit import InputError, Material, write_image
from pbrfit.brdf import alpha_from_roughness, ndf_ggx
from pbrfit.cli import main
from pbrfit.maps import fit_maps, write_maps
from pbrfit.maps.objects import bumps, cylinder, painted, simulate_object, uniform, write_diligent
from pbrfit.synthetic import light_directions

NODE_MODULES = REPO / ".ci" / "node" / "node_modules"


def _sees_highlight(normals, roughness, directions):
    """Pixels where some light's half vector lies within the GGX lobe: D(n.h) at least a quarter
    of its peak (with the true roughness)."""
    h = directions + [0.0, 0.0, 1.0]
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    n_dot_h = np.clip(np.einsum("hwc,lc->hwl", normals, h), 0.0, 1.0)
    a = alpha_from_roughness(roughness)[..., None]
    return (np.asarray(ndf_ggx(n_dot_h, a)) / np.asarray(ndf_ggx(np.ones_like(a), a))).max(-1) > 0.25


@pytest.mark.parametrize("shape", ["bumps", "cylinder"])
def test_painted_objects_give_back_their_maps(shape):
    """Gold letters on red plastic on white paint with a roughness gradient, on a height field
    and on a cylinder, 48 lights, 1% noise: on pixels that see a highlight the median error is
    within the issue's 0.02 (albedo, F0) and 0.03 (roughness) -- measured 0.0007 and 0.0013 --
    and the error maps say where the others are unsure (larger standard errors there), and are
    honest: at least 85% of pixels within 3 standard errors of the truth in every parameter
    (measured 97-99%)."""
    size = 48
    normals = bumps(size) if shape == "bumps" else cylinder(size)
    truth = painted(size)
    data, _ = simulate_object(normals, truth, n_lights=48, noise=0.01)
    maps = fit_maps(data, scale="none")
    on = maps.mask
    sees = _sees_highlight(normals.normal, truth[..., 4], light_directions(48)) & on
    err = np.abs(maps.values - truth)
    assert sees.sum() > 0.3 * on.sum()
    assert np.median(err[sees][:, :3]) < 0.02
    assert np.median(err[sees][:, 4]) < 0.03
    f0_truth = np.where(truth[..., 3:4] > 0.5, truth[..., :3], 0.04)
    assert np.median(np.abs(maps["f0"] - f0_truth)[sees]) < 0.02
    se = maps.stderr
    assert np.median(se[on & ~sees][:, 4]) > np.median(se[sees][:, 4])
    assert ((err[on] < 3 * se[on] + 1e-4).mean(0) > 0.85).all()


def test_a_uniform_object_has_no_invented_texture():
    """One material on a height field, 48 lights (a quarter held out), 1% noise: nearly every
    pixel takes the uniform material (Occam: measured 98.8%), and the maps predict the held-out
    images as the uniform fit does (measured 0.7% apart); without Occam each pixel's own values
    spread as their standard errors say (the median of |value - median| / stderr at most 1,
    where an exact normal spread gives 0.67; at most 5% of pixels beyond 3 standard errors)."""
    material = Material.metallic_workflow((0.7, 0.3, 0.2), 0.0, 0.4)
    normals = bumps(40, seed=1)
    data, _ = simulate_object(normals, uniform(material, 40), n_lights=48, noise=0.01, seed=7)
    maps = fit_maps(data, scale="none", holdout=0.25)
    assert maps.shared[maps.mask].mean() > 0.95
    assert maps.holdout["relative_rms"] < 1.02 * maps.holdout["uniform_relative_rms"]
    maps = fit_maps(data, scale="none", fill="none", occam=False, uniform=maps.uniform)
    v, se = maps.values[maps.mask], maps.stderr[maps.mask]
    z = np.abs(v - np.median(v, 0)) / np.maximum(se, 1e-6)
    for i, name in enumerate(maps.names):
        if name == "metallic":       # on its bound 0 for most pixels: no spread to speak of
            continue
        assert np.median(z[:, i]) < 1.0, name
        assert (z[:, i] > 3).mean() < 0.05, name


def test_noise_free_maps_are_exact_and_unsure_pixels_are_filled():
    """Noise-free renders give the maps to float32 rounding; a glossy object under 24 lights has
    pixels whose images hold no highlight: the spatial fill (their own value and their sure
    neighbours', by inverse variance) brings their roughness closer than their own solution
    (here 0.046 against 0.056; experiments/maps_fill.py: 0.039 against 0.064 at 64x64), without
    costing albedo, and says where."""
    size = 32
    normals, truth = bumps(size), painted(size)
    data, _ = simulate_object(normals, truth, n_lights=24)
    maps = fit_maps(data, scale="none")
    assert np.median(np.abs(maps.values - truth)[maps.mask]) < 1e-4
    glossy = truth.copy()
    glossy[..., 4] *= 0.5
    data, _ = simulate_object(normals, glossy, n_lights=24, noise=0.01)
    filled = fit_maps(data, scale="none")
    kept = fit_maps(data, scale="none", fill="none", uniform=filled.uniform)
    unsure = filled.filled[..., 4]
    assert unsure.sum() > 20 and not kept.filled.any()
    err = lambda m, i: np.median(np.abs(m.values[..., i] - glossy[..., i])[unsure])
    assert err(filled, 4) < err(kept, 4)                 # measured 0.046 against 0.056 here
    assert err(filled, 0) < err(kept, 0) + 0.005


def test_no_free_parameter_has_a_standard_error_of_zero():
    """A near-white plastic (albedo 0.85, 0.85, 0.8, roughness 0.25) on a height field, 24
    lights, 1% noise: albedo and metallic trade off (J^T J's smallest eigenvalue 1e-8 of its
    largest), and the sandwich, multiplied out in float32, cancelled to negative variances: 40
    pixels' albedo (and 14 pixels' roughness) stood at a standard error of exactly 0 off their
    bounds, and where metallic is off its bound only 92-95% of the values were within 3 standard
    errors of the truth. Now no such error is 0 and 97-100% are."""
    truth = np.array([0.85, 0.85, 0.8, 0.0, 0.25])
    material = Material.metallic_workflow(truth[:3], truth[3], truth[4])
    data, _ = simulate_object(bumps(32, seed=1), uniform(material, 32), n_lights=24, noise=0.01, seed=3)
    maps = fit_maps(data, scale="none", fill="none", occam=False)
    v, se = maps.values[maps.mask], maps.stderr[maps.mask]
    inside = (v > 1e-6) & (v < 1 - 1e-6)
    assert (se[inside] > 0).all() and np.isfinite(se).all()
    off = inside[:, 3]
    assert off.sum() > 100
    assert ((np.abs(v - truth)[off] < 3 * se[off] + 1e-4).mean(0) >= 0.97).all()


@pytest.fixture(scope="module")
def object_folder(tmp_path_factory):
    """A DiLiGenT-style folder of a painted height field: EXR images, lights, mask, normals.exr."""
    folder = tmp_path_factory.mktemp("object")
    data, _ = simulate_object(bumps(32, seed=2), painted(32), n_lights=24, noise=0.01)
    write_diligent(data, folder)
    return folder


def test_fit_dir_maps_writes_the_textures_json_and_gltf(object_folder, tmp_path):
    out = tmp_path / "maps"
    # the uniform fit of a painted object is poor (exit 3 alone), but the maps explain its images: exit 0
    assert main(["fit", str(object_folder), "--model", "metallic", "--scale", "none", "--maps", str(out)]) == 0
    names = {f"{n}{s}" for n in ("albedo", "metallic", "roughness", "f0", "diffuse")
             for s in (".exr", ".png", "_stderr.exr")}
    assert names | {"residual.exr", "mask.png", "maps.json", "material.gltf", "maps.png"} <= set(os.listdir(out))
    info = json.loads((out / "maps.json").read_text())
    assert info["model"] == "metallic" and info["pixels"] == int(np.sum(bumps(32, seed=2).valid))
    assert info["median_relative_residual"] < 0.02 and info["relative_rms"] < 0.03      # the noise is 1%
    assert info["pixels_shared"] < 0.02 * info["pixels"]     # painted: the average explains almost no pixel
    encodings = info["png_encoding"]      # which PNGs are colour (sRGB) and which data (linear), as each records
    assert encodings["albedo.png"] == "srgb" and encodings["roughness.png"] == encodings["normal.png"] == "linear"
    from pbrfit import read_image
    assert all(read_image(out / name).encoding == enc for name, enc in encodings.items())
    import pygltflib
    doc = pygltflib.GLTF2().load(str(out / "material.gltf"))
    pbr = doc.materials[0].pbrMetallicRoughness
    assert doc.images[pbr.metallicRoughnessTexture.index].uri == "metal_rough.png"
    assert doc.images[doc.materials[0].normalTexture.index].uri == "normal.png"
    # an existing folder is never overwritten (refused before the fit), from the shell or Python
    before = (out / "maps.json").read_bytes()
    assert main(["fit", str(object_folder), "--maps", str(out)]) == 2
    with pytest.raises(InputError, match="already exists"):
        write_maps(None, str(out))
    assert (out / "maps.json").read_bytes() == before
    # nor, even with force, the folder of the images they were fitted to (it would be deleted)
    from pbrfit.photos import load_dataset
    files = sorted(os.listdir(object_folder))
    with pytest.raises(InputError, match="holds the images the maps were fitted to"):
        write_maps(None, str(object_folder), dataset=load_dataset(str(object_folder)), force=True)
    assert sorted(os.listdir(object_folder)) == files


def test_specular_maps_say_they_have_no_gltf(object_folder, tmp_path, capsys):
    """glTF's core material is metallic-roughness: the specular workflow's maps come without
    material.gltf, and the command says so rather than leaving it out silently."""
    out = tmp_path / "maps"
    assert main(["fit", str(object_folder), "--model", "specular", "--scale", "none", "--maps", str(out)]) in (0, 3)
    assert "material.gltf" not in os.listdir(out) and "f0.exr" in os.listdir(out)
    assert ("pbrfit: warning: no material.gltf for the specular workflow's maps (glTF's core material is "
            "metallic-roughness)") in capsys.readouterr().err


def test_a_maps_folder_in_a_missing_folder_is_refused_before_the_fit(object_folder, tmp_path, capsys):
    """``--maps`` into a folder that does not exist: refused at once, by name, before any image
    is fitted (it failed after the whole fit, its report printed)."""
    out = tmp_path / "missing" / "maps"
    assert main(["fit", str(object_folder), "--maps", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and not out.parent.exists()
    assert f"cannot write --maps {out}: folder {out.parent} does not exist; create it first" in captured.err


def test_maps_onto_a_file_are_refused_before_the_fit(object_folder, tmp_path, capsys):
    """``--maps OUT --force`` where OUT is a file: the uniform fit and the maps ran, then it
    failed "OUT already exists; pass --force to replace it" with --force given. Refused at once
    now, saying it is a file, and the file is left alone."""
    out = tmp_path / "afile"
    out.write_text("mine")
    assert main(["fit", str(object_folder), "--maps", str(out), "--force"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and out.read_text() == "mine"
    assert captured.err == (f"pbrfit: error: --maps {out} is a file, not a folder; the maps are a folder of files: "
                            "name a new folder (--force replaces a folder of maps, never a file)\n")
    with pytest.raises(InputError, match="is a file, not a folder"):
        write_maps(None, str(out), force=True)


@pytest.mark.skipif(shutil.which("node") is None or not (NODE_MODULES / "gltf-validator").is_dir(),
                    reason="Khronos glTF-Validator not installed (npm install --prefix .ci/node gltf-validator)")
def test_the_maps_gltf_passes_the_khronos_validator(object_folder, tmp_path):
    out = tmp_path / "maps"
    main(["fit", str(object_folder), "--model", "metallic", "--scale", "none", "--maps", str(out)])
    report = subprocess.run(["node", str(REPO / "tests" / "gltf_validate.js"), str(out / "material.gltf")],
                            capture_output=True, text=True, env={**os.environ, "NODE_PATH": str(NODE_MODULES)},
                            check=True).stdout
    report = json.loads(report)
    assert report["numErrors"] == 0 and report["numWarnings"] == 0, report["messages"]


def test_mitsuba_renders_the_gltf_maps_as_pbrfit_does(tmp_path):
    """The glTF's quad, textures and packing read by Mitsuba 3: its uv (glTF's: (0, 0) the
    image's top-left) written as an OBJ (v up), albedo.png as the principled base colour,
    metal_rough.png's G and B as roughness and metallic, normal.png through Mitsuba's
    normalmap; a gold height field with a roughness gradient under a directional light.
    Mitsuba's render (box filter, 64 samples a pixel) and pbrfit's render of the maps (exact
    Smith G, as Mitsuba's) agree in total within 1% and pixel by pixel within 4% (measured
    0.3% and 2.1%: 8-bit textures, nearest-texel lookups, a pixel's area against its centre)."""
    import mitsuba as mi
    import pygltflib

    from pbrfit import read_image
    from pbrfit.geometry import surface_geometry
    from pbrfit.maps.fit import view_incidence
    from pbrfit.maps.objects import GOLD
    from pbrfit.maps.solve import render_pixels
    from pbrfit.scene import Light, default_scene

    mi.set_variant("scalar_rgb")
    size = 48
    normals = bumps(size)
    truth = np.empty((size, size, 5))
    truth[:] = GOLD
    truth[..., 4] = 0.3 + 0.3 * np.arange(size)[None, :] / size
    data, _ = simulate_object(normals, truth, n_lights=24)
    out = tmp_path / "maps"
    write_maps(fit_maps(data, scale="none"), out, normals=normals.normal)
    doc = pygltflib.GLTF2().load(str(out / "material.gltf"))
    blob = (out / doc.buffers[0].uri).read_bytes()

    def accessor(i, width):
        view = doc.bufferViews[doc.accessors[i].bufferView]
        return np.frombuffer(blob[view.byteOffset:view.byteOffset + view.byteLength], np.float32).reshape(-1, width)

    attributes = doc.meshes[0].primitives[0].attributes
    pos, uv = accessor(attributes.POSITION, 3), accessor(attributes.TEXCOORD_0, 2)
    obj = "".join(f"v {x} {y} {z}\n" for x, y, z in pos) + "".join(f"vt {u} {1 - v}\n" for u, v in uv)
    (tmp_path / "quad.obj").write_text(obj + "vn 0 0 1\nf 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n")
    packed = read_image(out / doc.images[doc.materials[0].pbrMetallicRoughness.metallicRoughnessTexture.index].uri,
                        encoding="linear").pixels
    for name, channel in (("rough", 1), ("metal", 2)):
        write_image(tmp_path / f"{name}.png", packed[..., channel], bits=8, encoding="linear")
    tex = lambda path, raw=True: {"type": "bitmap", "filename": str(path), "raw": raw, "filter_type": "nearest"}
    images = doc.images
    bsdf = {"type": "normalmap", "normalmap": tex(out / images[doc.materials[0].normalTexture.index].uri),
            "bsdf": {"type": "principled", "specular": 0.5,
                     "base_color": tex(out / images[doc.materials[0].pbrMetallicRoughness.baseColorTexture.index].uri,
                                       raw=False),
                     "roughness": tex(tmp_path / "rough.png"), "metallic": tex(tmp_path / "metal.png")}}
    d = np.array([0.3, 0.5, 0.81]) / np.linalg.norm([0.3, 0.5, 0.81])
    T = mi.ScalarTransform4f
    theirs = np.array(mi.render(mi.load_dict({
        "type": "scene", "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0},
        "sensor": {"type": "orthographic", "to_world": T().look_at(origin=[0, 0, 10], target=[0, 0, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": size, "height": size, "rfilter": {"type": "box"},
                            "pixel_format": "rgb"},
                   "sampler": {"type": "stratified", "sample_count": 64}},
        "quad": {"type": "obj", "filename": str(tmp_path / "quad.obj"), "bsdf": bsdf},
        "light": {"type": "directional", "direction": list(-d), "irradiance": {"type": "rgb", "value": [1, 1, 1]}}})))
    scene = default_scene(size)
    geom = surface_geometry(scene, normals)
    idx = np.flatnonzero(geom.mask)
    inc = view_incidence(scene, geom.normal.reshape(-1, 3)[idx], geom.position.reshape(-1, 3)[idx],
                         [(Light("directional", (1.0, 1.0, 1.0), direction=tuple(d), irradiance=1.0),)])
    ours = np.zeros((size * size, 3))
    ours[idx] = render_pixels(truth.reshape(-1, 5)[idx], inc, model="metallic", geometry="smith-ggx")[..., 0]
    ours = ours.reshape(size, size, 3)
    on = geom.mask
    assert theirs[on].sum() / ours[on].sum() == pytest.approx(1.0, abs=0.01)
    assert np.abs(theirs - ours)[on].sum() / ours[on].sum() < 0.04


_TWO_DEVICES = """
import json, sys
import numpy as np
from pbrfit.maps import fit_maps, solve
from pbrfit.maps.objects import bumps, painted, simulate_object
spans = set()
chunk = solve._chunk
def watched(*args, **kwargs):
    spans.add(len(args[0].sharding.device_set))
    return chunk(*args, **kwargs)
solve._chunk = watched
data, _ = simulate_object(bumps(24), painted(24), n_lights=12, noise=0.01)
maps = fit_maps(data, scale="none")
print(json.dumps({"spans": sorted(spans), "values": np.nan_to_num(maps.values).tolist()}))
"""


def test_maps_on_two_devices_are_one_devices(tmp_path):
    """With two devices each chunk of pixels is one program sharded over both, and the maps
    are one device's: the same values to float32 rounding of a different program for most
    pixels (all five parameters within 1e-4: measured 87% on one x86-64 CPU, 78% on another,
    so 70% asked); the others are ill-conditioned pixels (rounding moves their few steps, or
    picks the other of two tied ends), as far from the truth on the whole as one device's
    (their mean error within 10 %: the maps are as good, whichever device count made them)."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu",
               PBRFIT_CACHE_DIR="off")
    proc = subprocess.run([sys.executable, "-c", _TWO_DEVICES], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    sharded = json.loads(proc.stdout)
    assert sharded["spans"] == [2]
    truth = painted(24)
    data, _ = simulate_object(bumps(24), truth, n_lights=12, noise=0.01)
    maps = fit_maps(data, scale="none")
    two, one = np.asarray(sharded["values"])[maps.mask], np.nan_to_num(maps.values)[maps.mask]
    diff = np.abs(two - one)
    assert np.median(diff) < 1e-5 and np.mean(diff.max(1) < 1e-4) > 0.7
    err_two, err_one = np.abs(two - truth[maps.mask]).mean(), np.abs(one - truth[maps.mask]).mean()
    assert err_two <= 1.1 * err_one + 1e-4 and err_one <= 1.1 * err_two + 1e-4, (err_two, err_one)


def test_the_maps_take_the_sphere_the_uniform_fit_refined(tmp_path):
    """A photograph set's uniform fit refines the sphere from the images (its mask's circle is a
    pixel's guess); the maps are fitted on that sphere's pixels, not on the mask's circle's (on
    which the maps of a uniform material had fitted 3659 pixels with a relative RMS of 0.0148, on
    the refined sphere's 3670 with 0.0142: 16 images of 96x96)."""
    import dataclasses

    from pbrfit.photos import fit_dataset, load_dataset, sphere_scene
    from pbrfit.photos.joint import fitted_pixels
    from pbrfit.synthetic import simulate_photos

    simulate_photos(tmp_path / "set", n_lights=8, size=64, radius_px=24.0)
    dataset = load_dataset(str(tmp_path / "set"))
    result = fit_dataset(dataset, model="metallic")
    assert result.sphere_px is not None
    refined = dataclasses.replace(dataset, scene=sphere_scene(64, 64, tuple(result.sphere_px[:2]), result.sphere_px[2]))
    on_refined = np.zeros(64 * 64, bool)
    on_refined[fitted_pixels(refined)[1]] = True
    on_mask = np.zeros(64 * 64, bool)
    on_mask[fitted_pixels(dataset)[1]] = True
    assert (on_refined != on_mask).any()        # the refinement moved the sphere by enough to change its pixels
    maps = fit_maps(dataset, uniform=result)
    np.testing.assert_array_equal(maps.mask.ravel(), on_refined)


def test_maps_that_predict_held_out_images_worse_than_the_uniform_fit_say_so(tmp_path, capsys):
    """Maps of a uniform material fit the images' noise: on two held-out images of eight they
    predict 0.028 where the uniform fit predicts 0.014 (relative RMS), which the command printed
    and left to the reader; it now warns that the material may be uniform."""
    from pbrfit.synthetic import simulate_photos

    simulate_photos(tmp_path / "set", n_lights=8, size=64, radius_px=24.0)
    code = main(["fit", str(tmp_path / "set"), "--maps", str(tmp_path / "maps"), "--holdout", "0.25"])
    out, err = capsys.readouterr()
    line = next(x for x in out.splitlines() if x.startswith("held out (2 images): relative RMS of the maps"))
    maps_rms, uniform_rms = (float(x.split()[-1].rstrip(",")) for x in line.split(", of the uniform fit"))
    assert maps_rms > 1.1 * uniform_rms, line
    assert "warning: the maps predict the held-out images worse than the uniform fit" in err
    assert code == 0


def test_the_maps_hold_what_the_uniform_fit_held(tmp_path):
    """A uniform fit with hold= (metallic and roughness held): each pixel's solve freed every
    parameter, so the maps' metallic ran from 0 to 0.79 and their roughness from 0.03 to 0.95
    where the user had held them; every pixel holds them now."""
    from pbrfit.photos import fit_dataset, load_dataset
    from pbrfit.synthetic import simulate_photos

    simulate_photos(tmp_path / "set", n_lights=8, size=64, radius_px=24.0)
    dataset = load_dataset(str(tmp_path / "set"))
    uniform = fit_dataset(dataset, model="metallic", hold={"metallic": 0.3, "roughness": 0.5})
    maps = fit_maps(dataset, uniform=uniform)
    for name, value in (("metallic", 0.3), ("roughness", 0.5)):
        values = maps.values[..., maps.names.index(name)][maps.mask]
        np.testing.assert_allclose(values, value, atol=1e-6)
