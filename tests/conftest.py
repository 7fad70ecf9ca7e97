from pathlib import Path

import pytest


@pytest.fixture
def tmp_mission(tmp_path):
    def write(text: str, name: str = "m.yaml") -> Path:
        p = tmp_path / name
        p.write_text(text)
        return p
    return write
