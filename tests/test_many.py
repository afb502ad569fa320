"""``pbrfit fit`` of several inputs: one JSON line each in --jsonl, globs, failures that do not
stop the others, --resume after a torn line or a real Ctrl-C, --strict, a --help that does not
import JAX, and the persistent compilation cache. Every test that runs main() points
PBRFIT_CACHE_DIR at a temporary folder, so the user's cache is never touched."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import pbrfit
from pbrfit import Material
from pbrfit.aot import cache_dir
from pbrfit.cli import main
from pbrfit.synthetic import add_noise

GOLD_F0 = (1.0, 0.71, 0.29)


def write_gold(path, scene, roughness, force=False):
    pbrfit.write_image(path, pbrfit.render(Material.from_table("gold", roughness), scene), force=force)
    return str(path)


@pytest.fixture(scope="module")
def files(tmp_path_factory, small_scene):
    """The scene JSON, and gold spheres of six roughnesses (so that a result on the wrong line
    shows): {"scene": path, "six": [paths], "roughness": {path: truth}}."""
    root = tmp_path_factory.mktemp("many")
    scene = root / "scene.json"
    scene.write_text(json.dumps(small_scene.to_dict()))
    six = [write_gold(root / f"gold_{i}.exr", small_scene, r)
           for i, r in enumerate((0.35, 0.4, 0.45, 0.5, 0.55, 0.6))]
    return {"scene": str(scene), "six": six,
            "roughness": dict(zip(six, (0.35, 0.4, 0.45, 0.5, 0.55, 0.6)))}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PBRFIT_CACHE_DIR", str(tmp_path / "jax-cache"))


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def records(path):
    """The JSON lines of ``path``, each checked to be a complete line."""
    text = Path(path).read_text()
    assert text == "" or text.endswith("\n"), "the last line is torn"
    return [json.loads(line) for line in text.splitlines()]


def test_several_inputs_with_a_glob_and_a_broken_file(tmp_path, capsys, small_scene, files, cache):
    shots = tmp_path / "shots"
    shots.mkdir()
    glob_matches = [write_gold(shots / "a_1.exr", small_scene, 0.35),
                    write_gold(shots / "a_2.exr", small_scene, 0.5)]
    single = write_gold(shots / "b.exr", small_scene, 0.45)
    broken = shots / "broken.exr"
    broken.write_bytes(b"junk")
    truth = {glob_matches[0]: 0.35, glob_matches[1]: 0.5, single: 0.45}
    out = tmp_path / "results.jsonl"
    argv = ["fit", str(shots / "a_*.exr"), single, broken, "--scene", files["scene"]]

    code, stdout, err = run(capsys, *argv, "--jsonl", out)
    assert code == 2                       # one input failed: bad input wins over the others
    assert f"pbrfit: 3 converged, 0 poor fits, 0 not converged, 1 failed, of 4 inputs -> {out}" in err.splitlines()
    lines = records(out)
    assert sorted(r["input"] for r in lines) == sorted([*truth, str(broken)])
    for r in lines:
        if r["input"] == str(broken):
            assert r["status"] == "failed" and r["converged"] is False
            assert r["error"] == (f"image file {broken} is not an EXR file (it does not start with the EXR "
                                  "signature); export the image again as EXR")
        else:
            assert r["status"] == "converged" and r["converged"] is True
            assert np.allclose(r["f0"], GOLD_F0, atol=2e-3)
            assert r["roughness"] == pytest.approx(truth[r["input"]], abs=2e-3)  # its own result

    # without --jsonl the same lines go to standard output
    code, stdout, _ = run(capsys, *argv)
    assert code == 2
    assert sorted(json.loads(line)["input"] for line in stdout.splitlines()) == sorted([*truth, str(broken)])


def test_each_failed_input_is_named_with_its_reason_as_it_fails(tmp_path, capsys, files, cache):
    """With several inputs, standard error had only the count ("2 failed"): the reasons were in
    the --jsonl file alone. Each failure is now one line, its input and its reason."""
    broken = [tmp_path / "a.exr", tmp_path / "b.exr"]
    for path in broken:
        path.write_bytes(b"junk")
    out = tmp_path / "out.jsonl"
    code, stdout, err = run(capsys, "fit", *broken, "--scene", files["scene"], "--jsonl", out)
    assert (code, stdout) == (2, "")
    assert err.splitlines() == [
        *(f"pbrfit: failed: {path}: image file {path} is not an EXR file (it does not start with the EXR "
          "signature); export the image again as EXR" for path in broken),
        f"pbrfit: 0 converged, 0 poor fits, 0 not converged, 2 failed, of 2 inputs -> {out}"]
    assert [r["status"] for r in records(out)] == ["failed", "failed"]


def test_a_glob_that_matches_nothing(tmp_path, capsys, files, cache):
    pattern = str(tmp_path / "nothing_*.exr")
    code, _, err = run(capsys, "fit", files["six"][0], pattern, "--scene", files["scene"],
                       "--jsonl", tmp_path / "out.jsonl")
    assert code == 2
    assert err == f"pbrfit: error: no file matches {pattern}; check the pattern\n"
    assert not (tmp_path / "out.jsonl").exists()


def test_refusals_before_any_work(tmp_path, capsys, files, cache):
    two = files["six"][:2]
    existing = tmp_path / "existing.jsonl"
    existing.write_bytes(b'{"input": "x.exr", "status": "converged"}\n')
    before = existing.read_bytes()
    code, _, err = run(capsys, "fit", *two, "--scene", files["scene"], "--jsonl", existing)
    assert code == 2
    assert err == (f"pbrfit: error: {existing} already exists; pass --resume to continue it or --force to "
                   "start it again\n")
    assert existing.read_bytes() == before

    missing = tmp_path / "missing.jsonl"
    code, _, err = run(capsys, "fit", *two, "--scene", files["scene"], "--jsonl", missing, "--resume")
    assert code == 2
    assert err == f"pbrfit: error: --resume: {missing} does not exist yet; drop --resume to start it\n"
    assert not missing.exists()

    code, out, err = run(capsys, "fit", *two, "--scene", files["scene"], "--resume")
    assert (code, out) == (2, "")
    assert err == "pbrfit: error: --resume continues a --jsonl file of several inputs; pass --jsonl FILE\n"

    for flag, value in (("--json", "r.json"), ("--plot", "r.png"), ("--export", "r.gltf")):
        code, _, err = run(capsys, "fit", *two, "--scene", files["scene"], flag, tmp_path / value)
        assert code == 2
        also = " (or --jsonl -, standard output)" if flag == "--json" else ""
        assert err == (f"pbrfit: error: {flag} writes one input's result; with several inputs "
                       f"use --jsonl FILE{also}\n")
        assert not (tmp_path / value).exists()

    # a bad scene is reported before --jsonl is created, so that the corrected command runs
    out = tmp_path / "out.jsonl"
    code, _, err = run(capsys, "fit", *two, "--scene", tmp_path / "nope.json", "--jsonl", out)
    assert code == 2
    assert err == f"pbrfit: error: scene file {tmp_path / 'nope.json'} does not exist; check the path\n"
    assert not out.exists()
    code, _, err = run(capsys, "fit", *two, "--scene", files["scene"], "--model", "foo", "--jsonl", out)
    assert code == 2
    assert err == ("pbrfit: error: unknown model 'foo'; choose one of metallic, specular or auto (datasets: the "
                   "better of both on held-out images)\n")
    assert not out.exists()


def test_resume_after_a_torn_line(tmp_path, capsys, files, cache):
    four = files["six"][:4]
    out = tmp_path / "results.jsonl"
    code, _, _ = run(capsys, "fit", *four, "--scene", files["scene"], "--jsonl", out, "--batch", "2")
    assert code == 0
    lines = out.read_text().splitlines(keepends=True)
    assert len(lines) == 4
    out.write_text(lines[0] + lines[1] + lines[2][:len(lines[2]) // 2])   # killed while writing

    code, _, err = run(capsys, "fit", *four, "--scene", files["scene"], "--jsonl", out, "--resume")
    assert code == 0
    assert f"pbrfit: resuming {out}: 2 inputs already fitted, 2 to go" in err.splitlines()
    after = out.read_text().splitlines(keepends=True)
    assert len(after) == 4 and after[:2] == lines[:2]
    got = records(out)
    assert sorted(r["input"] for r in got) == sorted(four)
    assert all(r["status"] == "converged" for r in got)



def test_resume_knows_an_input_however_its_path_is_written(tmp_path, capsys, files, cache, monkeypatch):
    """The same files named as ./x, from their own folder, or twice on one command line: resumed,
    each is already fitted (it was fitted again and its line appended: 12 lines for 4 images);
    named twice in one run, it is fitted once. Each line records the file it fitted."""
    two = files["six"][:2]
    out = tmp_path / "results.jsonl"
    assert run(capsys, "fit", *two, two[0], "--scene", files["scene"], "--jsonl", out)[0] == 0
    assert [r["input"] for r in records(out)] == two
    assert [r["input_file"] for r in records(out)] == [os.path.realpath(p) for p in two]
    folder = os.path.dirname(two[0])
    monkeypatch.chdir(folder)
    for names in ([os.path.join(".", os.path.basename(p)) for p in two], [os.path.basename(p) for p in two]):
        code, _, err = run(capsys, "fit", *names, "--scene", files["scene"], "--jsonl", out, "--resume")
        assert code == 0 and f"pbrfit: resuming {out}: 2 inputs already fitted, 0 to go" in err.splitlines(), err
    assert len(records(out)) == 2


@pytest.mark.parametrize("text", ["garbage\n", "garbage", '{"results": [1, 2, 3]}'],
                         ids=["a complete line", "no newline", "JSON, not a result"])
def test_resume_refuses_a_file_that_is_not_pbrfits(tmp_path, capsys, files, text):
    """Only the start of a result line, cut short before its newline, is a torn line: any other
    line that is not a result (a complete one, or JSON of another kind) means the file is not a
    --jsonl of pbrfit, and --resume leaves it as it is (it had emptied one-line files)."""
    out = tmp_path / "notes.jsonl"
    out.write_text(text)
    code, _, err = run(capsys, "fit", *files["six"][:2], "--scene", files["scene"], "--jsonl", out, "--resume")
    assert code == 2 and err == (f"pbrfit: error: {out} line 1 is not a pbrfit result line; pass another --jsonl "
                                 "file or --force to start it again\n")
    assert out.read_text() == text

# Run as ``python -m pbrfit.cli`` does (runpy, as __main__), held after its first batches until the
# Ctrl-C comes: unheld, the four fits left after the second line take ~0.1 s and would race it (a
# sleep after each batch, as before, raced it on a slow machine instead).
_HELD_CLI = textwrap.dedent("""\
    import importlib, runpy, signal, sys, time
    # Ctrl-C raises KeyboardInterrupt even when the tests run as a background job (a shell
    # starts those with SIGINT ignored, and children inherit that)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    import pbrfit.fitting as fit
    real, done, hold = fit.fit_batch, [0], int(sys.argv[1])
    def held(*args, **kwargs):
        results = real(*args, **kwargs)
        done[0] += 1
        while done[0] > hold:       # its lines written, it waits for the Ctrl-C: no race with a clock
            time.sleep(0.01)
        return results
    fit.fit_batch = held
    sys.argv = ["pbrfit", *sys.argv[2:]]
    runpy.run_module("pbrfit.cli", run_name="__main__", alter_sys=True)
