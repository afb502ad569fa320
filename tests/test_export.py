"""Exports validated by each ecosystem's own reader, round trips, and conventions."""

import json
import os
import shutil
import subprocess

import numpy as np
import pytest
from conftest import REPO

from pbrfit import InputError, Material, default_scene, render
from pbrfit import conventions as C
from pbrfit.cli import main
from pbrfit.exports import SCHEMA, export, load_result, mitsuba_dict, validate_materialx
from pbrfit.reference import mitsuba_render

GOLD = Material.from_table("gold", 0.4)
TINTED = Material.specular_workflow((0.06, 0.05, 0.04), (0.2, 0.5, 0.7), 0.3)
NODE_MODULES = REPO / ".ci" / "node" / "node_modules"


def test_conventions():
    assert C.roughness_to_alpha(0.5) == 0.25 and C.alpha_to_roughness(0.25) == 0.5
    assert C.k_direct(0.5) == pytest.approx(1.5**2 / 8) and C.k_ibl(0.5) == pytest.approx(0.125)
    assert C.f0_to_ior(0.04) == pytest.approx(1.5) and C.ior_to_f0(1.5) == pytest.approx(0.04)
    assert C.f0_to_ior(C.ior_to_f0(2.42)) == pytest.approx(2.42)
    assert np.allclose(C.srgb_to_linear(C.linear_to_srgb([0.0, 0.2, 1.0])), [0.0, 0.2, 1.0])


def test_srgb_transfer_functions_equal_colour_science():
    """pbrfit writes the IEC 61966-2-1 curves out (importing colour-science costs 1.2 s of every
    start-up); they must be colour-science's, breaks and out-of-range values included."""
    import colour
    v = np.concatenate([np.linspace(-0.1, 1.2, 20001), [0.0031308, 0.04045, 0.0031307, 0.04046]])
    assert np.allclose(C.linear_to_srgb(v), colour.cctf_encoding(v, function="sRGB"), rtol=0, atol=1e-12)
    u = v[v >= 0]      # colour-science's decoding of negative codes is its own choice
    assert np.allclose(C.srgb_to_linear(u), colour.cctf_decoding(u, function="sRGB"), rtol=0, atol=1e-12)
    with pytest.raises(InputError, match="metals have no real IOR"):
        C.f0_to_ior(1.0)


def test_gltf_reads_back_with_pygltflib(tmp_path):
    import pygltflib

    export(GOLD, str(tmp_path / "g.gltf"))
    doc = pygltflib.GLTF2().load(str(tmp_path / "g.gltf"))
    pbr = doc.materials[0].pbrMetallicRoughness
    assert np.allclose(pbr.baseColorFactor, [*GOLD.albedo, 1.0]) and pbr.metallicFactor == 1.0
    assert pbr.roughnessFactor == pytest.approx(0.4)
    blob = doc.binary_blob() or __import__("base64").b64decode(doc.buffers[0].uri.split(",", 1)[1])
    positions = np.frombuffer(blob[:doc.bufferViews[0].byteLength], np.float32).reshape(-1, 3)
    assert np.allclose(np.linalg.norm(positions, axis=1), 1.0, atol=1e-6)   # a unit sphere

    export(TINTED, str(tmp_path / "s.gltf"))
    m = pygltflib.GLTF2().load(str(tmp_path / "s.gltf")).materials[0]
    ior = m.extensions["KHR_materials_ior"]["ior"]
    tint = np.array(m.extensions["KHR_materials_specular"]["specularColorFactor"])
    assert m.pbrMetallicRoughness.metallicFactor == 0.0
    assert np.allclose(C.ior_to_f0(ior) * tint, TINTED.f0, atol=1e-9)       # the fitted F0, exactly


@pytest.mark.skipif(shutil.which("node") is None or not (NODE_MODULES / "gltf-validator").is_dir(),
                    reason="Khronos glTF-Validator not installed (npm install --prefix .ci/node gltf-validator)")
