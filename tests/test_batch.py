"""fit_batch: many fits in one vectorised solve, sharded over devices, in bounded chunks."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pbrfit import FitFailure, FitResult, Material, fit, fit_batch, render, write_image
from pbrfit.scene import Scene

MATERIALS = [Material.from_table("gold", 0.35), Material.metallic_workflow((0.8, 0.2, 0.1), 0.0, 0.5),
             Material.from_table("copper", 0.6), Material.metallic_workflow((0.3, 0.5, 0.9), 0.0, 0.2)]


@pytest.fixture(scope="module")
def images(small_scene):
    return [render(m, small_scene) for m in MATERIALS]


@pytest.fixture(scope="module")
def batch(images, small_scene):
    black = np.zeros_like(images[0])
    nan = images[1].copy()
    nan[32, 32, 0] = np.nan
    return fit_batch([images[0], black, images[1], nan, images[2], images[3]], small_scene)


def _f0_error(result, material):
    return float(np.max(np.abs(np.subtract(result.f0, material.f0))))


def test_bad_elements_fail_alone_with_their_message(batch):
    assert isinstance(batch[1], FitFailure) and batch[1].status == "failed"
    assert batch[1].message == ("the image is black on every usable sphere pixel: nothing to fit; check the "
                                "exposure and the lights")
    assert batch[3].message == ("the image has 1 NaN or Inf pixels; repair the image (or mask them out) "
                                "before fitting")
    assert batch[1].to_dict() == {"schema": "pbrfit.result/1", "status": "failed", "converged": False,
                                  "error": batch[1].message}


def test_batch_recovers_each_material_and_agrees_with_fit(batch, images, small_scene):
    good = [batch[0], batch[2], batch[4], batch[5]]
    for result, material, image in zip(good, MATERIALS, images):
        assert isinstance(result, FitResult) and result.converged and result.status == "converged"
        assert _f0_error(result, material) < 2e-3
        assert abs(result.material.roughness - material.roughness) < 2e-3
        single = fit(image, small_scene)
        assert np.allclose(result.f0, single.f0, atol=1e-4)
        assert abs(result.material.roughness - single.material.roughness) < 1e-4
        assert result.n_pixels == single.n_pixels
        for key in ("roughness", "metallic"):
            a, b = result.stderr[key], single.stderr[key]
            assert (a is None) == (b is None) and (a is None or abs(a - b) <= 1e-3 * max(b, 1e-6) + 1e-7)


def test_chunks_and_threads_give_the_same_results(images, small_scene):
    whole = fit_batch(images, small_scene, chunk_size=8)
    chunked = fit_batch(images, small_scene, chunk_size=3)      # 4 images: a chunk of 3 and one of 1
    one_thread = fit_batch(images, small_scene, threads=1)
    three = fit_batch(images, small_scene, threads=3)           # parts of 2, 1 and 1 images
    for a, b, c, d in zip(whole, chunked, one_thread, three):
        for other in (b, c, d):
            assert np.allclose(a.f0, other.f0, atol=1e-5)
            assert abs(a.material.roughness - other.material.roughness) < 1e-5


def test_a_slow_fit_holds_up_one_lane_and_every_fit_still_matches_fit(small_scene):
    """More fits than lanes, two of them slow (a rough metal, a sharp plastic): each lane takes
    the next fit when its own is done, and a fit continued over several solver calls ends
    where one solved in one go does."""
    from pbrfit.fitting import LANES, SEGMENT
    rng = np.random.default_rng(5)
    materials = [Material.metallic_workflow(rng.uniform(0.1, 1, 3), float(m), r)
                 for m, r in zip(rng.integers(0, 2, 10), rng.uniform(0.2, 0.9, 10))]
    materials += [Material.metallic_workflow((0.5643, 0.1570, 0.4366), 0.0, 0.1003),
                  Material.metallic_workflow((1.0, 0.4852, 0.2782), 1.0, 0.7818)]
    assert len(materials) > LANES
    images = [render(m, small_scene) for m in materials]
    out = fit_batch(images, small_scene)
    assert max(r.iterations for r in out) > 2 * SEGMENT       # some fits did continue
    for result, material, image in zip(out, materials, images):
        single = fit(image, small_scene)
        assert result.converged and single.converged
        assert np.allclose(result.f0, single.f0, atol=1e-4)
        assert abs(result.material.roughness - single.material.roughness) < 1e-4


def test_a_batch_takes_each_fits_errors_from_its_solver_or_else_its_jacobian(small_scene, monkeypatch):
    """Each fit of a batch takes its standard errors' J^T J from its solver's last call or,
    where float32 sums will not do (here 2 of 12 noisy fits), from its Jacobian, made for those
    fits only; either way the errors equal those of the Jacobian's float64 products (every fit
    sent that way) to 1e-3 of each (over 143 such fits they differ by 7e-5 at most), and equal
    fit()'s to 2e-3 (a single fit's float32 sums come from its own solver steps: 1.1e-3 off in
    roughness measured here, for roughness 0.83, whose J^T J's scaled condition number, 6.7e3, is
    near the 1e4 where float32 sums are refused)."""
    from pbrfit.fitting import pipeline
    from pbrfit.synthetic import add_noise
    rng = np.random.default_rng(0)
    materials = [Material.metallic_workflow(rng.uniform(0.05, 1, 3), float(rng.choice([0.0, 1.0])), rng.uniform(0.1, 1))
                 for _ in range(12)]
    images = [add_noise(render(m, small_scene), 0.01, i) for i, m in enumerate(materials)]
    refused, from_solver = [], pipeline.from_solver

    def watched(*args):
        sol = from_solver(*args)
        refused.append(sol is None)
        return sol
    monkeypatch.setattr(pipeline, "from_solver", watched)
    out = fit_batch(images, small_scene, threads=1)
    assert len(refused) == len(images) and 0 < sum(refused) < len(images)     # both ways in one batch
    monkeypatch.setattr(pipeline, "from_solver", lambda *args: None)
    jacobian = fit_batch(images, small_scene, threads=1)
    monkeypatch.setattr(pipeline, "from_solver", from_solver)
    for result, ref, image in zip(out, jacobian, images):
        single = fit(image, small_scene)
        for key, se in ref.stderr.items():
            assert np.allclose(result.stderr[key], se, rtol=1e-3, atol=0), key
            assert np.allclose(single.stderr[key], se, rtol=2e-3, atol=0), key


def test_scenes_with_other_light_counts_are_grouped(images, small_scene):
    two = Scene(small_scene.camera, small_scene.sphere, small_scene.lights[:2])
    gold = render(MATERIALS[0], two)
    out = fit_batch([images[1], gold], [small_scene, two])
    assert _f0_error(out[0], MATERIALS[1]) < 2e-3 and _f0_error(out[1], MATERIALS[0]) < 2e-3


def test_mismatched_arguments_are_refused(images, small_scene):
    from pbrfit import InputError
    # each count names only what was passed (the scenes' named masks never passed, before)
    with pytest.raises(InputError, match=r"^fit_batch got 2 images but 3 scenes; pass one scene for all images or "
                                         r"one per image$"):
        fit_batch(images[:2], [small_scene] * 3)
    with pytest.raises(InputError, match=r"^fit_batch got 2 images but 1 masks; pass one mask per image"):
        fit_batch(images[:2], small_scene, masks=[None])
    with pytest.raises(InputError, match=r"fit_batch got threads=0; pass 1 or more \(or None for the default\)"):
        fit_batch(images[:2], small_scene, threads=0)


#: The end of a script's set-up: every solver call's count of devices its arguments span, in ``spans``.
_WATCH_SPANS = """
from pbrfit.fitting import schedule
spans = set()
solve = schedule.lm_batch
def watched(*args, **kwargs):
    spans.update(len(x.sharding.device_set) for x in jax.tree_util.tree_leaves(args))
    return solve(*args, **kwargs)
