"""Progress: one bar over all runs in simulated seconds with an ETA on a terminal; elsewhere a
line per phase and about every 10 % of its runs, with the ETA; validate's total counts every
run, the ablation's included, before the first, and its phases are each said."""

from __future__ import annotations

import io
import re

import numpy as np

from fes_mujoco import cli
from fes_mujoco.gait.template import load_template
from fes_mujoco.studies import io as study_io
from fes_mujoco.studies import validate as validate_module
from fes_mujoco_controllers.optimal import OcpSolution


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_bar_on_a_terminal_with_totals_and_eta():
    out = Terminal()
    p = study_io.Progress([2.0, 6.0], stream=out)
    p.begin("first")
    p(500, 1000)
    p(1000, 1000)
    p.begin("second")
    p(1500, 3000)
    p.close()
    text = out.getvalue()
    assert "[1/2] first" in text and "[2/2] second" in text
    assert "1.0/8.0 sim s" in text and "5.0/8.0 sim s" in text  # 2 s done + half of 6 s
    assert re.search(r"\[\d\d:\d\d<\d\d:\d\d\]", text)  # elapsed < remaining


class Clock:
    """A fake monotonic clock, moved by hand."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_lines_without_a_terminal_every_tenth_of_a_phase_with_eta():
    out, clock = io.StringIO(), Clock()  # StringIO is not a terminal
    durations = [1.0] * 10 + [3.0] * 20 + [2.0] * 5
    p = study_io.Progress(durations, stream=out, clock=clock)
    assert not p.enabled and p.lines
    p.phase("first", runs=10)
    for k in range(10):
        p.begin(f"a{k}")
        clock.now += 2.0  # 2 s of wall per sim s
        p(1000, 1000)
    p.phase("second", runs=20, about="the long ones")
    for k in range(20):
        p.begin(f"b{k}")
        clock.now += 1.5 if k < 10 else 4.5  # slower in its second half
        p(1500, 3000)  # half way: not done
    p.end_phase("a note")
    p.phase("solves", items=3, unit="solves")
    for _ in range(3):
        clock.now += 60.0
        p.advance()
    p.phase("report")
    clock.now += 1.0
    p.close()
    lines = out.getvalue().splitlines()
    assert all(study_io.is_progress_line(line) for line in lines)
    lines = [line.removeprefix("fes-mujoco: ") for line in lines]
    first = [line for line in lines if line.startswith("[first]")]
    # start, one line a run (10 % of 10 runs is 1), done
    assert first[0] == "[first] start, 10 runs, 10 sim s"
    assert len(first) == 1 + 10 + 1
    assert first[1] == "[first] 1/10 runs (10 %), 2 s elapsed, ETA 18 s"
    assert first[5] == "[first] 5/10 runs (50 %), 10 s elapsed, ETA 10 s"
    assert first[10] == "[first] 10/10 runs (100 %), 20 s elapsed, ETA 0 s"
    assert first[11] == "[first] done, 10/10 runs in 20 s"
    second = [line for line in lines if line.startswith("[second]")]
    assert second[0] == "[second] start, 20 runs, 60 sim s; the long ones"
    # a line every 2 runs; a run is done when the next begins, the last when its phase ends
    assert [line.split(" runs")[0] for line in second[1:-1]] == [
        f"[second] {k}/20" for k in range(2, 21, 2)]
    # after 10 runs (each 1.5 s but the 10th, counted done at the 11th's start, ...): the
    # rate of the runs done, in sim s, projects the rest
    assert second[5] == "[second] 10/20 runs (50 %), 15 s elapsed, ETA 15 s"
    assert second[-1] == "[second] done, 20/20 runs in 1 min 00 s; a note"
    solves = [line for line in lines if line.startswith("[solves]")]
    assert solves == ["[solves] start, 3 solves", "[solves] 1/3 solves (33 %), 1 min 00 s "
                      "elapsed, ETA 2 min 00 s", "[solves] 2/3 solves (67 %), 2 min 00 s "
                      "elapsed, ETA 1 min 00 s", "[solves] 3/3 solves (100 %), 3 min 00 s "
                      "elapsed, ETA 0 s", "[solves] done, 3/3 solves in 3 min 00 s"]
    assert lines[-2:] == ["[report] start", "[report] done, in 1 s"]


def test_lines_about_every_tenth_of_many_runs_on_a_cluster():
    out, clock = io.StringIO(), Clock()
    p = study_io.Progress([1.0] * 240, stream=out, clock=clock)
    p.finished("resumed", 40)  # before the phase: not in its count, nor in its rate
    p.phase("runs", runs=200)
    for _ in range(20):  # batches of 10 runs as they come back
        clock.now += 5.0
        p.finished("batch", 10)
    p.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 1 + 10 + 1
    assert "[runs] 20/200 runs (10 %), 10 s elapsed, ETA 1 min 30 s" in lines[1]
    assert "[runs] done, 200/200 runs in 1 min 40 s" in lines[-1]
    out = io.StringIO()  # batches that straddle the tenths: still one line a tenth at most
    p = study_io.Progress([1.0] * 200, stream=out, clock=clock)
    p.phase("runs", runs=200)
    for _ in range(8):
        p.finished("batch", 25)
    p.close()
    counts = [line.split("] ")[1].split(" ")[0] for line in out.getvalue().splitlines()[1:-1]]
    assert counts == [f"{25 * k}/200" for k in range(1, 9)]


def test_no_lines_on_a_terminal_and_no_bar_elsewhere():
    out = Terminal()
    p = study_io.Progress([1.0], stream=out)
    p.phase("runs", runs=1)
    p.begin("run")
    p(1, 1)
    p.close()
    assert "fes-mujoco:" not in out.getvalue() and "[1/1] run" in out.getvalue()
    out = io.StringIO()
    p = study_io.Progress([1.0], stream=out)
    p.begin("run")
    p(1, 1)
    p.close()
    assert out.getvalue() == ""  # no phase, no lines (``run``: its own last line says it)


def test_duration_text():
    assert [study_io.duration_text(s) for s in (0.4, 59.4, 60, 125, 3599, 3720)] == [
        "0 s", "59 s", "1 min 00 s", "2 min 05 s", "59 min 59 s", "1 h 02 min"]


def test_validate_knows_its_whole_total_before_the_first_run(tmp_path, monkeypatch, capsys):
    seen = []

    class Spy(study_io.Progress):
        def __init__(self, durations, **kw):
            super().__init__(durations, **kw)
            seen.append(self)

    monkeypatch.setattr(validate_module, "Progress", Spy)
    monkeypatch.setattr(validate_module, "ABLATIONS", validate_module.ABLATIONS[:2])
    monkeypatch.setattr(validate_module, "ABLATION_SCENARIOS",
                        validate_module.ABLATION_SCENARIOS[:1])  # fixed
    monkeypatch.setattr(validate_module, "NOISE_ABLATIONS", ())
    timings = {}
    validate_module.validate(["replayed_grf"], tmp_path, quick=True, seeds=1,
                             controllers=("afsmc",), figures=False, envelope=False,
                             timings=timings)
    (p,) = seen  # the ablation rows are afsmc's, so they run with it
    assert list(timings["phases_s"]) == ["runs", "ablation", "report"]  # bench --validate's
    assert timings["phases_s"] == p.phase_s and all(v >= 0 for v in p.phase_s.values())
    assert set(timings["runs_summed_s"]) == {"setup", "loops", "companions", "recordings",
                                             "figures"}
    assert timings["runs_summed_s"]["loops"] > 0
    assert len(p.durations) == 4 + 2 and p.run == 6  # every begin was counted up front
    strides = sum(validate_module.QUICK_STRIDES.values()) + 2 * 2  # ablations: fixed's 2
    assert abs(p.total - strides * p.durations[0] / 2) < 1e-9
    said = [line.removeprefix("fes-mujoco: ") for line in capsys.readouterr().err.splitlines()
            if line.startswith("fes-mujoco: ")]
    phases = [line[1:line.index("]")] for line in said if "] start" in line]
    assert phases == ["runs", "ablation", "report"]  # no optimal rows: no solves phase
    assert [line for line in said if line.startswith("[runs] ")][-2].startswith(
        "[runs] 4/4 runs (100 %)")
    done = next(line for line in said if line.startswith("[runs] done"))
    assert "summed over the runs: setup" in done and "convergence companions" in done
    assert any(line.startswith("[ablation] done, 2/2 runs in ") for line in said)


def test_version(capsys):
    try:
        cli.main(["--version"])
    except SystemExit as exc:
        assert exc.code == 0
    from fes_mujoco import __version__

    assert capsys.readouterr().out.strip() == f"fes-mujoco {__version__}"


threads_of = []  # the threads each fake solve was given


def _fake_solve(calls):
    """A stand-in for IPOPT: a deterministic small command of the problem's length."""
    def solve(model, inputs, lambda_oc, threads=1):
        calls.append(lambda_oc)
        threads_of.append(threads)
        n = len(inputs.q_ref) - 1
        u = 0.1 * np.sin(np.arange(2 * n, dtype=float)).reshape(n, 2) * (1 + lambda_oc)
        return OcpSolution(u, np.zeros((n + 1, 8)), 1.0, 2.0, 0.0, 12.5, 3, "fake", 10, 5)
    return solve


