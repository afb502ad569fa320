import json
import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SYNTHETIC = REPO / "data_synthetic"
#: Reference data beside the checkout (absent in a user's fresh clone: tests using it skip).
SHARED_DATA = REPO.parent / "shared" / "data"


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