@pytest.mark.parametrize("material", [GOLD, TINTED], ids=["metallic", "specular"])
def test_gltf_passes_the_khronos_validator(tmp_path, material):
    export(material, str(tmp_path / "m.gltf"))
    out = subprocess.run(["node", str(REPO / "tests" / "gltf_validate.js"), str(tmp_path / "m.gltf")],
                         capture_output=True, text=True, env={**os.environ, "NODE_PATH": str(NODE_MODULES)},
                         check=True).stdout
    report = json.loads(out)
    assert report["numErrors"] == 0 and report["numWarnings"] == 0, report["messages"]


@pytest.mark.parametrize("material", [GOLD, TINTED], ids=["metallic", "specular"])
def test_materialx_is_valid_and_round_trips(tmp_path, material):
    import MaterialX as mx

    export(material, str(tmp_path / "m.mtlx"))
    text = (tmp_path / "m.mtlx").read_text()
    valid, message = validate_materialx(text)
    assert valid, message
    doc = mx.createDocument()
    mx.readFromXmlString(doc, text)
    shader = doc.getNodes("standard_surface")[0] if hasattr(doc, "getNodes") else None
    shader = shader or next(n for n in doc.getChildren() if n.getCategory() == "standard_surface")
    base = shader.getInputValue("base_color")
    assert np.allclose([base[0], base[1], base[2]], material.albedo, atol=1e-6)
    assert shader.getInputValue("specular_roughness") == pytest.approx(material.roughness, abs=1e-6)
    assert "xi:include" not in text   # no paths of the machine that wrote it


def test_mitsuba_xml_loads_and_renders_like_pbrfit(tmp_path):
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    export(GOLD, str(tmp_path / "g.xml"))
    bsdf = mi.load_file(str(tmp_path / "g.xml"))
    assert "principled" in str(type(bsdf)).lower() or "Principled" in str(bsdf)
    scene = default_scene(64)
    theirs = mitsuba_render(mitsuba_dict(GOLD), scene, footprint="area")
    # pbrfit samples pixel centres, Mitsuba whole pixels: compare against 4x4 supersampling,
    # in 8x8 blocks (the highlights move within a pixel)
    ours = render(GOLD, scene.with_size(256), geometry="smith-ggx").reshape(64, 4, 64, 4, 3).mean((1, 3))
    blocks = lambda a: a.reshape(8, 8, 8, 8, 3).mean((1, 3))
    rel = np.abs(blocks(theirs) - blocks(ours)).sum() / blocks(ours).sum()
    total = theirs.sum() / ours.sum()
    assert rel < 0.02 and abs(total - 1) < 0.005, (rel, total)
    for material in (GOLD, TINTED):
        assert mi.load_dict(mitsuba_dict(material, "rough")) is not None
    # and the XML reads back to the same numbers
    import xml.etree.ElementTree as ET
    root = ET.parse(tmp_path / "g.xml").getroot()
    values = {e.get("name"): e.get("value") for e in root}
    assert root.tag == "bsdf" and root.get("version") == "3.0.0" and root.get("type") == "principled"
    assert np.allclose([float(v) for v in values["base_color"].split(",")], GOLD.albedo, rtol=1e-5)
    assert float(values["roughness"]) == pytest.approx(GOLD.roughness, rel=1e-5)
    assert float(values["metallic"]) == 1.0


def test_what_a_format_cannot_hold_is_said():
    warnings = []
    mitsuba_dict(TINTED, warnings=warnings)
    assert any("tint of F0" in w and "lost" in w for w in warnings)
    warnings = []
    mitsuba_dict(Material.metallic_workflow((0.5,) * 3, 0.3, 0.5), "rough", warnings)
    assert any("metallic 0.300 exported as 0" in w for w in warnings)


