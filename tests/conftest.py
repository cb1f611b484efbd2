"""Shared test set-up: the checkout on sys.path, FreeCAD importable, sample paths."""
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
SAMPLES = os.path.join(ROOT, "resources", "samples")
ARTIFACTS = os.path.join(ROOT, "tests", "artifacts")


@pytest.fixture(scope="session")
def freecad():
    from LastWorkbench.freecad_env import import_freecad
    try:
        return import_freecad()
    except ImportError as exc:
        pytest.skip(str(exc))


@pytest.fixture
def artifacts():
    os.makedirs(ARTIFACTS, exist_ok=True)
    return ARTIFACTS


@pytest.hookimpl(tryfirst=True)           # before xdist's worker reads the groups
def pytest_collection_modifyitems(config, items):
    """Under `make test`'s two workers (pytest-xdist, --dist loadgroup): a file's tests
    stay on one worker (its module fixtures are built once), and the GUI files share
    one (their FreeCAD windows write the same user preferences)."""
    for item in items:
        path = str(item.fspath)
        group = "gui" if os.sep + "gui" + os.sep in path else os.path.relpath(path, ROOT)
        item.add_marker(pytest.mark.xdist_group(group))
