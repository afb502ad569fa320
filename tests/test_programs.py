"""Programs kept between runs (pbrfit.aot): a warm ``pbrfit fit`` neither traces the solver
nor imports its libraries (it loads XLA's compiled executables), and gives the answer a traced
one gives."""

import contextlib
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from pbrfit import Material, default_scene, fit, render, write_image
from pbrfit.aot import PROGRAM_SUFFIX
from pbrfit.geometry import Incidence

_RUN = """
import json, sys
from pbrfit.cli import main
code = main(["fit", sys.argv[1], "--scene", sys.argv[2], "--json", sys.argv[3]])
print(json.dumps([code, sorted(m for m in ("optimistix", "equinox", "colour") if m in sys.modules)]))
"""


def test_a_warm_process_runs_kept_programs_without_the_solver_libraries(tmp_path, small_scene):
    image, scene = tmp_path / "gold.exr", tmp_path / "scene.json"
    write_image(image, render(Material.from_table("gold", 0.35), small_scene))
    scene.write_text(json.dumps(small_scene.to_dict()))
    env = {**os.environ, "PBRFIT_CACHE_DIR": str(tmp_path / "cache")}
    runs = []
    for i in range(4):
        if i == 2:      # a new pbrfit: its programs' keys are new, JAX's compilation cache is still full
            shutil.rmtree(tmp_path / "cache" / "programs")
        out = tmp_path / f"r{i}.json"
        proc = subprocess.run([sys.executable, "-c", _RUN, str(image), str(scene), str(out)], env=env,
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        runs.append((json.loads(proc.stdout.splitlines()[-1]), json.loads(out.read_text()) if out.exists() else None))
    (code0, imported0), first = runs[0]
    (code1, imported1), second = runs[1]
    assert code0 == code1 == 0
    assert "optimistix" in imported0            # the first run traced the solver
    assert imported1 == []                      # the second ran what the first kept
    assert any(p.suffix == PROGRAM_SUFFIX for p in (tmp_path / "cache" / "programs").iterdir())
    # programs compiled again beside a full compilation cache run too (one read from that cache
    # and kept lacked some of its functions: the next process failed)
    assert [code for (code, _), _ in runs[2:]] == [0, 0] and runs[3][0][1] == []
    for key in ("albedo", "metallic", "roughness", "f0", "f0_srgb", "stderr", "iterations", "converged"):
        assert first[key] == second[key] == runs[2][1][key] == runs[3][1][key], key
    # each run wrote down the programs it ran, for the next one's prefetch (see below)
    order = (tmp_path / "cache" / "programs" / "fit.order").read_text().split()
    assert order and all((tmp_path / "cache" / "programs" / (k + PROGRAM_SUFFIX)).exists() for k in order)


def test_a_new_run_loads_the_programs_the_last_one_ran_ahead_and_gives_its_answer(tmp_path, small_scene):
    """pbrfit.aot.prefetch loads, in a background thread, the programs the last run of the
    same command ran (0.23 s of a warm fit's executables, overlapping its imports and image
    reading). Every program the fit runs comes from it, and the answer is the same; an order
    file that names other things (a path, a missing program) is passed over."""
    from pbrfit import aot as programs
    image = render(Material.from_table("copper", 0.4), small_scene)
    programs.disable()
    traced = fit(image, small_scene)
    programs.enable(str(tmp_path))
    try:
        programs.prefetch("test")                # nothing written down yet: nothing loaded ahead
        first = fit(image, small_scene)
        assert programs.remember() == 0
        order = (tmp_path / "programs" / "test.order").read_text().split()
        assert len(order) >= 2                  # start, solver (the traced fit made the scene's terms)
        (tmp_path / "programs" / "test.order").write_text("\n".join(["../../elsewhere", "0" * 40, *order]))
        programs.forget_loaded()                # as a new process would
        programs.prefetch("test")
        again = fit(image, small_scene)
        assert programs.remember() == len(order)
    finally:
        programs.disable()
    for result in (first, again):
        assert np.allclose(result.f0, traced.f0, atol=1e-6)
        assert result.material.roughness == pytest.approx(traced.material.roughness, abs=1e-6)
        assert result.iterations == traced.iterations


def test_a_damaged_program_is_compiled_again(tmp_path, small_scene):
    from pbrfit import aot as programs
    image = render(Material.metallic_workflow((0.8, 0.2, 0.1), 0.0, 0.5), small_scene)
    programs.disable()                          # (a command line run in this process enables them)
    traced = fit(image, small_scene)
    programs.enable(str(tmp_path))
    try:
        kept = fit(image, small_scene)
        files = sorted((tmp_path / "programs").glob("*" + PROGRAM_SUFFIX))
        assert len(files) >= 2      # start, solver (the scene samples and terms: kept from the traced fit)
        for f in files:
            f.write_bytes(b"not a program")
        programs.forget_loaded()                # as a new process would
        again = fit(image, small_scene)
    finally:
        programs.disable()
    import pickle

    from jax.experimental import serialize_executable
    for f in files:                             # rewritten whole
        blob, in_tree, out_tree, _ = pickle.loads(f.read_bytes())
        serialize_executable.deserialize_and_load(blob, in_tree, out_tree)
    for result in (kept, again):
        assert np.allclose(result.f0, traced.f0, atol=1e-6)
        assert result.material.roughness == pytest.approx(traced.material.roughness, abs=1e-6)
        assert result.iterations == traced.iterations


@pytest.mark.parametrize("material", [
    Material.from_table("gold", 0.35),
    Material.specular_workflow((0.9, 0.9, 0.9), (0, 0, 0), 0.3, f82_tint=(0.8, 0.8, 0.8)),
    Material.conductor((0.18, 0.42, 1.37), (3.4, 2.35, 1.77), 0.4)])
def test_a_kept_render_is_the_traced_one_for_every_fresnel_curve(tmp_path, small_scene, material):
    """The kept renderer takes the Fresnel curve's parameters as data (a keyword argument
    once slipped out of the kept program's signature, and every render failed)."""
    from pbrfit import aot as programs
    programs.disable()
    traced = render(material, small_scene)
    programs.enable(str(tmp_path))
    try:
        kept = render(material, small_scene)
    finally:
        programs.disable()
    np.testing.assert_allclose(kept, traced, rtol=0, atol=1e-6 * traced.max())


def test_another_image_size_runs_the_programs_already_compiled():
    """A fit's samples are padded to one of eight sizes per octave (pbrfit.aot.padded_size), so
    an image of another size, whose sphere covers another number of pixels in the same size,
    compiles nothing (a new size cost a user seconds of compilation per image: 5.5 s at 256x256
    on a 2-core CPU) and is fitted as well as the first."""
    import jax

    from pbrfit import default_scene
    from pbrfit.aot import padded_size
    from pbrfit.geometry import pixel_geometry

    def bucket(width):
        n = int(pixel_geometry(default_scene(width)).mask.sum())
        return n, padded_size(n + 1)

    n64, size = bucket(64)
    width = next(w for w in range(63, 40, -1) if bucket(w)[1] == size and bucket(w)[0] != n64)
    truth = Material.from_table("copper", 0.3)
    images = {w: render(truth, default_scene(w)) for w in (64, width)}
    compiled = []

    def listen(event, seconds, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            compiled.append(seconds)
    first = fit(images[64], default_scene(64))
    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        second = fit(images[width], default_scene(width))
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert second.n_pixels != first.n_pixels
    assert compiled == []
    # float32 rounding of a noise-free 64x64 fit: F0 within 1e-4 of the truth for both
    for r in (first, second):
        assert r.converged and np.abs(np.asarray(r.material.f0) - truth.f0).max() < 1e-4


def test_padded_sizes_cost_at_most_an_eighth_more():
    """The padding rule: at least n, at most 12.5 % more (or 256), and few sizes (eight per
    octave: 1,000 to 4 million samples compile at most 97 programs per stage)."""
    from pbrfit.aot import padded_size
    ns = np.unique(np.geomspace(1, 4e6, 20000).astype(int))
    sizes = np.array([padded_size(int(n)) for n in ns])
    assert np.all(sizes >= ns) and np.all(sizes <= np.maximum(256, np.ceil(ns * 1.125)))
    assert np.all(np.diff(sizes) >= 0)
    assert len(np.unique(sizes[ns >= 1000])) <= 97


@pytest.mark.parametrize("kept_dir", [False, True])
def test_a_quick_program_compiles_without_options_an_xla_refuses(tmp_path, monkeypatch, kept_dir):
    """A program compiled quick (pbrfit.aot.jit) gives the plain program's values; an XLA that
    knows no such option (before or after jaxlib's) compiles it without them, traced or kept,
    and the options are dropped for the rest of the process."""
    import jax.numpy as jnp

    from pbrfit import aot

    def f(x, *, power):
        return jnp.cumsum(jnp.sin(x) ** power)
    x = np.linspace(0.0, 3.0, 97, dtype=np.float32)
    want = np.asarray(aot.jit(f, static_argnames=("power",))(x, power=3))
    assert np.allclose(np.asarray(aot.jit(f, quick=True, static_argnames=("power",))(x, power=3)), want,
                       rtol=1e-6, atol=1e-6)
    monkeypatch.setattr(aot, "QUICK_COMPILE", {"xla_cpu_no_such_option_anywhere": False})
    monkeypatch.setattr(aot, "_QUICK_KNOWN", [True])
    if kept_dir:
        monkeypatch.setattr(aot, "_DIR", None)
        aot.enable(str(tmp_path))
    try:
        program = aot.kept(aot.jit(f, quick=True, static_argnames=("power",)), "test.quick")
        assert aot.quick_options() is not None
        assert np.allclose(np.asarray(program(x, power=3)), want, rtol=1e-6, atol=1e-6)
        assert aot.quick_options() is None
        if kept_dir:        # compiled and kept without them
            assert any(p.suffix == PROGRAM_SUFFIX for p in (tmp_path / "programs").iterdir())
    finally:
        if kept_dir:
            aot.disable()


def test_a_fits_padded_samples_reach_its_programs_in_place(monkeypatch):
    """The host builds a fit's inputs (padded samples, a batch's stacked ones) aligned as XLA's
    CPU client needs to read them where they lie: a dense set's 19 MB of targets were copied in
    20-39 ms. The values are the samples' and the padding zeros (in memory that held garbage),
    whatever the input's alignment."""
    import jax

    from pbrfit import aot
    from pbrfit.fitting import schedule

    host_empty = aot.host_empty

    def garbage(shape, dtype):          # uninitialised memory need not be zeros: make it NaN
        out = host_empty(shape, dtype)
        out.fill(np.nan)
        return out
    monkeypatch.setattr(aot, "host_empty", garbage)
    monkeypatch.setattr(schedule, "host_empty", garbage)
    rng = np.random.default_rng(3)
    raw = rng.uniform(size=(1001 * 3 + 1,)).astype(np.float32)
    target = raw[1:].reshape(1001, 3)           # 4 bytes past NumPy's own alignment
    weight = np.ones((1001, 3), np.float32)
    cosines = [rng.uniform(size=(1001, 2)).astype(np.float32) for _ in range(5)]       # (N, L), two lights
    inc = Incidence(*cosines, radiance=rng.uniform(size=(1001, 2, 3)).astype(np.float32))
    carried = ("n_dot_v", "n_dot_l", "h_dot_v", "sin2_h")     # the terms take no n.h (Incidence)
    for lanes in (1, 3):
        t, w, padded = schedule.pad_samples([(target, weight, inc)] * lanes, 1024, lanes)
        assert t.shape == (lanes, 1024, 3) and w.shape == (lanes, 1024, 3)
        assert np.array_equal(t[:, :1001], np.broadcast_to(target, (lanes, 1001, 3)))
        assert np.array_equal(w[:, :1001], np.ones((lanes, 1001, 3)))
        assert np.array_equal(t[:, 1001:], np.zeros((lanes, 23, 3)))
        assert np.array_equal(w[:, 1001:], np.zeros((lanes, 23, 3)))
        assert padded.n_dot_h is None
        for name in carried:                            # laid out samples last, in the same copy
            got, x = getattr(padded, name), getattr(inc, name)
            assert got.shape == (lanes, 2, 1024)
            assert np.array_equal(got[:, :, :1001], np.broadcast_to(x.T, (lanes, 2, 1001)))
            assert np.array_equal(got[:, :, 1001:], np.full((lanes, 2, 23), 1.0 if name == "sin2_h" else 0.0))
        assert padded.radiance.shape == (lanes, 1024, 2, 3)
        assert np.array_equal(padded.radiance[:, :1001], np.broadcast_to(inc.radiance, (lanes, 1001, 2, 3)))
        assert np.array_equal(padded.radiance[:, 1001:], np.zeros((lanes, 23, 2, 3)))
        for x in (t, w, *(getattr(padded, name) for name in carried), padded.radiance):
            assert x.ctypes.data % aot.HOST_ALIGNMENT == 0 and x.flags.c_contiguous
            if jax.default_backend() == "cpu":      # (another device copies to its own memory)
                assert jax.device_put(x).unsafe_buffer_pointer() == x.ctypes.data


_FIRST_FIT = """
import json, jax, numpy as np
from pbrfit import Material, default_scene, fit, render
scene = default_scene(48)
image = np.asarray(render(Material.from_table("gold", 0.35), scene))
compiled = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, s, **kw: compiled.append(kw.get("fun_name")) if event.endswith("backend_compile_duration") else None)
first = fit(image, scene)
n_first = len(compiled)
fit(image, scene)
print(json.dumps([compiled, n_first, first.converged]))
"""


def test_a_processs_first_fit_compiles_three_programs_and_its_second_none():
    """What a first fit waits for is mostly compilation, program by program (the README's
    Speed): a new process's first fit compiles the shading terms, the start and the solver, and
    nothing else (an eager operation, such as indexing a device array on the host or comparing
    a constant while tracing, is a program of its own: 20-50 ms of a first call each, and a
    dispatch in every later fit); its second fit compiles nothing."""
    # (JAX's own persistent cache, if the environment turns it on, would load instead of compiling)
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["JAX_ENABLE_COMPILATION_CACHE"] = "false"
    out = subprocess.run([sys.executable, "-c", _FIRST_FIT], capture_output=True, text=True, check=True, env=env)
    compiled, n_first, converged = json.loads(out.stdout.strip().splitlines()[-1])
    assert converged
    assert n_first == 3, compiled
    assert compiled == ["jit(shading_terms_samples_last)", "jit(run)", "jit(run)"]



@contextlib.contextmanager
def compiled_programs():
    """The names of the programs XLA compiles in the ``with`` block, in order (JAX's monitoring)."""
    import jax
    names = []

    def listen(event, seconds, **kw):
        if event.endswith("backend_compile_duration"):
            names.append(kw.get("fun_name"))
    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        yield names
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)

def test_a_small_fits_quick_solver_is_compiled_for_speed_once_it_has_run_often(small_scene, monkeypatch):
    """A single fit of a few samples, its programs not kept, compiles its solver quick (XLA's
    elemental emitters: a first fit 0.3-0.5 s shorter, each 2-4 ms longer); after
    QUICK_SOLVER_CALLS calls the process compiles it for speed, once (that one program, at the
    next fit). The two programs round differently, and that is all: the same material to 1e-5
    (the solver's tolerances are 1e-4 of the cost), the same standard errors to 1e-3 of each,
    as many steps. (A step limit of its own, so that no other test has compiled these programs.)"""
    from pbrfit import aot
    from pbrfit.fitting import schedule

    noisy = render(Material.from_table("copper", 0.3), small_scene)
    noisy = noisy + np.random.default_rng(3).normal(0, 0.01, noisy.shape).astype(noisy.dtype)
    aot.disable()                   # (a command line run in this process keeps programs: never quick)

    def fitted():
        return fit(noisy, small_scene, max_steps=97)
    quick = fitted()
    with compiled_programs() as compiled:
        fitted()
        assert compiled == []                           # the quick program, run again
        monkeypatch.setattr(schedule, "QUICK_SOLVER_CALLS", 0)         # it has run often enough
        full = fitted()
        assert compiled == ["jit(run)"]                 # the solver, compiled for speed
        fitted()
        assert compiled == ["jit(run)"]
    for name in ("albedo", "metallic", "roughness"):
        assert np.allclose(getattr(quick.material, name), getattr(full.material, name), atol=1e-5), name
    assert quick.iterations == full.iterations
    for name, err in quick.stderr.items():
        assert np.allclose(err, full.stderr[name], rtol=1e-3, atol=1e-9), name


def test_each_quick_solver_program_counts_its_own_calls(monkeypatch):
    """The tier-up of the quick solver is counted for each program (each image size, model,
    ...), not for the process: an image size first fitted after many fits of another is compiled
    quick at its first fit and for speed once it has run often, as the first size was (before,
    the first size's calls used up the second's, which compiled slowly at once). (Step limits of
    their own, so that no other test has compiled these programs.)"""
    from pbrfit import aot
    from pbrfit.fitting import schedule

    aot.disable()                   # (a command line run in this process keeps programs: never quick)
    material = Material.from_table("copper", 0.3)
    small, other = default_scene(40), default_scene(56)
    fit(render(material, small), small, max_steps=95)       # the first size, quick (its solver called)
    image = render(material, other)
    with compiled_programs() as compiled:
        monkeypatch.setattr(schedule, "QUICK_SOLVER_CALLS", 1)      # the first size has run as often as this
        for _ in range(5):
            fit(image, other, max_steps=95)
    # the second size's start, its quick solver and (its own calls past the limit) its solver
    # compiled for speed, once each, whichever of its fits (active-set rounds) each came in
    assert compiled.count("jit(shading_terms_samples_last)") == 1
    assert compiled.count("jit(run)") == 3, compiled
