"""Robustness sweeps: a typed parameter over values, the same perturbations for every value and
method, success with its Wilson interval, a journal that survives a kill and resumes."""

import json
import re
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from conftest import ctrl_c_reaches_it
from reflexviz.cli import main, parse
from reflexviz.config import ControllerParams, EpisodeParams
from reflexviz.studies.curves import summarise, wilson
from reflexviz.studies.journal import Journal, read_journal
from reflexviz.studies.engines import FuturesEngine
from reflexviz.studies.sweep import BUILTIN, SweepSpec, key, run_sweep

TINY = ["--shapes", "ellipsoid", "--sizes", "1", "--methods", "vanilla", "cfgd", "--trials", "1", "--no-progress"]


def test_a_sweep_takes_a_typed_parameter_and_refuses_values_out_of_its_range(capsys):
    for b in BUILTIN.values():
        assert SweepSpec(b.param, b.values).values == tuple(sorted(b.values))
    assert SweepSpec("controller.grip_force", (8, 2)).values == (2.0, 8.0)
    with pytest.raises(ValueError, match=r"sensor.noise_m: Noise = 0.03 is outside its range \[0.0, 0.02\] m"):
        SweepSpec("sensor.noise_m", (0.0, 0.03))
    with pytest.raises(ValueError, match="unknown parameter 'sensor.nois_m'; choose one of .*sensor.noise_m"):
        SweepSpec("sensor.nois_m", (0.0,))
    with pytest.raises(ValueError, match="controller.method is not a number with a range"):
        SweepSpec("controller.method", (1.0,))
    assert main(["sweep", "--param", "episode.mass", "--values", "0.2", "9", "--out", "unused"]) == 2
    assert capsys.readouterr().err == "error: episode.mass: Object mass = 9.0 is outside its range [0.01, 5.0] kg\n"
    assert main(["sweep", "noise", "--param", "sensor.noise_m"]) == 2
    assert capsys.readouterr().err == "error: give a built-in sweep (noise) or --param, not both\n"
    assert main(["sweep"]) == 2
    assert capsys.readouterr().err.startswith("error: name a built-in sweep (noise, latency, dropout, force-floor")
    assert main(["sweep", "--param", "sensor.dropout"]) == 2
    assert capsys.readouterr().err == "error: --values: give at least one value of sensor.dropout\n"
    assert main(["sweep", "noise", "--sizes", "7", "--out", "unused"]) == 2
    assert capsys.readouterr().err == "error: sizes are indices 0 to 4, got [7]\n"


def test_every_value_and_method_meets_the_same_perturbations():
    spec = SweepSpec("sensor.latency_ms", (0.0, 50.0), trials=2, sizes=(0, 3))
    todo = spec.todo()
    assert len(todo) == 2 * 3 * 2 * 2 * 3
    starts: dict = {}
    for v, t in todo:
        assert t.sensor.latency_ms == v and t.controller.method == t.method
        starts.setdefault((t.shape, t.size_index, t.trial), set()).add((t.offset, t.yaw_deg, t.seed))
    assert all(len(s) == 1 for s in starts.values())
    # The perception scale stretches the same draws.
    base = {(t.shape, t.size_index, t.trial): t for _, t in SweepSpec("episode.perception_scale", (1.0,)).todo()}
    for _, t in SweepSpec("episode.perception_scale", (2.0,)).todo():
        b = base[(t.shape, t.size_index, t.trial)]
        assert t.yaw_deg == pytest.approx(2 * b.yaw_deg) and t.offset == pytest.approx(tuple(2 * x for x in b.offset))
        assert t.seed == b.seed
    mass = SweepSpec("episode.mass", (0.6,), episode=EpisodeParams(friction=0.5)).todo()
    assert {(t.episode.mass, t.episode.friction) for _, t in mass} == {(0.6, 0.5)}


