"""data_synthetic/ is what its documented command makes, bit for bit, and matches the table."""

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


def test_regeneration_is_bit_for_bit(tmp_path):
    generate(tmp_path)
    for path in truth_files(SYNTHETIC):
        truth = json.loads(open(path).read())
        assert json.loads((tmp_path / path.split("/")[-1]).read_text()) == truth
        for key in ("exr", "png"):
            assert np.array_equal(_codes(tmp_path / truth[key]), _codes(SYNTHETIC / truth[key])), truth[key]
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