def test_cli_export_round_trip_and_bad_input(tmp_path, capsys):
    from pbrfit import write_image
    scene_file = tmp_path / "s.json"
    scene_file.write_text(json.dumps(default_scene(64).to_dict()))
    write_image(tmp_path / "g.exr", render(GOLD, default_scene(64)))
    assert main(["fit", str(tmp_path / "g.exr"), "--scene", str(scene_file), "--json", str(tmp_path / "r.json"),
                 "--export", str(tmp_path / "r.mtlx")]) == 0
    assert validate_materialx((tmp_path / "r.mtlx").read_text())[0]
    for fmt, name in (("json", "e.json"), ("gltf", "e.gltf"), ("mitsuba", "e.xml")):
        assert main(["export", str(tmp_path / "r.json"), "--to", fmt, "-o", str(tmp_path / name)]) == 0
    material, data = load_result(str(tmp_path / "e.json"))
    assert data["schema"] == SCHEMA
    assert np.allclose(material.f0, GOLD.f0, atol=2e-3) and material.roughness == pytest.approx(0.4, abs=2e-3)
    capsys.readouterr()

    (tmp_path / "other.json").write_text(json.dumps({"schema": "someone.else/7", "roughness": 1}))
    (tmp_path / "nofit.json").write_text(json.dumps({"hello": 1}))
    cases = [(["export", str(tmp_path / "other.json"), "-o", str(tmp_path / "x.gltf")], "has schema 'someone.else/7'"),
             (["export", str(tmp_path / "nofit.json"), "-o", str(tmp_path / "x.gltf")], "is not a pbrfit fit result"),
             (["export", str(tmp_path / "r.json"), "-o", str(tmp_path / "x.obj")], "cannot tell the export format"),
             (["export", str(tmp_path / "r.json"), "-o", str(tmp_path / "e.gltf")], "already exists; pass --force")]
    for argv, message in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    assert not (tmp_path / "x.gltf").exists()


def test_out_of_range_values_are_clamped_with_a_warning(tmp_path, capsys):
    data = {"schema": SCHEMA, "model": "metallic", "albedo": [1.2, 0.5, 0.2], "metallic": 1.0, "roughness": 1.3}
    (tmp_path / "r.json").write_text(json.dumps(data))
    assert main(["export", str(tmp_path / "r.json"), "-o", str(tmp_path / "r.gltf")]) == 0
    err = capsys.readouterr().err
    assert "albedo [1.2, 0.5, 0.2] is outside [0, 1]: clamped to [1.0, 0.5, 0.2]" in err
    assert "roughness 1.3 is outside [0, 1]: clamped to 1.0" in err


def test_cli_convert(capsys):
    assert main(["convert", "--roughness", "0.5", "--srgb", "1,0.86,0.57", "--f0", "0.04"]) == 0
    out = capsys.readouterr().out
    assert "alpha 0.25" in out and "k_direct 0.28125" in out and "k_IBL 0.125" in out
    assert "IOR 1.5 (dielectric)" in out and "0.710566" in out
    assert main(["convert"]) == 2


def test_an_f82_metal_exports_to_mitsuba_as_the_conductor_of_its_curve(tmp_path):
    """An F82 fit (gold's F0 and tint) is a roughconductor whose exact Fresnel meets the fitted
    curve head-on and at 82 degrees (to float32 rounding: 1e-5), where it was a grey dielectric
    of the mean F0 (index 11.2); Mitsuba loads it."""
    import mitsuba as mi

    from pbrfit.brdf import F82_COS, fresnel_conductor, fresnel_f82
    mi.set_variant("scalar_rgb")
    metal = Material.specular_workflow((0.965, 0.801, 0.334), (0.0, 0.0, 0.0), 0.3, f82_tint=(0.93, 0.96, 0.99))
    warnings = export(metal, str(tmp_path / "m.xml"))
    assert not any("does not carry" in w for w in warnings), warnings
    d = mitsuba_dict(metal)
    assert d["type"] == "roughconductor" and d["alpha"] == pytest.approx(0.09)
    eta, k = np.asarray(d["eta"]["value"]), np.asarray(d["k"]["value"])
    for cos in (1.0, F82_COS):
        assert np.allclose(np.asarray(fresnel_conductor(cos, eta, k)).ravel(),
                           np.asarray(fresnel_f82(cos, np.asarray(metal.f0), np.asarray(metal.f82_tint))).ravel(),
                           atol=1e-5)
    assert mi.load_file(str(tmp_path / "m.xml")) is not None


