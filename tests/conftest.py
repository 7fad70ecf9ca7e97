import os
from pathlib import Path

import pytest

# `exhaustive`: more cases of a behaviour CI already tests on its first ones (more missions flown
# the same way): skipped unless MAVFORMATION_EXHAUSTIVE=1, which keeps CI under its 10 minutes
EXHAUSTIVE = os.environ.get("MAVFORMATION_EXHAUSTIVE") == "1"


@pytest.fixture
def tmp_mission(tmp_path):
    def write(text: str, name: str = "m.yaml") -> Path:
        p = tmp_path / name
        p.write_text(text)
        return p
    return write


def pytest_collection_modifyitems(items):
    """The `slow` tests (flights, fuzzing, long simulations) first: xdist hands tests out in this
    order, and a long flight started last kept one worker busy while the other had finished
    (44 s of a 550 s run, 2026-12-20)."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
    if not EXHAUSTIVE:
        skip = pytest.mark.skip(reason="exhaustive: more cases of what CI tests; MAVFORMATION_EXHAUSTIVE=1 runs them")
        for item in items:
            if item.get_closest_marker("exhaustive") is not None:
                item.add_marker(skip)
