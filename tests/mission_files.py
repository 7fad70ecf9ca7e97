"""The project's mission files, for tests to load (a module of its own: conftest.py is
pytest's, not something to import from)."""
from dataclasses import replace
from pathlib import Path

from mavformation.mission import Mission, load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def paper(name: str) -> Mission:
    return load_mission(MISSIONS / "paper" / f"{name}.yaml")


def perfect_sensing(m: Mission) -> Mission:
    """Noise-free, gap-free target reports: the case where the laws converge exactly."""
    meas = replace(m.target.measurement, noise_m=0.0, dropout=0.0)
    return replace(m, target=replace(m.target, measurement=meas))


def without_keys(path: Path, *keys: str) -> dict:
    """A mission file's YAML document with these top-level keys taken out."""
    import yaml
    doc = yaml.safe_load(Path(path).read_text())
    for key in keys:
        doc.pop(key, None)
    return doc


def cut_short(path: Path | str, folder: Path, duration_s: int) -> Path:
    """A copy of a mission file flown for ``duration_s`` instead of its own, the rest as it is
    (its target's motion too, and the file's text): for flights whose judged events come early."""
    import yaml
    text = Path(path).read_text()
    line = f"duration_s: {yaml.safe_load(text)['duration_s']}\n"   # the top-level line, as written
    assert line in text, path
    out = folder / f"{Path(path).stem}-{duration_s}s.yaml"
    out.write_text(text.replace(line, f"duration_s: {duration_s}\n", 1))
    return out
