"""The command line as a user meets it: typed parameters as nested flags, defaults < preset < flags,
bad input as ``error: …`` with exit status 2, help for every flag, no stray viser output."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from reflexviz.app.server import build_session
from reflexviz.cli import VERBS, main, parse, rounded
from reflexviz.config import SensorParams
from reflexviz.studies.study import run_trial


def _header(log: Path) -> dict:
    return json.loads(log.read_text().splitlines()[0])


@pytest.fixture
def preset(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text('[controller]\nmethod = "pgd"\nstable_threshold_deg = 12.0\n[sensor]\nnoise_m = 0.002\n')
    return path


@pytest.fixture(scope="module")
def episode_log(tmp_path_factory):
    log = tmp_path_factory.mktemp("episode") / "e.jsonl"
    assert main(["episode", "--controller.stable-threshold-deg", "8", "--sensor.noise-m", "0.001",
                 "--log", str(log), "--json"]) == 0
    return log


def test_nested_flags_reach_the_typed_config():
    v = parse(["episode", "--controller.stable-threshold-deg", "8", "--sensor.noise-m", "0.001",
               "--controller.method", "pgd"])
    assert (v.controller.stable_threshold_deg, v.controller.method, v.sensor.noise_m) == (8.0, "pgd", 0.001)
    for verb in ("app", "hw", "sim-server"):
        v = parse([verb, "--bridge.fault-age-ms", "150", "--bridge.channel-prefix", "X_"])
        assert (v.bridge.fault_age_ms, v.bridge.channel_prefix) == (150.0, "X_")
    assert parse(["compare", "--controller.horizon", "0.2"]).controller.horizon == 0.2
    assert parse(["script", "s.toml", "--sensor.dropout", "0.1"]).sensor.dropout == 0.1


def test_an_episode_runs_with_the_flags_values(episode_log):
    header = _header(episode_log)
    assert header["params"]["stable_threshold_deg"] == 8.0 and header["sensor"]["noise_m"] == 0.001


def test_a_preset_gives_the_defaults_and_flags_win_over_it(preset):
    v = parse(["episode", "--preset", str(preset)])
    assert (v.controller.method, v.controller.stable_threshold_deg, v.sensor.noise_m) == ("pgd", 12.0, 0.002)
    v = parse(["episode", f"--preset={preset}", "--controller.stable-threshold-deg", "8"])
    assert (v.controller.method, v.controller.stable_threshold_deg) == ("pgd", 8.0)  # the preset's method is kept
    v = parse(["episode", "--controller.method", "vanilla", "--preset", str(preset)])  # order does not matter
    assert (v.controller.method, v.controller.stable_threshold_deg) == ("vanilla", 12.0)
    assert parse(["episode"]).controller.method == "cfgd"
    assert parse(["--preset", str(preset)]).controller.method == "pgd"  # the default verb, app


def test_the_apps_session_keeps_the_presets_method(preset, tmp_path):
    session = build_session(parse(["app", "--preset", str(preset), "--record", str(tmp_path), "--sensor.latency-ms", "2"]))
    try:
        assert session.params.method == "pgd" and session.params.stable_threshold_deg == 12.0
        assert session.sensor.noise_m == 0.002 and session.sensor.latency_ms == 2.0
    finally:
        session.close()


def test_ideal_sensor_is_a_sensor_preset_under_the_same_rule(preset):
    v = parse(["episode", "--preset", str(preset), "--ideal-sensor", "--sensor.latency-ms", "3"])
    assert v.sensor == SensorParams(**{**SensorParams.ideal().__dict__, "latency_ms": 3.0})
    assert v.controller.method == "pgd"
    assert parse(["sim-server", "--ideal-sensor"]).sensor == SensorParams.ideal()
    assert parse(["sim-server", "--preset", str(preset)]).sensor.noise_m == 0.002
    for verb in ("study", "compare"):
        v = parse([verb, "--ideal-sensor", "--sensor.min-force", "0.5", "--controller.contact-debounce-ms", "40"])
        assert v.sensor == SensorParams(**{**SensorParams.ideal().__dict__, "min_force": 0.5})
        assert v.controller.contact_debounce_ms == 40.0
    assert {t.sensor for t in parse(["study", "--trials", "1", "--ideal-sensor"]).todo()} == {SensorParams.ideal()}


def test_a_study_carries_the_parameters_into_every_trial(tmp_path, preset):
    study = parse(["study", "--trials", "1", "--shapes", "ellipsoid", "--methods", "cfgd", "vanilla",
                   "--preset", str(preset), "--controller.stable-threshold-deg", "7", "--sensor.noise-m", "0.0",
                   "--out", str(tmp_path), "--logs"])
    todo = study.todo()
    assert len(todo) == 5 * 2
    assert {(t.controller.stable_threshold_deg, t.sensor.noise_m) for t in todo} == {(7.0, 0.0)}
    assert {(t.method, t.controller.method) for t in todo} == {("cfgd", "cfgd"), ("vanilla", "vanilla")}
    result = run_trial(todo[0])
    assert _header(Path(result["log"]))["params"]["stable_threshold_deg"] == 7.0


def test_out_of_range_flags_and_presets_exit_2_naming_the_label(capsys, tmp_path):
    assert main(["episode", "--controller.stable-threshold-deg", "100"]) == 2
    assert capsys.readouterr().err == "error: Stable threshold = 100.0 is outside its range [0.5, 90.0] deg\n"
    assert main(["app", "--bridge.hold-age-periods", "0.5"]) == 2
    assert capsys.readouterr().err == "error: Hold age = 0.5 is outside its range [1.0, 20.0] periods\n"
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nclosing_speed = 9.0\n")
    assert main(["study", "--preset", str(bad)]) == 2
    assert capsys.readouterr().err == f"error: {bad}: [controller] V_c closing = 9.0 is outside its range [0.001, 0.2] m/s\n"


def test_a_bad_offset_is_an_error_with_exit_2(capsys):
    assert main(["episode", "--offset", "1,2"]) == 2
    assert capsys.readouterr().err == "error: --offset must be three finite numbers x,y,z, got '1,2'\n"
    assert main(["compare", "--offset", "a,b,c"]) == 2
    assert capsys.readouterr().err.startswith("error: --offset")


def test_a_bad_scenario_is_one_line_and_exit_2_a_failing_one_exit_1(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('object = "cylinder:abc"\n[[step]]\npress = "reach"\n')
    run = subprocess.run([sys.executable, "-m", "reflexviz.cli", "script", str(bad)], capture_output=True, text=True)
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.splitlines() == [f"error: {bad}: object 'cylinder:abc': sizes must be numbers; "
                                       "cylinder takes radius x height"]
    failing = tmp_path / "failing.toml"
    failing.write_text('[[step]]\nexpect_mode = "holding"\n')
    run = subprocess.run([sys.executable, "-m", "reflexviz.cli", "script", str(failing), "--port", "8330"],
                         capture_output=True, text=True)
    assert run.returncode == 1 and "FAIL  step 1: mode is holding (mode idle)" in run.stdout
    assert "viser" not in run.stdout + run.stderr and "http://" not in run.stdout + run.stderr


def _help_entries(verb: str) -> dict[str, str]:
    """Each option of ``verb --help``: its flag and the text of its entry."""
    out = subprocess.run([sys.executable, "-m", "reflexviz.cli", verb, "--help"], capture_output=True, text=True,
                         env={**os.environ, "COLUMNS": "100"}, check=True).stdout
    entries: dict[str, str] = {}
    flag = None
    for line in out.splitlines():
        text = line.strip("│ ")
        start = re.match(r"│ (--?[\w.-]+)", line)
        if start:
            flag = start.group(1)
            entries[flag] = text
        elif flag is not None and re.match(r"│ {5,}\S", line):
            entries[flag] += " " + text
        else:
            flag = None
    return entries


def _undocumented(entries: dict[str, str]) -> list[str]:
    """The flags whose entry has no words besides flags, metavars and the default."""
    def words(text: str) -> str:
        text = re.sub(r"\(default: [^)]*\)", "", text)
        return " ".join(w for w in text.split() if not re.match(r"^(-|\{|\[|[A-Z]+\b)", w))
    return [f for f, text in entries.items() if not re.search(r"[a-z]{3}", words(text))]


def test_app_help_documents_every_flag_and_has_no_headless():
    entries = _help_entries("app")
    assert "--headless" not in entries
    for flag in ("--object", "--scene", "--seed", "--controller.stable-threshold-deg", "--sensor.noise-m",
                 "--bridge.fault-age-ms", "--bridge.hold-age-periods", "--preset"):
        assert flag in entries
    assert _undocumented(entries) == []
    assert "Stable threshold" in entries["--controller.stable-threshold-deg"]
    assert "[0.5, 90.0] deg" in entries["--controller.stable-threshold-deg"]


@pytest.mark.parametrize("verb", sorted(set(VERBS) - {"app"}))
def test_every_verbs_flags_are_documented(verb):
    entries = _help_entries(verb)
    assert entries and _undocumented(entries) == []


def test_export_prints_no_viser_address(episode_log, tmp_path):
    run = subprocess.run([sys.executable, "-m", "reflexviz.cli", "export", str(episode_log), "-o", str(tmp_path)],
                         capture_output=True, text=True)
    assert run.returncode == 0
    assert run.stdout == f"wrote {tmp_path / 'index.html'}\n" and run.stderr == ""


def test_results_print_rounded_and_json_keeps_full_values(capsys, tmp_path):
    assert rounded("time_to_stable_s", 2.9999999999997806) == "3.000"
    assert rounded("mean_angle_at_lift_deg", 1.5371720828999882) == "1.54"
    assert rounded("object_rise_m", 0.10334808719398399) == "0.1033"
    assert rounded("mean_angle_at_lift_deg", None) == "–" and rounded("steps", 1327) == "1327"
    assert main(["episode", "--log", str(tmp_path / "e.jsonl")]) == 0
    lines = dict(line.split(None, 1) for line in capsys.readouterr().out.splitlines())
    assert re.fullmatch(r"\d+\.\d{3}", lines["time_to_stable_s"]) and re.fullmatch(r"\d+\.\d{4}", lines["object_rise_m"])
    assert main(["episode", "--log", str(tmp_path / "e.jsonl"), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert f"{result['time_to_stable_s']:.3f}" == lines["time_to_stable_s"]
    assert len(repr(result["object_rise_m"])) > 8  # not rounded


@pytest.mark.parametrize("flag", ["--version", "-V"])
def test_the_version_is_printed_and_exits_0(flag):
    from importlib.metadata import version

    run = subprocess.run([sys.executable, "-m", "reflexviz.cli", flag], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and run.stdout.strip() == f"reflexviz {version('reflexviz')}", (run.stdout, run.stderr)


def test_shell_completion_is_the_programs_not_the_apps():
    run = subprocess.run([sys.executable, "-m", "reflexviz.cli", "--tyro-print-completion", "bash"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and "complete " in run.stdout, run.stderr
    assert all(verb in run.stdout for verb in VERBS), "the completion does not offer every verb"


def test_help_loads_neither_mujoco_nor_numba():
    """--help is read before anything runs: no physics, compiled kernels or web server behind it
    (its time is a bench row, cli_help)."""
    code = ("import sys\nfrom reflexviz.cli import main\n"
            "for args in (['--help'], ['episode', '--help'], ['app', '--help']):\n"
            "    try:\n        main(args)\n    except SystemExit:\n        pass\n"
            "print([m for m in ('mujoco', 'numba', 'viser', 'pinocchio', 'osqp', 'numpy') if m in sys.modules], "
            "file=sys.stderr)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert run.stderr.strip().splitlines()[-1] == "[]", run.stderr[-2000:]


def test_every_verb_that_writes_takes_o_and_out_and_keeps_its_old_spelling(tmp_path):
    from reflexviz.cli import Study

    for verb, old in (("episode", "--log"), ("app", "--record"), ("hw", "--record"), ("controller", "--record"),
                      ("study", None), ("sweep", None), ("table1", None), ("export", None), ("compare", None)):
        positional = ["log.jsonl"] if verb == "export" else (["noise"] if verb == "sweep" else [])
        spellings = ["-o", "--out", *([old] if old else [])]
        values = {str(getattr(parse([verb, *positional, flag, str(tmp_path / flag.strip("-"))]),
                              "log" if verb == "episode" else "record" if old == "--record" else "out"))
                  for flag in spellings}
        assert values == {str(tmp_path / f.strip("-")) for f in spellings}, (verb, values)
    assert isinstance(parse(["study", "-o", str(tmp_path)]), Study)


def test_runtime_messages_go_through_logging_with_v_and_q(tmp_path):
    """sim-server's start line is the runtime's: INFO on stderr by default, gone with -q."""
    args = [sys.executable, "-m", "reflexviz.cli", "sim-server", "--duration", "0.2", "--bridge.channel-prefix",
            f"LOGTEST{os.getpid()}_"]
    loud = subprocess.run(args, capture_output=True, text=True, timeout=120)
    quiet = subprocess.run([*args, "-q"], capture_output=True, text=True, timeout=120)
    assert loud.returncode == quiet.returncode == 0, loud.stderr + quiet.stderr
    assert "reflexviz sim-server:" in loud.stderr and "reflexviz sim-server:" not in quiet.stderr + quiet.stdout