schedule.lm_batch = watched
"""

_TWO_DEVICES = """
import json, sys
import numpy as np
import jax
from pbrfit import aot, default_scene, fit_batch, read_image
assert len(jax.devices()) == 2, jax.devices()
aot.enable(sys.argv[1])            # as the command line does: sharded stages bypass it
""" + _WATCH_SPANS + """
images = [read_image(p).pixels for p in sys.argv[2:]]
out = fit_batch(images, default_scene(64))
print(json.dumps({"spans": sorted(spans), "fits": [[*r.f0, r.material.roughness] for r in out]}))
"""


def test_two_devices_give_the_same_results(tmp_path, images, small_scene):
    """With two devices the solver runs as one program sharded over both (every argument of
    every solver call spans them), and gives what one device gives."""
    paths = []
    for i, image in enumerate(images[:3]):
        paths.append(str(tmp_path / f"m{i}.exr"))
        write_image(paths[-1], image)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu",
               PBRFIT_CACHE_DIR="off")
    proc = subprocess.run([sys.executable, "-c", _TWO_DEVICES, str(tmp_path / "cache"), *paths],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    sharded = json.loads(proc.stdout)
    assert sharded["spans"] == [2]
    one = fit_batch(images[:3], small_scene)
    assert np.allclose(sharded["fits"], [[*r.f0, r.material.roughness] for r in one], atol=1e-5)


_TWO_THREADS = """
import concurrent.futures, json, sys
from pbrfit import default_scene, fit_batch, read_image
images = [read_image(p).pixels for p in sys.argv[1:]]
with concurrent.futures.ThreadPoolExecutor(2) as pool:
    outs = list(pool.map(lambda _: fit_batch(images, default_scene(64)), range(2)))
