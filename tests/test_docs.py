"""The README is the front door: short, and every link in it and in docs/ leads somewhere."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LINK = re.compile(r"\]\(([^)\s]+)\)")


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to dashes."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    return {slug(line.lstrip("#")) for line in path.read_text().splitlines() if line.startswith("#")}


def test_readme_is_at_most_10_kb():
    assert len((ROOT / "README.md").read_bytes()) <= 10_240


def test_every_relative_link_resolves():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    broken = []
    for page in pages:
        for target in LINK.findall(page.read_text()):
            if target.startswith(("http://", "https://", "mailto:")):
                continue
            file, _, anchor = target.partition("#")
            dest = (page.parent / file).resolve() if file else page
            if not dest.exists() or (anchor and anchor not in anchors(dest)):
                broken.append(f"{page.relative_to(ROOT)}: {target}")
    assert not broken, broken


def test_ci_runs_the_readmes_test_command():
    """.ci/run is the README's second set-up command, word for word."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    commands = [line.strip() for line in readme.splitlines() if line.startswith("    python3 -m venv")]
    assert len(commands) == 2, commands
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").strip().splitlines()[-1]
    assert ci == commands[1]


def test_the_degradation_table_is_the_scripts_not_hand_edited():
    """docs/radio.md's degradation table is what benchmarks/degradation.py prints from the rows it
    measured (docs/data/), every row of them (the README links to it)."""
    import json
    import sys
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import degradation
    finally:
        sys.path.pop(0)
    rows = json.loads((ROOT / "docs" / "data" / "degradation-2026-12-16.json").read_text(encoding="utf-8"))
    table = degradation.markdown(rows)
    assert len(table.splitlines()) == 2 + 4 * 3    # 20/10/5/2 Hz x 0/10/30 % loss
    assert table in (ROOT / "docs" / "radio.md").read_text(encoding="utf-8")