def test_the_decisions_run_side_by_side_on_the_same_trials_and_vanilla_once():
    spec = SweepSpec("sensor.noise_m", (0.0, 0.005), trials=1, sizes=(1,), decisions=("averaged", "paper"))
    todo = spec.todo()
    windows = {(t.method, t.controller.stability_window_ms) for _, t in todo}
    assert windows == {("vanilla", 50.0), ("pgd", 50.0), ("cfgd", 50.0), ("pgd", 0.0), ("cfgd", 0.0)}
    assert len(todo) == 2 * 3 * 5 and len({key(v, t) for v, t in todo}) == len(todo)
    starts = {(t.shape, t.trial, t.method): set() for _, t in todo}
    for _, t in todo:
        starts[(t.shape, t.trial, t.method)].add((t.offset, t.yaw_deg, t.seed))
    assert all(len(s) == 1 for s in starts.values())
    assert SweepSpec("sensor.noise_m", (0.0,)).decisions == ("averaged",)
    assert SweepSpec("sensor.noise_m", (0.0,), controller=ControllerParams(stability_window_ms=0)).decisions == ("paper",)
    assert SweepSpec("sensor.noise_m", (0.0,), controller=ControllerParams(stability_estimate="debiased")).decisions \
        == ("debiased",)
    both = SweepSpec("sensor.noise_m", (0.0,), trials=1, sizes=(1,), methods=("cfgd",), decisions=("averaged", "debiased"))
    assert sorted(t.controller.stability_estimate for _, t in both.todo()) == ["debiased"] * 3 + ["mean"] * 3
    with pytest.raises(ValueError, match="decisions are averaged, debiased, paper; got mine"):
        SweepSpec("sensor.noise_m", (0.0,), decisions=("mine",))
    records = [{**_record(0.0, "cfgd", True, 9.0, true_angle_at_lift_deg=a), "decision": d}
               for d, a in (("averaged", 6.0), ("averaged", 8.0), ("averaged", 10.0), ("paper", 12.0))]
    rows = {r["decision"]: r for r in summarise(records)}
    assert (rows["averaged"]["angle_q25_deg"], rows["averaged"]["median_angle_at_lift_deg"],
            rows["averaged"]["angle_q75_deg"]) == (7.0, 8.0, 9.0)
    assert rows["paper"]["trials"] == 1 and rows["paper"]["median_angle_at_lift_deg"] == 12.0


def test_wilson_interval():
    assert wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)


def _record(value, method, held, angle, **extra):
    return {"value": value, "method": method, "shape": "box", "size_index": 0, "trial": 0, "held": held,
            "lifted": held, "stable": held and method != "vanilla", "mean_angle_at_lift_deg": angle,
            "outcome": "lifted" if held else "not_stable",
            "time_to_stable_s": 3.0 if held else None, **extra}


def test_rows_count_success_apart_from_trials_that_could_not_run_and_name_the_angle_they_show():
    records = [_record(0.0, "cfgd", True, 9.0), _record(0.0, "cfgd", False, None),
               _record(0.0, "vanilla", True, 30.0),
               {**_record(0.0, "cfgd", False, None), "error": "worker 1 died (exit code -9)"}]
    rows = {r["method"]: r for r in summarise(records)}
    cfgd = rows["cfgd"]
    assert (cfgd["trials"], cfgd["errors"], cfgd["successes"], cfgd["success_rate"]) == (2, 1, 1, 0.5)
    assert (cfgd["success_low"], cfgd["success_high"]) == pytest.approx(wilson(1, 2))
    assert cfgd["angle_kind"] == "sensed" and cfgd["median_angle_at_lift_deg"] == 9.0
    assert cfgd["time_kind"] == "from start" and cfgd["median_adjust_time_s"] == 3.0
    assert rows["vanilla"]["success_rate"] == 1.0 and rows["vanilla"]["median_adjust_time_s"] is None
    truth = [{**r, "true_angle_at_lift_deg": 14.0 if r["held"] else None, "adjust_time_s": 0.9 if r["held"] else None}
             for r in records if "error" not in r]
    cfgd = {r["method"]: r for r in summarise(truth)}["cfgd"]
    assert (cfgd["angle_kind"], cfgd["median_angle_at_lift_deg"]) == ("true", 14.0)
    assert (cfgd["time_kind"], cfgd["median_adjust_time_s"]) == ("adjustment", 0.9)