print(json.dumps([[[*r.f0, r.material.roughness] for r in out] for out in outs]))
"""


def test_two_threads_fitting_at_once_both_finish(tmp_path, images, small_scene):
    """Two batches solved at the same time on one CPU device. With LAPACK's batched QR in the
    solver this hung on 2 cores (each execution held a thread of XLA's pool while waiting for
    work queued on it); the solver's own QR has no such wait."""
    paths = []
    for i, image in enumerate(images):
        paths.append(str(tmp_path / f"m{i}.exr"))
        write_image(paths[-1], image)
    env = dict(os.environ, PBRFIT_CACHE_DIR="off")
    proc = subprocess.run([sys.executable, "-c", _TWO_THREADS, *paths], capture_output=True, text=True,
                          env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    first, second = np.array(json.loads(proc.stdout))
    one = fit_batch(images, small_scene)
    assert np.allclose(first, second, atol=1e-6)
    assert np.allclose(first, [[*r.f0, r.material.roughness] for r in one], atol=1e-5)


_TWO_PROCESSES = """
import json, sys
import jax
jax.config.update("jax_cpu_collectives_implementation", "gloo")
jax.distributed.initialize(sys.argv[1], num_processes=2, process_id=int(sys.argv[2]))
jax.devices()                           # the CPU client, and its gloo collectives, made here
print("collectives made", flush=True)
from pbrfit import default_scene, fit_batch, read_image
""" + _WATCH_SPANS + """
images = [read_image(p).pixels for p in sys.argv[3:]]
out = fit_batch(images, default_scene(64))
print(json.dumps({"processes": jax.process_count(), "devices": len(jax.devices()), "spans": sorted(spans),
                  "fits": [[*r.f0, r.material.roughness] for r in out]}))
"""


def test_two_processes_give_one_process_results(tmp_path, images, small_scene):
    """The multi-host path, run for real: two processes on this machine joined by
    ``jax.distributed`` (CPU collectives by gloo), each with one CPU device, run ``fit_batch``
    on the same images (the multi-controller way). Each solver call is one program over both
    processes' devices; both print the same fits, one process's to float32 rounding of a
    different program (1e-5, as for two devices in one process). Skipped, with the reason,
    where jaxlib has no CPU collectives."""
    import socket
    paths = []
    for i, image in enumerate(images[:3]):
        paths.append(str(tmp_path / f"m{i}.exr"))
        write_image(paths[-1], image)
    with socket.socket() as s:
        s.bind(("localhost", 0))
        address = f"localhost:{s.getsockname()[1]}"
    env = dict(os.environ, JAX_PLATFORMS="cpu", PBRFIT_CACHE_DIR="off")
    procs = [subprocess.Popen([sys.executable, "-c", _TWO_PROCESSES, address, str(i), *paths], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    # skipped only where the collectives could not be made (a failure of the fit itself fails)
    if any(p.returncode for p in procs) and not all("collectives made" in out for out, _ in outs) \
            and any("gloo" in err.lower() for _, err in outs):
        pytest.skip(f"this jaxlib has no CPU collectives: {outs[0][1].strip().splitlines()[-1]}")
    assert all(p.returncode == 0 for p in procs), [err[-2000:] for _, err in outs]
    first, second = (json.loads(out.strip().splitlines()[-1]) for out, _ in outs)     # gloo prints its own lines
    assert first["processes"] == 2 and first["devices"] == 2 and first["spans"] == [2]
    assert first["fits"] == second["fits"]
    one = fit_batch(images[:3], small_scene)
    assert np.allclose(first["fits"], [[*r.f0, r.material.roughness] for r in one], atol=1e-5)


_BLAS_IMPORTED_LATER = """
import sys
assert "scipy.linalg" not in sys.modules
import numpy as np
import threadpoolctl
import pbrfit
from pbrfit.fitting import api
scene = pbrfit.default_scene(32)
image = pbrfit.render(pbrfit.Material.from_table("gold", 0.35), scene)
pbrfit.fit(image, scene)                  # the limit finds the BLAS libraries loaded so far
import scipy.linalg                       # noqa: F401  (SciPy's own BLAS, loaded after)
inside, to_result = [], api.to_result
def watched(*args, **kwargs):
    inside.append(sorted({i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"}))
    return to_result(*args, **kwargs)
api.to_result = watched
with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
    pbrfit.fit(image, scene)
print(inside[0])
"""


def test_a_blas_imported_after_the_first_fit_is_held_to_one_thread_too():
    """SciPy's BLAS, loaded by an import after a process's first fit, is found and held to one
    thread in the next fit, as NumPy's is (a new process: nothing imported SciPy before)."""
    proc = subprocess.run([sys.executable, "-c", _BLAS_IMPORTED_LATER], capture_output=True, text=True,
                          env={**os.environ, "PBRFIT_CACHE_DIR": "off"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split()[-1] == "[1]", proc.stdout


def test_fits_hold_numpy_blas_to_one_thread_and_give_the_users_setting_back(images, small_scene, monkeypatch):
    """A fit's host BLAS runs in its own thread (OpenBLAS's spinning workers took a core from
    XLA); the user's thread count returns after fits, fits in two threads at once, and a fit
    that fails on bad input. (Inside fits started from other threads the limit is OpenBLAS's to
    take: 0.3.31 ignores a thread's count from a thread other than the one that set it last.)"""
    import concurrent.futures
    import threading

    from threadpoolctl import threadpool_info, threadpool_limits

    from pbrfit import InputError
    from pbrfit.fitting import api

    def blas_threads():
        return sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})
    inside, to_result = [], api.to_result

    def watched(*args, **kwargs):
        if threading.current_thread() is threading.main_thread():
            inside.append(blas_threads())
        return to_result(*args, **kwargs)
    monkeypatch.setattr(api, "to_result", watched)
    if not blas_threads():
        pytest.skip("NumPy here has no BLAS that threadpoolctl can see")
    with threadpool_limits(limits=2, user_api="blas"):
        fit(images[0], small_scene)
        assert blas_threads() == [2]
        with concurrent.futures.ThreadPoolExecutor(2) as pool:
            results = list(pool.map(lambda image: fit(image, small_scene), images[:2]))
        assert blas_threads() == [2]
        with pytest.raises(InputError):
            fit(images[0][:10], small_scene)
        assert blas_threads() == [2]
    assert len(inside) == 1 and inside[0] == [1]        # the fit in this thread (the bad input fails before)
    assert np.allclose(results[0].f0, MATERIALS[0].f0, atol=2e-3) and np.allclose(results[1].f0, MATERIALS[1].f0,
                                                                                 atol=2e-3)
