"""data_synthetic/ is what its documented command makes (to float32 rounding), and matches the table."""

import csv
import json

import numpy as np
import OpenImageIO as oiio
import pytest
from conftest import SYNTHETIC

from pbrfit import F0_TABLE, Material
from pbrfit.synthetic import ROUGHNESSES, generate, truth_files


def _codes(path):
    inp = oiio.ImageInput.open(str(path))
    data = inp.read_image(0, 0, 0, inp.spec().nchannels, inp.spec().format)
    inp.close()
    return np.asarray(data)


def test_set_has_ten_materials_at_four_roughnesses():
    files = truth_files(SYNTHETIC)
    assert len(files) == 40
    for path in files:
        truth = json.loads(open(path).read())
        m = Material.from_dict(truth["truth"])
        entry = F0_TABLE[truth["material"]]
        assert np.allclose(m.f0, entry.f0) and m.roughness in ROUGHNESSES
        assert m.model == ("metallic" if entry.metal else "specular")
        if entry.metal:
            assert m.metallic == 1.0 and m.albedo == entry.f0
        assert (SYNTHETIC / truth["exr"]).exists() and (SYNTHETIC / truth["png"]).exists()


#: How far a regenerated file may be from the committed one. XLA's float32 kernels differ between
#: CPUs (an Intel Xeon and an AMD EPYC disagreed by up to 5e-4 relative at sharp highlights while
#: GGX's peak came from n.h, where one rounding step moved it), so regeneration is exact only on the machine
#: that made the set. 2e-3 relative is below every round-trip tolerance the set is used with
#: (F0 and roughness within 2e-3 from the EXR files), and 16 codes of 65535 (2.4e-4 of white)
#: covers the PNG files, whose 1% noise is ~100 times larger.
EXR_RTOL, EXR_ATOL, PNG_CODES = 2e-3, 1e-9, 16


def test_regeneration_matches_within_float32_rounding(tmp_path):
    generate(tmp_path)
    for path in truth_files(SYNTHETIC):
        truth = json.loads(open(path).read())
        assert json.loads((tmp_path / path.split("/")[-1]).read_text()) == truth
        exr_new, exr_old = _codes(tmp_path / truth["exr"]), _codes(SYNTHETIC / truth["exr"])
        assert np.allclose(exr_new, exr_old, rtol=EXR_RTOL, atol=EXR_ATOL), truth["exr"]
        png_new, png_old = _codes(tmp_path / truth["png"]).astype(int), _codes(SYNTHETIC / truth["png"]).astype(int)
        assert np.abs(png_new - png_old).max() <= PNG_CODES, truth["png"]
    assert (tmp_path / "scene.json").read_text() == (SYNTHETIC / "scene.json").read_text()


def test_typed_table_matches_the_lectures_csv(shared_data):
    rows = {r["material"]: r for r in csv.DictReader(
        line for line in open(shared_data / "f0_reference" / "hoffman_rtr_F0_table.csv")
        if not line.startswith("#"))}
    aliases = {"plastic_low": "plastic", "glass_high": "glass_high", "aluminium": "aluminum"}
    for name, entry in F0_TABLE.items():
        row = rows[aliases.get(name, name)]
        assert entry.f0 == pytest.approx([float(row[f"lin_{c}"]) for c in "rgb"])
        assert entry.f0_srgb == pytest.approx([float(row[f"srgb_{c}"]) for c in "rgb"])
