"""Bad input never ends in a traceback, a hang or an out-of-memory.

Every mission file, option and key file a careless or hostile user can give ends
in one line on stderr naming the file or option, the field and what was expected,
and exit code 2; what `check` accepts, `simulate` flies. The named cases are the
issue's smallest reproductions; the property tests mutate shipped missions and
command lines at random (hypothesis), within a bounded time.
"""
from __future__ import annotations

import copy
import os

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mission_files import MISSIONS
from mavformation import cli
from mavformation.compiled import unsupported

CYCLIC = MISSIONS / "fixed-wing" / "cyclic-three.yaml"
PAPER = MISSIONS / "paper" / "fig6-uniform-angle-two-orbits.yaml"


def run_cli(capsys, *argv: str) -> tuple[int, str]:
    code = cli.main(list(argv))
    return code, capsys.readouterr().err


def assert_one_line_error(code: int, err: str, *needles: str) -> None:
    lines = [l for l in err.splitlines() if l.strip()]
    assert code == 2, (code, err)
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def edited(tmp_path, text: str, name: str = "m.yaml"):
    p = tmp_path / name
    p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
    return str(p)


CASES = {
    # (what replaces what in cyclic-three.yaml, a field or word the one line must name)
    "400-digit duration": (("duration_s: 240", "duration_s: 1" + "0" * 400), "duration_s"),
    "huge orbit rate": (("orbit_rate_rps: 0.2", "orbit_rate_rps: 1.0e+200"), "orbit_rate_rps"),
    "a list as a member": (("members: [1, 2, 3]", "members: [[1], 2, 3]"), "members[0]"),
    "duration that fills memory": (("duration_s: 240", "duration_s: 3e6"), "duration_s"),
    "a step that fills memory": (("step_s: 0.05", "step_s: 1e-7"), "duration_s"),
    "absurd duration": (("duration_s: 240", "duration_s: 1e200"), "duration_s"),
    "huge noise": (("accel_noise_mps2: 0.1", "accel_noise_mps2: 1e300"), "accel_noise_mps2"),
    "vanishing report rate": (("rate_hz: 5", "rate_hz: 1e-300"), "rate_hz"),
    "a start far away": (("start: {x_m: 0, y_m: 250", "start: {x_m: 0, y_m: 1e308"), "y_m"),
    "a key given twice": (("duration_s: 240", "duration_s: 240\nduration_s: 60"), "given twice"),
    "nested deeply": (("name: cyclic-three", "name: " + "[" * 1000), "nested"),
    "a number YAML 1.1 reads as text": (("duration_s: 240", "duration_s: 3e6"), "ticks"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_issues_reproductions_are_one_line_errors(case, tmp_path, capsys):
    (old, new), needle = CASES[case]
    text = CYCLIC.read_text()
    assert old in text
    path = edited(tmp_path, text.replace(old, new, 1))
    assert_one_line_error(*run_cli(capsys, "check", path), path, needle)
    assert_one_line_error(*run_cli(capsys, "simulate", path, "--quiet"), path)


def test_files_that_are_not_utf8_yaml_are_one_line_errors(tmp_path, capsys):
    text = CYCLIC.read_text()
    latin1 = edited(tmp_path, ("# café\n" + text).encode("latin-1"), "latin1.yaml")
    assert_one_line_error(*run_cli(capsys, "check", latin1), "latin1.yaml", "UTF-8")
    utf16 = edited(tmp_path, text.encode("utf-16"), "utf16.yaml")
    assert_one_line_error(*run_cli(capsys, "check", utf16), "utf16.yaml", "UTF-8")
    big = edited(tmp_path, text + "#" * (11 << 20), "big.yaml")
    assert_one_line_error(*run_cli(capsys, "check", big), "big.yaml", "kB")


def test_check_goes_on_after_a_bad_file(tmp_path, capsys):
    bad = edited(tmp_path, b"\xff\xfe", "bad.yaml")
    code = cli.main(["check", str(CYCLIC), bad, str(PAPER)])
    out, err = capsys.readouterr()
    assert code != 0 and out.count("ok: ") == 2 and err.count("error: ") == 1


def test_spawn_that_cannot_be_placed_and_an_unreachable_beta0_are_refused_by_check(tmp_path, capsys):
    text = CYCLIC.read_text() + "spawn: {max_range_m: 1.0e-6, min_spacing_m: 1.0e+9}\n"
    path = edited(tmp_path, text, "spawn.yaml")
    code, err = run_cli(capsys, "check", path)
    assert code == 2 and "spawn" in err
    fig6 = yaml.safe_load(PAPER.read_text())
    layer = next(l for l in fig6["formation"]["layers"] if l["law"] == "chain_angle")
    for k in ("separation_deg", "separation_m", "beta0_deg"):
        layer.pop(k, None)
    layer.update(beta0_deg=0, virtual_agents=False)
    path = edited(tmp_path, yaml.safe_dump(fig6), "beta0.yaml")
    assert_one_line_error(*run_cli(capsys, "check", path), "beta0_deg")


def test_a_zero_separation_angle_is_refused(tmp_path, capsys):
    fig6 = yaml.safe_load(PAPER.read_text())
    layer = next(l for l in fig6["formation"]["layers"] if l["law"] == "chain_angle")
    for k in ("separation_deg", "separation_m", "beta0_deg"):
        layer.pop(k, None)
    layer["separation_deg"] = 0
    assert_one_line_error(*run_cli(capsys, "check", edited(tmp_path, yaml.safe_dump(fig6))), "separation_deg")


@pytest.mark.parametrize("argv, needle", [
    (["--connect", "1=udpout:127.0.0.1", "2=udpout:127.0.0.1:9", "3=udpout:127.0.0.1:9",
      "--target", "udpout:127.0.0.1:9"], "udpout:127.0.0.1"),
    (["--connect", "x=udpout:127.0.0.1:9"], "--connect"),
    (["--connect", "udpout:127.0.0.1:9"], "--connect"),
    (["--companion", "99", "--connect", "1=udpout:127.0.0.1:9", "2=udpout:127.0.0.1:9",
      "3=udpout:127.0.0.1:9", "--target", "udpout:127.0.0.1:9"], "--companion"),
    (["--sitl", "--speedup", "0"], "--speedup"),
    (["--sitl", "--speedup", "nan"], "--speedup"),
    (["--sitl", "--lockstep", "--speedup", "-1"], "--speedup"),
    (["--sitl", "--answer-timeout", "0"], "--answer-timeout"),
    (["--sitl", "--answer-timeout", "nan"], "--answer-timeout"),
    (["--sitl", "--answer-timeout", "11"], "--answer-timeout"),
    (["--connect", "1=tcp:127.0.0.1:9", "2=tcp:127.0.0.1:9", "3=tcp:127.0.0.1:9", "--target",
      "udpout:127.0.0.1:9"], "tcp:127.0.0.1:9"),
])
def test_bad_run_options_are_one_line_errors(argv, needle, capsys):
    assert_one_line_error(*run_cli(capsys, "run", str(CYCLIC), *argv, "--preflight-timeout", "0.5"), needle)


def test_an_empty_key_file_is_a_one_line_error(tmp_path, capsys):
    key = tmp_path / "empty.key"
    key.write_text("")
    assert_one_line_error(*run_cli(capsys, "run", str(CYCLIC), "--sitl", "--key", str(key)), "empty.key")


def test_a_report_or_tlog_that_is_not_one_is_a_one_line_error(tmp_path, capsys):
    junk = tmp_path / "junk.json"
    junk.write_bytes(b"\x00\xff not json")
    assert_one_line_error(*run_cli(capsys, "plot", str(junk), "--out", str(tmp_path / "p.png")), "junk.json")
    tlog = tmp_path / "junk.tlog"
    tlog.write_bytes(os.urandom(2000))
    code, err = run_cli(capsys, "plot", str(tlog), "--mission", str(CYCLIC), "--out", str(tmp_path / "q.png"))
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err


# ----- property tests ---------------------------------------------------------------------

def paths(doc, prefix=()):
    """Every path into a YAML document (mapping keys and list indices)."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from paths(v, prefix + (i,))


WEIRD = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-10**30, max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=20),
    st.lists(st.integers(-5, 300), max_size=4), st.dictionaries(st.text(max_size=5), st.integers(), max_size=2),
    st.sampled_from([0, -1, 1e-300, 1e300, 10**400, "1e3", [], {}, [[1]], 250, 251, 0.0]),
)
BASES = [CYCLIC, PAPER, MISSIONS / "paper" / "fig9-avoidance-on.yaml", MISSIONS / "paper" / "fig8a-balanced-line.yaml"]
DOCS = [yaml.safe_load(p.read_text()) for p in BASES]


# cyclic-three's own 14 400 (the standoff law, numpy only) are 3.8 s of the numpy engine: a
# mutant twice as long was twice that, and the suite is bound by CPU
NUMPY_FUZZ_AGENT_STEPS = 15_000
COMPILED_FUZZ_AGENT_STEPS = 600_000   # about 0.5 s of the compiled one


def mutate(doc, choice, value, delete: bool):
    doc = copy.deepcopy(doc)
    all_paths = [p for p in paths(doc) if p]
    path = all_paths[choice % len(all_paths)]
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    if delete:
        del parent[path[-1]]
    else:
        parent[path[-1]] = value
    return doc


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")  # on the worker that compiles the engine once (tests/test_compiled.py)
@settings(max_examples=int(os.environ.get("FUZZ_EXAMPLES", 30)), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(base=st.integers(0, len(DOCS) - 1), choice=st.integers(0, 10_000), value=WEIRD, delete=st.booleans(),
       engine=st.sampled_from(["numpy", "compiled"]))
def test_any_mutant_mission_is_accepted_and_flown_or_refused_in_one_line(base, choice, value, delete, engine,
                                                                            tmp_path, capsys):
    """Each mutant that ``check`` accepts is flown, by the engine drawn where it can fly it, else
    by the other: both must take whatever is accepted. The numpy engine's flights were most of
    this test's 40 s; the compiled one flies them 10-18x faster. 30 examples in CI (60 were
    345 s of one worker on a loaded machine, 2026-12-24); FUZZ_EXAMPLES=1000 for a deeper run."""
    doc = mutate(DOCS[base], choice, value, delete)
    try:
        text = yaml.safe_dump(doc, allow_unicode=True)
    except (yaml.YAMLError, OverflowError, ValueError):
        return  # not writable as YAML by PyYAML: not an input a user can hand us this way
    path = tmp_path / "mutant.yaml"
    path.write_text(text, encoding="utf-8")
    code, err = run_cli(capsys, "check", str(path))
    if code != 0:
        assert_one_line_error(code, err, str(path))
        return
    from mavformation.mission import load_mission
    m = load_mission(path)
    # flyable, but long: the named cases hold the limits; these bounds keep the suite short. The
    # compiled engine flies all of fig8a's 108 000 agent-steps in about 0.1 s, not phases or several
    # targets (an error says so, tested elsewhere)
    agent_steps = m.duration_s / m.step_s * len(m.vehicles)
    can = {"numpy": agent_steps <= NUMPY_FUZZ_AGENT_STEPS,
           "compiled": agent_steps <= COMPILED_FUZZ_AGENT_STEPS and unsupported(m, outages=False) is None}
    if not can[engine]:
        engine = "numpy" if engine == "compiled" else "compiled"
        if not can[engine]:
            return
    code, err = run_cli(capsys, "simulate", str(path), "--quiet", "--engine", engine)
    assert code in (0, 1), (code, engine, err)   # 1: flown, formation not reached
    assert "Traceback" not in err


OPTION_VALUES = st.one_of(st.text(max_size=30), st.sampled_from(
    ["1=udpout:127.0.0.1", "1=udpout:127.0.0.1:0", "1=tcp:", "=", "1=", "255=udpin:0.0.0.0:1", "1=/dev/null,abc",
     "0", "-1", "nan", "inf", "1e309", "99", "127.0.0.1:", "127.0.0.1:99999", "udp:", "COM", "1=COM0"]))
OPTIONS = ["--connect", "--target", "--speedup", "--companion", "--lockstep", "--preflight-timeout", "--answer-timeout", "--peer",
           "--impair", "--link-loss", "--key"]


@settings(max_examples=int(os.environ.get("FUZZ_EXAMPLES", 60)), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(picks=st.lists(st.tuples(st.sampled_from(OPTIONS), OPTION_VALUES), min_size=1, max_size=3))
def test_any_run_command_line_is_refused_in_one_line_or_fails_preflight(picks, capsys):
    argv = ["run", str(CYCLIC)]
    for option, value in picks:
        argv += [option, value]
    argv += ["--preflight-timeout", "0.3"] if "--preflight-timeout" not in argv else []
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse's own usage error: two lines, exit 2, no traceback
        code = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert code in (2, 3), (argv, code, err)