def test_exports_write_the_alpha_pbrfit_renders_with(tmp_path, capsys):
    """Below roughness sqrt(ALPHA_MIN) (0.0316) pbrfit renders at alpha's floor, 1e-3, not at
    roughness^2 (1e-4 at roughness 0.01): Mitsuba's roughconductor and roughplastic, which take
    alpha as given, get the floored one (as does the file's comment and the command line's
    summary); principled, glTF and MaterialX take the roughness itself."""
    sharp = Material.from_table("gold", 0.01)
    assert sharp.alpha == pytest.approx(1e-3)
    assert mitsuba_dict(sharp, "rough")["alpha"] == pytest.approx(1e-3)
    assert mitsuba_dict(Material.specular_workflow(0.04, 0.5, 0.01), "rough")["alpha"] == pytest.approx(1e-3)
    assert mitsuba_dict(sharp)["roughness"] == 0.01
    (tmp_path / "m.json").write_text(json.dumps({"schema": SCHEMA, **sharp.to_dict()}))
    argv = ["export", str(tmp_path / "m.json"), "-o", str(tmp_path / "m.xml"), "--mitsuba-bsdf", "rough"]
    assert main(argv) == 0
    assert "roughness 0.0100, alpha 0.0010" in capsys.readouterr().out
    text = (tmp_path / "m.xml").read_text()
    assert '<float name="alpha" value="0.001"/>' in text and "alpha = max(roughness^2, 0.001) = 0.001;" in text


def test_a_specular_fit_exports_to_materialx_with_its_f0_exact_and_its_tint_a_colour(tmp_path):
    """standard_surface's specular_color is a tint in [0, 1]: the index of F0's largest
    channel and F0 / that channel give F0 head-on exactly (it was the mean's index with a tint
    of 1.44 in blue), and the export says the tint also colours the grazing reflection."""
    import MaterialX as mx

    from pbrfit.conventions import ior_to_f0
    f0 = np.array([0.05, 0.08, 0.12])
    warnings = export(Material.specular_workflow(f0, (0.1, 0.4, 0.7), 0.3), str(tmp_path / "s.mtlx"))
    doc = mx.createDocument()
    mx.readFromXmlString(doc, (tmp_path / "s.mtlx").read_text())
    shader = next(n for n in doc.getChildren() if n.getCategory() == "standard_surface")
    tint = np.array(list(shader.getInputValue("specular_color")))
    assert tint.max() == pytest.approx(1.0) and tint.min() >= 0.0
    assert np.allclose(ior_to_f0(shader.getInputValue("specular_IOR")) * tint, f0, atol=1e-5)
    assert any("tints the reflection at every angle" in w for w in warnings), warnings
    assert validate_materialx((tmp_path / "s.mtlx").read_text())[0]


def test_a_warning_shows_the_value_past_its_range():
    """Gold's conductor has an F82 tint of 1.003 in blue, past OpenPBR's [0, 1]: the warning
    shows it so (three digits read 1)."""
    from pbrfit.exports import materialx_document
    warnings = []
    materialx_document(Material.conductor((0.143, 0.375, 1.442), (3.983, 2.386, 1.603), 0.3), warnings=warnings)
    assert any("the F82 tint (0.9841, 0.9984, 1.003) is written as it is" in w for w in warnings), warnings


