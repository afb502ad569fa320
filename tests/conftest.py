import json
import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SYNTHETIC = REPO / "data_synthetic"
#: Reference data beside the checkout (absent in a user's fresh clone: tests using it skip).
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session", autouse=True)
def _compilation_cache(tmp_path_factory):
    """The CLI's compilation cache in a temporary folder, not the user's ~/.cache (nor the
    folder a user's own PBRFIT_CACHE_DIR names)."""
    os.environ["PBRFIT_CACHE_DIR"] = str(tmp_path_factory.mktemp("jax_cache"))


@pytest.fixture(autouse=True)
def _one_solver_program(monkeypatch):
    """Each test's small fits run the quick solver program, whatever ran before it in the same
    worker: a program's 256th call in a process would compile it for speed (a ski rental,
    pbrfit.fitting.schedule.QUICK_SOLVER_CALLS), and the two round differently. The tests of
    that switch set the count themselves."""
    from pbrfit.fitting import schedule
    monkeypatch.setattr(schedule, "QUICK_SOLVER_CALLS", 10 ** 9)


@pytest.fixture(autouse=True)
def _programs_kept_as_found():
    """A command line run in a test keeps its programs (pbrfit.aot.enable) for the rest of the
    process: after such a test they are given up again, so that the next test traces and compiles
    as an API user's process does (a fit of a new image size had compiled a program after
    test_many's runs, and only then)."""
    from pbrfit import aot
    was = aot.enabled()
    yield
    if aot.enabled() and not was:
        aot.disable()


@pytest.fixture(scope="session")
def shared_data():
    if not SHARED_DATA.is_dir():
        pytest.skip("reference data ../shared/data is not present")
    return SHARED_DATA


@pytest.fixture(scope="session")
def small_scene():
    """The default lights, seen by a 64x64 camera: small images keep the suite fast."""
    from pbrfit import default_scene
    return default_scene(64)


def write_json(path, data):
    Path(path).write_text(json.dumps(data))
    return os.fspath(path)


@pytest.fixture(scope="session")
def synthetic_fits(tmp_path_factory):
    """Every image of data_synthetic/ fitted once, in its own workflow, through
    ``pbrfit fit --json``: {image file name: result JSON path}. Shared by the round-trip tests
    and the table of fits, so the 80 fits run once per session."""
    from pbrfit.cli import main
    from pbrfit.synthetic import truth_files

    out = tmp_path_factory.mktemp("synthetic_fits")
    results = {}
    for path in truth_files(SYNTHETIC):
        truth = json.loads(Path(path).read_text())
        for key in ("exr", "png"):
            result = out / (truth[key] + ".json")
            code = main(["fit", str(SYNTHETIC / truth[key]), "--scene", str(SYNTHETIC / "scene.json"),
                         "--model", truth["truth"]["model"], "--json", str(result)])
            assert code in (0, 3), truth[key]
            results[truth[key]] = result
    return results
