from pathlib import Path

import pytest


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