""")


def _held_run(argv, env, batch, hold):
    """``pbrfit`` in its own process, held after its first ``hold`` batches (their lines written,
    before it returns the next batch's) until it is interrupted."""
    return subprocess.Popen([sys.executable, "-c", _HELD_CLI, str(hold), *argv, "--batch", str(batch)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_lines(proc, out, n, seconds=300):
    """Until ``out`` holds ``n`` lines, while ``proc`` still runs."""
    deadline = time.monotonic() + seconds
    while not (out.exists() and out.read_text().count("\n") >= n):
        assert proc.poll() is None, f"pbrfit ended before it was interrupted: {proc.communicate()}"
        assert time.monotonic() < deadline, f"no {n} lines within {seconds} s"
        time.sleep(0.01)


def test_ctrl_c_keeps_finished_lines_and_resume_completes(tmp_path, capsys, files, monkeypatch):
    six, out = files["six"], tmp_path / "results.jsonl"
    env = {**os.environ, "PBRFIT_CACHE_DIR": str(tmp_path / "jax-cache")}
    argv = ["fit", *six, "--scene", files["scene"], "--jsonl", str(out)]
    proc = _held_run(argv, env, batch=1, hold=2)
    try:
        _wait_for_lines(proc, out, 2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "pbrfit: interrupted" in err.splitlines()
    before = out.read_text()
    done = records(out)                     # every line is complete JSON
    assert 2 <= len(done) < 6

    monkeypatch.setenv("PBRFIT_CACHE_DIR", str(tmp_path / "jax-cache"))
    code, _, err = run(capsys, *argv, "--resume")
    assert code == 0
    assert (f"pbrfit: resuming {out}: {len(done)} inputs already fitted, {6 - len(done)} to go"
            in err.splitlines())
    assert out.read_text().startswith(before)
    final = records(out)
    assert sorted(r["input"] for r in final) == sorted(six)
    for r in final:
        assert r["status"] == "converged"
        assert r["roughness"] == pytest.approx(files["roughness"][r["input"]], abs=2e-3)


def test_strict_fails_a_converged_fit_that_is_not_identifiable(tmp_path, capsys, small_scene, files, cache):
    """A clean image of gold with its lights known is identifiable (its parameters correlate,
    but each is pinned to float rounding); under an unknown exposure only exposure x F0 is seen."""
    gold = write_gold(tmp_path / "gold.exr", small_scene, 0.3)
    result = pbrfit.fit(pbrfit.read_image(gold), small_scene)
    assert result.converged and result.identifiable and result.warnings == ()
    code, _, err = run(capsys, "fit", gold, "--scene", files["scene"], "--strict")
    assert code == 0

    result = pbrfit.fit(add_noise(pbrfit.read_image(gold).pixels, 0.01, 1), small_scene, scale="exposure")
    assert result.converged and not result.identifiable
    assert any("trade off" in w and "exposure" in w for w in result.warnings), result.warnings
    noisy = tmp_path / "noisy.exr"
    pbrfit.write_image(noisy, add_noise(pbrfit.read_image(gold).pixels, 0.01, 1))
    code, _, err = run(capsys, "fit", str(noisy), "--scene", files["scene"], "--scale", "exposure")
    assert code == 0
    code, _, err = run(capsys, "fit", str(noisy), "--scene", files["scene"], "--scale", "exposure", "--strict")
    assert code == 3
    assert "--strict: the fit converged but not every parameter is identifiable" in err


def test_help_does_not_import_jax():
    script = textwrap.dedent("""\
        import argparse, contextlib, io, sys
        import pbrfit.cli as c
        parser = c.build_parser()
        parser.format_help()
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        for name, p in sub.choices.items():
            p.format_help()
        for argv in (["--help"], ["fit", "--help"]):
            with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
                c.main(argv)
        print(sorted(sub.choices))
        print(sorted(m for m in sys.modules if m == "jax" or m.startswith("jax.")))
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True,
                         env={**os.environ, "PBRFIT_CACHE_DIR": "off"}).stdout.splitlines()
    assert "'fit'" in out[0] and "'render'" in out[0]
    assert out[1] == "[]"


def test_the_compiled_solver_is_cached(tmp_path, small_scene, files):
    gold = write_gold(tmp_path / "gold.exr", small_scene, 0.35)
    folder = tmp_path / "c"
    # a fresh process: in this one, JAX has compiled the solver already and set up its cache once
    subprocess.run([sys.executable, "-m", "pbrfit.cli", "fit", gold, "--scene", files["scene"]],
                   env={**os.environ, "PBRFIT_CACHE_DIR": str(folder)}, check=True, capture_output=True)
    assert folder.is_dir() and any(folder.iterdir())


def test_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("PBRFIT_CACHE_DIR", str(tmp_path / "c"))
    assert cache_dir() == str(tmp_path / "c")
    for off in ("off", "OFF", ""):
        monkeypatch.setenv("PBRFIT_CACHE_DIR", off)
        assert cache_dir() is None
    monkeypatch.delenv("PBRFIT_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == os.path.join(str(tmp_path / "xdg"), "pbrfit", "jax")


def test_several_gold_03_converge_like_one(tmp_path, capsys, small_scene, files, cache):
    """fit_batch once stopped at max_steps (256) here, where fit() of one image took 4 steps."""
    two = [write_gold(tmp_path / f"g{i}.exr", small_scene, 0.3) for i in range(2)]
    code, _, err = run(capsys, "fit", *two, "--scene", files["scene"], "--jsonl", tmp_path / "o.jsonl")
    assert "pbrfit: 2 converged, 0 poor fits, 0 not converged, 0 failed" in err
    assert code == 0


def test_a_second_writer_of_the_same_jsonl_is_refused(tmp_path, capsys, files, cache):
    """While one run holds a --jsonl file (its advisory lock), another run on it fails at once
    with one line and leaves the file as it was."""
    from pbrfit.cli.jsonl import ResultLog
    out = tmp_path / "shared.jsonl"
    first = ResultLog(str(out), resume=False, force=False)
    try:
        first.write("x.exr", {"status": "converged"})
        before = out.read_text()
        for extra in (["--force"], ["--resume"]):
            code, _, err = run(capsys, "fit", *files["six"][:2], "--scene", files["scene"], "--jsonl", out, *extra)
            assert code == 2 and err == (f"pbrfit: error: {out} is being written by another pbrfit (it holds the "
                                         "file's lock); wait for it to finish, or write to another --jsonl file\n")
            assert out.read_text() == before
    finally:
        first.close()


def test_resume_tries_failed_inputs_again_unless_skip_failed(tmp_path, capsys, small_scene, files, cache):
    late = tmp_path / "late.exr"
    late.write_bytes(b"not yet an image")
    argv = ["fit", files["six"][0], str(late), "--scene", files["scene"], "--jsonl", tmp_path / "r.jsonl"]
    def status():
        return {r["input"]: r["status"] for r in records(tmp_path / "r.jsonl")}
    code, _, _ = run(capsys, *argv)
    assert code == 2 and status() == {files["six"][0]: "converged", str(late): "failed"}
    write_gold(late, small_scene, 0.5, force=True)          # the input is repaired
    code, _, err = run(capsys, *argv, "--resume", "--skip-failed")
    assert code == 0 and status() == {files["six"][0]: "converged", str(late): "failed"}
    code, _, err = run(capsys, *argv, "--resume")
    assert code == 0 and "(1 that had failed are tried again)" in err
    lines = records(tmp_path / "r.jsonl")
    assert sorted(r["input"] for r in lines) == sorted([files["six"][0], str(late)])   # each exactly once
    assert all(r["status"] == "converged" for r in lines)


def test_resume_without_a_failed_input_keeps_its_line(tmp_path, capsys, files, cache):
    """A failed input left off the resumed command is not tried again: its line stays, and the
    run does not say it is retried."""
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"not an image")
    out = tmp_path / "r.jsonl"
    code, _, _ = run(capsys, "fit", files["six"][0], bad, "--scene", files["scene"], "--jsonl", out)
    assert code == 2
    code, _, err = run(capsys, "fit", files["six"][0], "--scene", files["scene"], "--jsonl", out, "--resume")
    assert code == 0 and "1 inputs already fitted, 0 to go\n" in err and "tried again" not in err
    assert {r["input"]: r["status"] for r in records(out)} == {files["six"][0]: "converged", str(bad): "failed"}


def test_resume_refuses_a_file_fitted_with_other_options(tmp_path, capsys, files, cache):
    """Each line records the options that change a result; --resume with others is refused,
    naming the option, and leaves the file as it was (it resumed and mixed the two models'
    results in one file). The same options, written another way (the scene by another path),
    resume."""
    out = tmp_path / "r.jsonl"
    two, four = files["six"][:2], files["six"][:4]
    code, _, _ = run(capsys, "fit", *two, "--scene", files["scene"], "--jsonl", out)
    assert code == 0
    before = out.read_text()
    assert records(out)[0]["fit_options"]["scene"] == os.path.realpath(files["scene"])
    for extra, said in ((["--model", "specular"], "no --model, this run with --model specular"),
                        (["--loss", "huber"], "no --loss, this run with --loss huber"),
                        (["--max-steps", "9"], "--max-steps 256, this run with --max-steps 9")):
        code, _, err = run(capsys, "fit", *four, "--scene", files["scene"], "--jsonl", out, "--resume", *extra)
        assert code == 2
        assert err == (f"pbrfit: error: --resume: {out} line 1 was fitted with {said}; resume with the options it "
                       "was fitted with, or pass --force to start it again\n")
        assert out.read_text() == before
    other = tmp_path / "same_scene.json"
    os.symlink(files["scene"], other)
    code, _, err = run(capsys, "fit", *four, "--scene", other, "--jsonl", out, "--resume")
    assert code == 0 and "2 inputs already fitted, 2 to go" in err
    assert len(records(out)) == 4


def test_stress_two_processes_200_inputs_interrupted_and_resumed(tmp_path, capsys, monkeypatch):
    """200 inputs: a second process on the same --jsonl is refused while the first writes, the
    first is interrupted (a real SIGINT) and resumed: every input appears exactly once, every
    line is whole, every result is on its own input's line (the roughness tells them apart)."""
    from pbrfit import default_scene
    scene = default_scene(16)
    (tmp_path / "scene.json").write_text(json.dumps(scene.to_dict()))
    truth = {write_gold(tmp_path / f"g{i:03d}.exr", scene, r): r for i, r in enumerate(np.linspace(0.3, 0.7, 200))}
    out = tmp_path / "results.jsonl"
    env = {**os.environ, "PBRFIT_CACHE_DIR": str(tmp_path / "jax-cache")}
    argv = ["fit", *truth, "--scene", str(tmp_path / "scene.json"), "--jsonl", str(out)]
    first = _held_run(argv, env, batch=8, hold=2)
    try:
        _wait_for_lines(first, out, 16)
        second = subprocess.run([sys.executable, "-m", "pbrfit.cli", *argv, "--resume"], env=env,
                                capture_output=True, text=True, timeout=120)
        assert second.returncode == 2 and "is being written by another pbrfit" in second.stderr
        assert first.poll() is None, "the first run ended before it could be interrupted"
        first.send_signal(signal.SIGINT)
        _, err = first.communicate(timeout=60)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 130, err
    done = records(out)
    assert 16 <= len(done) < 200 and len({r["input"] for r in done}) == len(done)

    monkeypatch.setenv("PBRFIT_CACHE_DIR", str(tmp_path / "jax-cache"))
    code, _, err = run(capsys, *argv, "--resume")
    assert code == 0, err
    final = records(out)
    assert sorted(r["input"] for r in final) == sorted(truth)          # each exactly once
    for r in final:
        assert r["status"] == "converged" and r["roughness"] == pytest.approx(truth[r["input"]], abs=2e-3)
