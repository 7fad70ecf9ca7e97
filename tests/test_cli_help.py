"""The command's own help, read as a new user reads it: every command with a line and an example,
no reStructuredText, and a --version that is the installed one."""
from __future__ import annotations

import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COMMANDS = ["check", "simulate", "sweep", "run", "plot", "view", "sitl"]


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mavformation", *args], capture_output=True, text=True,
                          timeout=60, cwd=ROOT)


def test_the_help_lists_every_command_with_a_line_and_an_example():
    p = cli("--help")
    assert p.returncode == 0, p.stderr
    assert "``" not in p.stdout
    listed = re.findall(r"^    (\w+)\s+\S", p.stdout, flags=re.M)
    assert listed == COMMANDS
    examples = re.findall(r"^  mavformation (\w+) ", p.stdout, flags=re.M)
    assert examples == COMMANDS


def test_each_command_shows_its_example_and_the_missions_it_names_exist():
    for name in COMMANDS:
        p = cli(name, "--help")
        assert p.returncode == 0, (name, p.stderr)
        (example,) = re.findall(r"^example:\n  (mavformation .+)$", p.stdout, flags=re.M)
        assert example.split()[1] == name
        for word in example.split():
            if word.endswith(".yaml"):
                assert (ROOT / word).is_file(), (name, word)


def test_an_example_mission_checks():
    p = cli("check", "missions/fixed-wing/cyclic-three.yaml", "missions/paper/fig8a-balanced-line.yaml",
            "missions/paper/fig6-uniform-angle-two-orbits.yaml")
    assert p.returncode == 0, p.stderr


def test_version_is_the_installed_distributions():
    p = cli("--version")
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == f"mavformation {version('mavformation')}"