def test_export_says_what_a_poor_fit_a_jsonl_and_a_maps_json_are(tmp_path, capsys):
    """export of a poor fit or of one whose parameters are not identifiable wrote it without a
    word; of a --jsonl file it said "Extra data: line 2"; of a maps.json "albedo must be 3
    numbers". Now: a warning for the first two (the export is still written), one line naming
    the file's lines and how to take one for the third, and a maps.json's uniform fit exported
    with a warning that says so."""
    from pbrfit.fitting import fit
    good = fit(render(GOLD, default_scene(64)), default_scene(64)).to_dict()
    poor = {**good, "status": "poor fit", "poor_fit": "relative RMS residual 0.352: check the lights"}
    loose = {**good, "identifiable": False}
    for name, data in (("poor", poor), ("loose", loose)):
        (tmp_path / f"{name}.json").write_text(json.dumps(data))
        assert main(["export", str(tmp_path / f"{name}.json"), "-o", str(tmp_path / f"{name}.gltf")]) == 0
        err = capsys.readouterr().err
        said = ("is a poor fit (relative RMS residual 0.352: check the lights)" if name == "poor"
                else "parameters are not all identifiable from its images")
        assert said in err and (tmp_path / f"{name}.gltf").exists(), err
    (tmp_path / "many.jsonl").write_text("".join(json.dumps({"input": f"{i}.exr", **good}) + "\n" for i in range(3)))
    assert main(["export", str(tmp_path / "many.jsonl"), "-o", str(tmp_path / "m.gltf")]) == 2
    err = capsys.readouterr().err
    assert "holds 3 results, one per line (a --jsonl file): export takes one" in err and err.count("\n") == 1, err
    (tmp_path / "maps.json").write_text(json.dumps({"model": "metallic", "files": ["maps.json"], "uniform_fit": good}))
    assert main(["export", str(tmp_path / "maps.json"), "-o", str(tmp_path / "u.json")]) == 0
    assert "holds per-pixel maps (material.gltf beside it is theirs); exported: their uniform fit" in \
        capsys.readouterr().err
    material, _ = load_result(str(tmp_path / "u.json"))
    assert np.allclose(material.f0, GOLD.f0, atol=2e-3)