def test_a_journal_resumes_after_a_partial_line_and_refuses_another_run(tmp_path):
    path = tmp_path / "trials.jsonl"
    with Journal(path, {"param": "sensor.noise_m", "seed": 0}) as j:
        j.append({"k": 1})
        j.append({"k": 2})
    with path.open("a") as f:
        f.write('{"k": 3, "outco')  # the run was killed while writing this line
    with pytest.raises(ValueError, match="holds trials: pass --resume"):
        Journal(path, {"param": "sensor.noise_m", "seed": 0})
    with pytest.raises(ValueError, match=r"holds another run \(a different seed\)"):
        Journal(path, {"param": "sensor.noise_m", "seed": 1}, resume=True)
    with Journal(path, {"param": "sensor.noise_m", "seed": 0}, resume=True) as j:
        assert j.records == [{"k": 1}, {"k": 2}]
        j.append({"k": 3})
    header, records, _ = read_journal(path)
    assert header == {"param": "sensor.noise_m", "seed": 0} and [r["k"] for r in records] == [1, 2, 3]
    path.write_text(path.read_text().replace('{"k": 2}', '{"k": 2'))
    with pytest.raises(ValueError, match=r"trials.jsonl:3: not a JSON line"):
        read_journal(path)


def test_a_sweep_resumed_from_a_journal_cut_short_runs_only_the_missing_trials(tmp_path):
    spec = SweepSpec("sensor.noise_m", (0.0,), trials=1, shapes=("ellipsoid",), sizes=(1,), methods=("vanilla", "cfgd"))
    path = tmp_path / "trials.jsonl"
    with ThreadPoolExecutor(1) as ex, Journal(path, spec.identity()) as journal:
        first = run_sweep(spec, FuturesEngine(ex), journal, progress=None)
    assert [(r["value"], r["method"], r["attempts"]) for r in first] == [(0.0, "vanilla", 1), (0.0, "cfgd", 1)]
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:2]) + lines[2][:40])  # killed while writing the second trial
    ran = []
    with ThreadPoolExecutor(1) as ex, Journal(path, spec.identity(), resume=True) as journal:
        engine = FuturesEngine(ex)
        submit = engine.submit
        engine.submit = lambda key, fn, arg: (ran.append(arg.method), submit(key, fn, arg))
        again = run_sweep(spec, engine, journal, progress=None)
    assert ran == ["cfgd"]

    def strip(r):
        return {k: v for k, v in r.items() if k != "wall_time_s"}
    assert [strip(r) for r in again] == [strip(r) for r in first]
    assert [strip(r) for r in read_journal(path)[1]] == [strip(r) for r in first]


