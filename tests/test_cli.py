"""The pbrfit command line: round trips, the demo, exit codes. Every bad input's exact message
is in test_catalogue.py."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import write_json

from pbrfit import Material, default_scene, read_image, render, write_image
from pbrfit.cli import main


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    return write_json(tmp_path_factory.mktemp("scene") / "small.json", default_scene(64).to_dict())


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_help_lists_every_command():
    out = subprocess.run([sys.executable, "-m", "pbrfit.cli", "--help"], capture_output=True,
                         text=True, check=True).stdout
    for command in ("render", "fit", "demo", "table", "calibrate-lights"):
        assert command in out
    for command in ("render", "fit", "demo", "table", "calibrate-lights"):
        sub = subprocess.run([sys.executable, "-m", "pbrfit.cli", command, "--help"],
                             capture_output=True, text=True, check=True).stdout
        assert "example" in sub and f"pbrfit {command}" in sub



def test_python_m_pbrfit_runs_the_command_and_its_help_imports_no_jax(tmp_path):
    """``python -m pbrfit`` said "No module named pbrfit.__main__"; it is now the ``pbrfit``
    command, whose --help answers without importing JAX, and whose exit codes are the command's."""
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "pbrfit", "--help"], capture_output=True,
                          text=True)
    assert proc.returncode == 0 and "usage: pbrfit" in proc.stdout and "exit codes:" in proc.stdout
    imported = {line.rsplit("|", 1)[-1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")}
    assert "pbrfit.cli" in imported and not any(m == "jax" or m.startswith("jax.") for m in imported)
    proc = subprocess.run([sys.executable, "-m", "pbrfit", "fit", tmp_path / "missing.exr"], capture_output=True,
                          text=True)
    assert proc.returncode == 2
    assert proc.stderr == f"pbrfit: error: image file {tmp_path / 'missing.exr'} does not exist; check the path\n"


def test_help_states_every_exit_code_the_layouts_and_their_encodings():
    """``pbrfit --help`` listed exit codes 0, 1, 2 and 3 for a fit that did not converge, not
    3 for a poor fit nor 130 for Ctrl-C; ``fit --help`` said --encoding defaults to srgb, which
    DiLiGenT and CSE 455 folders do not (they are read as linear), and named no CSE 455 folder."""
    import argparse
    import re

    from pbrfit.cli import EXIT_INPUT, EXIT_INTERNAL, EXIT_NOT_CONVERGED, EXIT_OK, build_parser
    parser = build_parser()
    text = " ".join(parser.format_help().split())
    codes = re.search(r"exit codes: (.*)", text).group(1)
    for code in (EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_NOT_CONVERGED, 130):
        assert re.search(rf"(^|; ){code} ", codes), (code, codes)
    assert "3 the fit did not converge or is a poor fit" in codes and "130 interrupted" in codes
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    fit_help = " ".join(sub.choices["fit"].format_help().split())
    assert "a CSE 455 folder (NAME.0.EXT, NAME.1.EXT, ..., NAME.mask.EXT, lights.txt)" in fit_help
    assert ('default: a dataset JSON\'s "encoding", else the one a PNG records (cICP, or gAMA 1.0), else srgb for '
            "an image or a dataset JSON, linear for DiLiGenT and CSE 455 folders") in fit_help


def _same_render(written, rendered) -> bool:
    """The render a command wrote (a float32 EXR: written and read exactly) is the API's, to 1e-6
    of its brightest pixel: the command may run a kept program, the API a traced one, which
    another CPU may round differently."""
    return np.allclose(written, rendered, rtol=0, atol=1e-6 * float(np.max(rendered)))

def test_render_then_fit_round_trip(tmp_path, capsys, scene_file):
    exr, png, result = tmp_path / "gold.exr", tmp_path / "gold.png", tmp_path / "gold.json"
    code, out, _ = run(capsys, "render", "--material", "gold", "--roughness", "0.35",
                       "--scene", scene_file, "-o", exr)
    assert code == 0 and exr.exists()
    truth = render(Material.from_table("gold", 0.35), default_scene(64))
    assert _same_render(read_image(exr).pixels, truth)

    code, out, _ = run(capsys, "fit", exr, "--scene", scene_file, "--json", result,
                       "--plot", tmp_path / "fit.png")
    assert code == 0
    assert "roughness" in out and "f0 (sRGB)" in out and "converged" in out
    d = json.loads(result.read_text())
    assert np.allclose(d["f0"], [1.0, 0.71, 0.29], atol=2e-3)
    assert d["roughness"] == pytest.approx(0.35, abs=2e-3) and d["converged"] is True
    assert (tmp_path / "fit.png").stat().st_size > 10_000

    # dim it so that nothing clips, add 1% noise, write 16-bit sRGB, fit again
    dim = json.loads(open(scene_file).read())
    dim["camera"]["exposure"] = -3
    dim_file = write_json(tmp_path / "dim.json", dim)
    code, _, _ = run(capsys, "render", "--material", "gold", "--roughness", "0.35", "--scene", dim_file,
                     "--noise", "0.01", "--seed", "4", "-o", png)
    assert code == 0 and read_image(png).bits == 16
    code, _, _ = run(capsys, "fit", png, "--scene", dim_file, "--json", tmp_path / "png.json")
    d = json.loads((tmp_path / "png.json").read_text())
    assert np.allclose(d["f0"], [1.0, 0.71, 0.29], atol=0.02) and abs(d["roughness"] - 0.35) < 0.03


def test_render_workflow_options(tmp_path, capsys, scene_file):
    code, _, _ = run(capsys, "render", "--f0", "0.05,0.05,0.05", "--diffuse", "0.1,0.4,0.7",
                     "--roughness", "0.3", "--scene", scene_file, "-o", tmp_path / "s.exr")
    assert code == 0
    expected = render(Material.specular_workflow((0.05,) * 3, (0.1, 0.4, 0.7), 0.3), default_scene(64))
    assert _same_render(read_image(tmp_path / "s.exr").pixels, expected)
    code, _, _ = run(capsys, "fit", tmp_path / "s.exr", "--scene", scene_file, "--model", "specular",
                     "--json", tmp_path / "s.json")
    d = json.loads((tmp_path / "s.json").read_text())
    assert d["metallic"] is None and np.allclose(d["diffuse"], [0.1, 0.4, 0.7], atol=2e-3)


def test_demo_recovers_gold(tmp_path, capsys):
    code, out, _ = run(capsys, "demo", "--json", tmp_path / "demo.json")
    assert code == 0
    assert "truth" in out and "F0 (linear)" in out
    d = json.loads((tmp_path / "demo.json").read_text())
    assert np.allclose(d["f0"], [1.00, 0.71, 0.29], atol=0.01)
    assert d["roughness"] == pytest.approx(0.35, abs=0.01)


def test_console_script_exit_code_and_debug(tmp_path):
    missing = str(tmp_path / "none.exr")
    proc = subprocess.run([sys.executable, "-m", "pbrfit.cli", "fit", missing], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "pbrfit.cli", "--debug", "fit", missing],
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "Traceback" in proc.stderr and "InputError" in proc.stderr


def test_the_command_ends_at_once_with_its_output_whole(tmp_path, scene_file):
    """The command's process ends by os._exit right after main (pbrfit.cli.entry: JAX's
    teardown took 0.13-0.15 s of a warm fit): its exit code, every line it printed (a pipe, so
    block-buffered) and each file it wrote must all be there, whole."""
    exr, result, plot = tmp_path / "gold.exr", tmp_path / "gold.json", tmp_path / "fit.png"

    def command(*argv):
        return subprocess.run([sys.executable, "-m", "pbrfit.cli", *map(str, argv)], capture_output=True, text=True,
                              timeout=600)
    proc = command("render", "--material", "gold", "--roughness", "0.35", "--scene", scene_file, "-o", exr)
    assert proc.returncode == 0, proc.stderr
    assert _same_render(read_image(exr).pixels, render(Material.from_table("gold", 0.35), default_scene(64)))
    proc = command("fit", exr, "--scene", scene_file, "--json", result, "--plot", plot)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.rstrip().endswith("converged") and "f0 (sRGB)" in proc.stdout
    assert json.loads(result.read_text())["converged"] is True
    assert read_image(plot).pixels.shape[0] > 100         # the PNG decodes: written to its end
    proc = command("table", "--format", "nope")      # a usage error: one line as any other, naming the help
    assert proc.returncode == 2 and proc.stderr.splitlines() == [
        "pbrfit: error: argument --format: invalid choice: 'nope' (choose from 'md', 'csv', 'json'); "
        "see pbrfit table --help"]


def test_truncated_png_gives_exactly_one_line(tmp_path):
    # libpng prints its own complaint to the process's stderr; pbrfit's line is the only one.
    good = tmp_path / "g.png"
    write_image(good, np.full((16, 16, 3), 0.5))
    bad = tmp_path / "t.png"
    bad.write_bytes(good.read_bytes()[:-40])
    proc = subprocess.run([sys.executable, "-m", "pbrfit.cli", "fit", str(bad)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [f"pbrfit: error: cannot read image {bad} (Read error: hit end "
                                        "of file in png reader); the file may be truncated or corrupt"]


def test_outputs_are_checked_before_any_work(tmp_path, capsys, scene_file):
    good = tmp_path / "g.exr"
    write_image(good, render(Material.from_table("gold", 0.5), default_scene(64)))
    code, _, err = run(capsys, "fit", good, "--scene", scene_file, "--json", tmp_path / "r.json",
                       "--plot", tmp_path / "p.foo")
    assert code == 2 and "cannot write the figure" in err and not (tmp_path / "r.json").exists()
    code, _, err = run(capsys, "fit", good, "--scene", scene_file, "--json", tmp_path / "same.json",
                       "--export", tmp_path / "same.json")
    assert code == 2 and "both write" in err and not (tmp_path / "same.json").exists()
    code, _, err = run(capsys, "render", "--material", "gold", "--noise", "nan", "-o", tmp_path / "n.exr")
    assert code == 2 and "--noise must be a number in [0, 10]" in err and not (tmp_path / "n.exr").exists()


def test_outputs_get_the_usual_file_mode(tmp_path, capsys, scene_file):
    old = os.umask(0o022)
    try:
        code, _, _ = run(capsys, "render", "--material", "gold", "--scene", scene_file, "-o", tmp_path / "m.png")
    finally:
        os.umask(old)
    assert code == 0 and (os.stat(tmp_path / "m.png").st_mode & 0o777) == 0o644


def test_a_render_clipped_by_an_integer_file_says_so(tmp_path, scene_file, capsys):
    """Gold's highlights exceed 1.0 in the default scene: a PNG clips them (and a fit of it
    leaves them out), which the command says, with their count; an EXR keeps them silently."""
    argv = ["render", "--material", "gold", "--roughness", "0.35", "--scene", scene_file]
    image = render(Material.from_table("gold", 0.35), default_scene(64))
    over = int(np.any(image > 1.0, axis=-1).sum())
    assert over > 0
    code, _, err = run(capsys, *argv, "-o", tmp_path / "g.png")
    assert code == 0 and err == (f"pbrfit: warning: {over} pixels are brighter than 1.0 and clipped in "
                                 f"{tmp_path / 'g.png'} (its integers hold [0, 1]; a fit leaves them out); write "
                                 ".exr to keep them, or lower the scene's camera.exposure\n")
    code, _, err = run(capsys, *argv, "-o", tmp_path / "g.exr")
    assert code == 0 and err == ""


def test_a_dash_is_standard_output(tmp_path, capsys, scene_file, monkeypatch):
    """`--json -` wrote a file named `-` (and the next run refused: "- already exists"); now the
    JSON alone is on standard output, to pipe, and the report on standard error. `--jsonl -`
    streams the lines there; neither can be resumed or take several inputs' one result."""
    monkeypatch.chdir(tmp_path)
    write_image(tmp_path / "gold.exr", render(Material.from_table("gold", 0.35), default_scene(64)))
    code, out, err = run(capsys, "fit", "gold.exr", "--scene", scene_file, "--json", "-")
    assert code == 0 and not (tmp_path / "-").exists()
    data = json.loads(out)
    assert data["image"] == "gold.exr" and abs(data["roughness"] - 0.35) < 1e-4
    assert err.startswith("gold.exr: model metallic") and "roughness   0.3500" in err
    code, out, _ = run(capsys, "fit", "gold.exr", "--scene", scene_file, "--jsonl", "-")
    assert code == 0 and json.loads(out.splitlines()[0])["input"] == "gold.exr" and not (tmp_path / "-").exists()
    code, _, err = run(capsys, "fit", "gold.exr", "--scene", scene_file, "--jsonl", "-", "--resume")
    assert code == 2 and err == ("pbrfit: error: --jsonl - writes the lines to standard output, which --resume "
                                 "cannot continue; pass --jsonl FILE\n")
    write_image(tmp_path / "gold2.exr", render(Material.from_table("gold", 0.35), default_scene(64)))
    code, _, err = run(capsys, "fit", "gold.exr", "gold2.exr", "--scene", scene_file, "--json", "-")
    assert code == 2 and "--json writes one input's result; with several inputs use --jsonl FILE (or --jsonl -" in err