def test_export_of_a_file_that_is_not_text_is_refused_in_one_line(tmp_path, capsys):
    """A result file that is not UTF-8 (an image passed by mistake) ended in an internal error."""
    (tmp_path / "r.json").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00")
    assert main(["export", str(tmp_path / "r.json"), "-o", str(tmp_path / "r.gltf")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"pbrfit: error: cannot read result file {tmp_path / 'r.json'}") and err.count("\n") == 1
    assert not (tmp_path / "r.gltf").exists()


ANGLES = np.radians([0, 30, 45, 60, 70, 75, 80, 85])
GOLD_F0 = np.array([1.0, 0.71, 0.29])


def _schlick(f0, cos):
    return f0[:, None] + (1.0 - f0[:, None]) * (1.0 - cos) ** 5


def _standard_surface(path):
    import MaterialX as mx

    doc = mx.createDocument()
    mx.readFromXmlString(doc, path.read_text())
    shader = next(n for n in doc.getChildren() if n.getCategory() == "standard_surface")
    value = lambda name, default: np.array(list(shader.getInputValue(name) or default), float)
    return shader.getInputValue("metalness"), value("base_color", (0.8, 0.8, 0.8)), value("specular_color", (1, 1, 1))


def _materialx_metal_fresnel(base_color, specular_color, cos):
    """standard_surface's metal as MaterialX renders it: mx_artistic_ior (Gulbrandsen 2014,
    reflectivity clamped to 0.99, base and specular weights 1) and the conductor's exact Fresnel."""
    from pbrfit.ior import fresnel_reflectance
    r = np.clip(base_color, 0.0, 0.99)
    n_min, n_max = (1 - r) / (1 + r), (1 + np.sqrt(r)) / (1 - np.sqrt(r))
    n = n_max + (n_min - n_max) * specular_color
    k = np.sqrt(np.maximum(((n + 1) ** 2 * r - (n - 1) ** 2) / (1 - r), 0.0))
    return fresnel_reflectance((n + 1j * k)[:, None], cos)


@pytest.mark.parametrize("workflow", ["metallic", "specular"])
def test_a_metal_exports_to_standard_surface_with_the_edge_colour_of_its_schlick_curve(tmp_path, workflow):
    """standard_surface's metal is the conductor of its artistic IOR, whose edge colour is
    specular_color: its default 1 made gold's blue 0.21 too bright at 70 degrees (green 0.11). The
    written edge colour's conductor follows pbrfit's Schlick curve within 0.03 at every angle (the
    nearest conductor's gap, 0.025 in blue towards 85 degrees; red's 0.01 is MaterialX's clamp of
    F0 1 to 0.99) and green (F0 0.71) within 0.005. A specular-workflow F0 past index 3 was a
    dielectric of index 3998 with a constant tint: it is the same metal now."""
    material = (Material.metallic_workflow(GOLD_F0, 1.0, 0.35) if workflow == "metallic" else
                Material.specular_workflow(GOLD_F0, (0.0, 0.0, 0.0), 0.35))
    warnings = export(material, str(tmp_path / "m.mtlx"))
    metalness, base, edge = _standard_surface(tmp_path / "m.mtlx")
    assert metalness == 1.0 and np.allclose(base, GOLD_F0, atol=1e-6)
    gap = np.abs(_materialx_metal_fresnel(base, edge, np.cos(ANGLES)) - _schlick(GOLD_F0, np.cos(ANGLES)))
    assert gap.max() < 0.03 and gap[1].max() < 0.005, gap.round(4)
    assert any("clamps the metal's reflectivity to 0.99" in w for w in warnings), warnings
    assert validate_materialx((tmp_path / "m.mtlx").read_text())[0]


def test_a_schlick_metal_exports_to_roughconductor_as_the_conductor_nearest_its_curve(tmp_path):
    """--mitsuba-bsdf rough wrote a Schlick metal as roughconductor with material "none" and
    specular_reflectance = F0: a constant Fresnel, gold's blue 0.29 at 80 degrees where Schlick's
    is 0.56. Now it has the eta, k whose exact curve (Mitsuba's own fresnel_conductor of the
    written values) follows Schlick's within 0.03 at every angle (0.025 in blue towards 85
    degrees), green within 0.005 and copper's F0 within 0.01. A specular-workflow F0 past index 3
    is the same metal in principled (metallic 1, base_color = F0), where it was a dielectric of
    the mean F0's index."""
    import xml.etree.ElementTree as ET

    import mitsuba as mi
    mi.set_variant("scalar_rgb")
    for f0, tolerance in ((GOLD_F0, 0.03), (np.array([0.955, 0.638, 0.538]), 0.01)):
        export(Material.metallic_workflow(f0, 1.0, 0.35), str(tmp_path / "m.xml"), mitsuba_bsdf="rough", force=True)
        values = {e.get("name"): e.get("value") for e in ET.parse(tmp_path / "m.xml").getroot()}
        eta, k = (np.array([float(v) for v in values[name].split(",")]) for name in ("eta", "k"))
        theirs = np.array([[mi.fresnel_conductor(float(c), mi.Complex2f(e, kk)) for c in np.cos(ANGLES)]
                           for e, kk in zip(eta, k)])
        gap = np.abs(theirs - _schlick(f0, np.cos(ANGLES)))
        assert gap.max() < tolerance and gap[1].max() < 0.005, gap.round(4)
        assert mi.load_file(str(tmp_path / "m.xml")) is not None
    d = mitsuba_dict(Material.specular_workflow(GOLD_F0, (0.0, 0.0, 0.0), 0.35))
    assert d["metallic"] == 1.0 and np.allclose(d["base_color"]["value"], GOLD_F0)


@pytest.mark.parametrize("roughness, f0", [(0.9, 0.04), (0.65, 0.075)])
def test_roughplastic_export_says_how_far_mitsubas_diffuse_is_from_pbrfits(roughness, f0):
    """roughplastic's diffuse adds internal scattering, 1/eta^2 and a rough interface's
    transmittance: Mitsuba renders diffuse_reflectance 0.5 at 0.46x pbrfit's head-on at
    roughness 0.9. The export said nothing; its warning now gives the ratio, which Mitsuba's own
    eval confirms within 0.005 at a measured point (rounding to two digits) and 0.03 between them
    (interpolated linearly in roughness and index: 0.016 off at roughness 0.65, index 1.75)."""
    import re

    import mitsuba as mi
    mi.set_variant("scalar_rgb")
    material = Material.specular_workflow((f0,) * 3, (0.5,) * 3, roughness)
    warnings = []
    d = mitsuba_dict(material, "rough", warnings)
    said = next(w for w in warnings if w.startswith("roughplastic's diffuse is not pbrfit's"))
    head_on, at_60 = (float(x) for x in re.search(r"it is ([\d.]+)x pbrfit's head-on and ([\d.]+)x", said).groups())
    bsdf = mi.load_dict({**d, "specular_reflectance": {"type": "rgb", "value": [0.0, 0.0, 0.0]}})
    tolerance = 0.005 if roughness == 0.9 else 0.03
    for theta, phi, stated in ((0.0, 0.0, head_on), (60.0, 90.0, at_60)):
        t, p = np.radians(theta), np.radians(phi)
        wi = np.array([np.sin(t), 0.0, np.cos(t)])
        wo = np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])
        si = mi.SurfaceInteraction3f()
        si.wi, si.sh_frame = mi.Vector3f(*wi), mi.Frame3f(mi.Normal3f(0, 0, 1))
        theirs = bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(*wo))[0]
        h = (wi + wo) / np.linalg.norm(wi + wo)
        ours = 0.5 / np.pi * (1 - f0) * (1 - (1 - h @ wi) ** 5) * wo[2]
        assert theirs / ours == pytest.approx(stated, abs=tolerance), (theta, theirs / ours, said)