@pytest.mark.slow
def test_a_tiny_sweep_writes_its_files_and_a_resume_runs_only_what_is_missing(tmp_path, capsys):
    out = tmp_path / "noise"
    args = ["sweep", "--param", "sensor.noise_m", "--values", "0", *TINY, "--out", str(out), "--json"]
    assert main(args) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["config"]["trials_run"] == 2 and first["config"]["executor"] == "local"
    rows = first["rows"]
    assert [(r["value"], r["method"], r["trials"]) for r in rows] == [(0.0, "vanilla", 1), (0.0, "cfgd", 1)]
    assert rows[1]["success_rate"] == 1.0 and rows[1]["angle_kind"] in ("sensed", "true")
    assert (out / "curves.png").stat().st_size > 10_000 and (out / "results.csv").read_text().count("\n") == 3
    trials = json.loads((out / "results.json").read_text())["trials"]
    # Killed after one trial, in the middle of writing the second: a resume runs the second only.
    lines = (out / "trials.jsonl").read_text().splitlines(keepends=True)
    (out / "trials.jsonl").write_text("".join(lines[:2]) + lines[2][:40])
    assert main(args) == 2
    assert "pass --resume" in capsys.readouterr().err
    assert main([*args, "--resume"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["config"]["trials_run"] == 1 and again["rows"] == rows

    def strip(r):
        return {k: v for k, v in r.items() if k != "wall_time_s"}
    assert [strip(r) for r in json.loads((out / "results.json").read_text())["trials"]] == [strip(r) for r in trials]
    # Another value on the same journal runs that value's trials only.
    assert main(["sweep", "--param", "sensor.noise_m", "--values", "0", "0.004", *TINY,
                 "--out", str(out), "--json", "--resume"]) == 0
    assert json.loads(capsys.readouterr().out)["config"]["trials_run"] == 2
    assert main([*args, "--resume", "--seed", "1"]) == 2
    assert "holds another run (a different seed)" in capsys.readouterr().err


@pytest.mark.slow
def test_a_killed_sweep_loses_only_the_trials_in_flight(tmp_path):
    out = tmp_path / "latency"
    cmd = [sys.executable, "-m", "reflexviz.cli", "sweep", "latency", "--values", "0", "50", *TINY,
           "--workers", "1", "--out", str(out), "--json"]
    run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=ctrl_c_reaches_it)
    journal = out / "trials.jsonl"
    end = time.monotonic() + 120
    while time.monotonic() < end and not (journal.exists() and journal.read_text().count("\n") >= 2):
        time.sleep(0.1)
    run.send_signal(signal.SIGINT)  # Ctrl-C
    _, err = run.communicate(timeout=60)
    assert run.returncode == 130 and "carry on with --resume" in err
    kept = len(read_journal(journal)[1])
    assert 1 <= kept < 4
    run = subprocess.Popen([*cmd, "--resume"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    while time.monotonic() < end and len(read_journal(journal)[1]) == kept:
        time.sleep(0.1)
    os.kill(run.pid, signal.SIGKILL)  # no goodbye: the journal has what had ended
    run.communicate(timeout=60)
    kept = len(read_journal(journal)[1])
    resumed = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    result = json.loads(resumed.stdout)
    assert result["config"]["trials_run"] == 4 - kept and sum(r["trials"] for r in result["rows"]) == 4


def test_study_and_sweep_take_the_executor_flags(capsys):
    study = parse(["study", "--executor", "dask", "--address", "tcp://10.0.0.5:8786", "--workers", "3"])
    assert (study.executor, study.address, study.workers) == ("dask", "tcp://10.0.0.5:8786", 3)
    sweep = parse(["sweep", "noise", "--executor", "ray", "--address", "10.0.0.5:6379"])
    assert (sweep.executor, sweep.address, sweep.spec().param) == ("ray", "10.0.0.5:6379", "sensor.noise_m")
    assert main(["study", "--address", "tcp://10.0.0.5:8786", "--trials", "1", "--out", "unused"]) == 2
    assert capsys.readouterr().err == "error: --address names a cluster: use it with --executor dask or --executor ray\n"


def test_the_progress_bar_shows_done_rate_and_time_to_go_and_counts_resumed_trials_apart():
    import io

    from reflexviz.studies.study import progress_bar

    stream = io.StringIO()
    show = progress_bar(40, done=20, stream=stream)
    time.sleep(0.05)
    for n in range(21, 41):
        show(n)
    shown = [line for line in re.split(r"[\r\n]", stream.getvalue()) if line.strip()]
    assert " 20/40 " in shown[0] and "?trial/s" in shown[0]  # no rate yet
    assert 3 <= len(shown) <= 7  # into a pipe: at most every 10 % (and the last again as it closes)
    last = shown[-1]
    rate = float(re.search(r"([\d.]+)trial/s", last).group(1))
    assert last.startswith("100%") and " 40/40 " in last and 0 < rate < 20 / 0.05  # this run's 20 trials only
    assert re.search(r"<\d\d:\d\d", shown[1])  # the time to go