def test_validate_solves_what_the_cache_lacks_once_each_before_the_runs(tmp_path,
                                                                        monkeypatch):
    """One solve per missing solution (two rows' scenarios share one), said as a phase; a
    second time none; and a run that reads a solution solved in that phase gives the result of
    a run that solves it itself (but for the timing and the cache flag)."""
    from fes_mujoco.sim import optimal_setup as ocp
    from fes_mujoco.studies.engine import Engine, default_workers
    from fes_mujoco.studies.runner import RunSpec, execute

    calls = []
    monkeypatch.setattr(ocp, "solve", _fake_solve(calls))
    monkeypatch.setenv("FES_MUJOCO_CACHE", str(tmp_path / "a"))
    specs = [RunSpec(controller=c, scenario=s, seed=k, strides=1)
             for c in ("optimal_lambda0", "optimal_lambda0.001", "afsmc")
             for s in ("fixed", "time_varying") for k in (0, 1)]
    out = io.StringIO()
    progress = study_io.Progress([1.0] * len(specs), stream=out)
    with Engine(workers=0) as engine:
        validate_module.solve_missing(specs, None, load_template(), engine, progress)
        validate_module.solve_missing(specs, None, load_template(), engine, progress)
        validate_module.solve_missing(specs, None, load_template(), engine, progress,
                                      resolve=True)  # the runs solve again, not this phase
    assert sorted(calls) == [0.0, 0.001]
    assert "--resolve: each optimal-control run solves again" in out.getvalue()
    lines = out.getvalue().splitlines()
    assert lines[0] == ("fes-mujoco: [optimal-control solves] start, 2 solves; 0 of 2 "
                        "solutions cached")
    assert lines[3].startswith("fes-mujoco: [optimal-control solves] done, 2/2 solves in ")
    threads = max(1, default_workers() // 2)  # this machine's cores shared by the 2 solves
    assert lines[3].endswith(f"IPOPT 25.0 s summed, {threads} thread(s) a solve")
    assert threads_of[-2:] == [threads, threads]
    assert lines[4] == ("fes-mujoco: [optimal-control solves] start, 0 solves; 2 of 2 "
                        "solutions cached")
    after = execute(specs[2], inputs={}).result  # time_varying, from the cache
    monkeypatch.setenv("FES_MUJOCO_CACHE", str(tmp_path / "b"))
    itself = execute(specs[2], inputs={}).result
    assert len(calls) == 3
    for r in (after, itself):
        r.pop("timing")
    assert after["config"]["controller"]["open_loop"].pop("cached") is True
    assert itself["config"]["controller"]["open_loop"].pop("cached") is False
    for r in (after, itself):
        r["config"]["controller"]["open_loop"].pop("file")
    assert after == itself


def test_the_solves_share_the_workers_that_would_wait_for_them():
    assert validate_module.solve_threads(8, 2) == 4
    assert validate_module.solve_threads(2, 1) == 2
    assert validate_module.solve_threads(2, 2) == 1
    assert validate_module.solve_threads(3, 2) == 1
    assert validate_module.solve_threads(1, 5) == 1
    assert validate_module.solve_threads(4, 0) == 4