def test_a_partly_metallic_fit_is_said_to_mix_otherwise_and_what_rough_drops():
    """pbrfit weighs a partly metallic fit's diffuse by (1 - F(mixed F0))(1 - metallic);
    principled and standard_surface mix a metal and a dielectric linearly (principled measured
    1.10x head-on, 1.53x in red off the highlight at metallic 0.5), and --mitsuba-bsdf rough
    made metallic 0.5 a roughconductor, dropping the diffuse albedo (1 - metallic) = (0.45, 0.3,
    0.1) without saying so. Each export now says it."""
    from pbrfit.exports import materialx_document
    half = Material.metallic_workflow((0.9, 0.6, 0.2), 0.5, 0.5)
    said = {}
    for name, write in (("principled", lambda w: mitsuba_dict(half, "principled", w)),
                        ("rough", lambda w: mitsuba_dict(half, "rough", w)),
                        ("materialx", lambda w: materialx_document(half, warnings=w))):
        said[name] = []
        write(said[name])
    assert any("principled BSDF blends a metal and a dielectric by metallic 0.500" in w and "1.10x head-on" in w
               for w in said["principled"]), said
    assert any("metallic 0.500 exported as 1: its diffuse albedo (1 - metallic) (0.45, 0.3, 0.1) is lost" in w
               for w in said["rough"]), said
    assert any("standard_surface mixes a metal and a dielectric linearly by metalness 0.500" in w
               and "also tints the dielectric's reflection" in w for w in said["materialx"]), said


def test_gltf_export_says_the_specular_extension_weighs_the_diffuse_by_the_largest_channel(tmp_path):
    """KHR_materials_specular's fresnel_mix weighs the diffuse base by 1 - max_value(F): the
    written F0 (0.02, 0.05, 0.10) is exact, but red's diffuse head-on is 0.90 of its colour where
    pbrfit's is 0.98. The export said nothing (and the README said it reproduced the fit
    exactly); its warning gives the extension's weight from the written file's values."""
    import pygltflib

    warnings = export(Material.specular_workflow((0.02, 0.05, 0.10), (0.5, 0.5, 0.5), 0.5), str(tmp_path / "s.gltf"))
    ext = pygltflib.GLTF2().load(str(tmp_path / "s.gltf")).materials[0].extensions
    f0 = C.ior_to_f0(ext["KHR_materials_ior"]["ior"]) * np.array(ext["KHR_materials_specular"]["specularColorFactor"])
    weight = 1.0 - np.minimum(f0, 1.0).max()
    assert weight == pytest.approx(0.90, abs=1e-9)
    assert any(f"scales it by {weight:.3f} in every channel where pbrfit's scales it by (0.98, 0.95, 0.9)" in w
               for w in warnings), warnings
