"""Progress: one bar over all runs in simulated seconds with an ETA on a terminal, silent
elsewhere; validate's total counts every run, the ablation's included, before the first."""

from __future__ import annotations

import io
import re

from fes_mujoco import cli
from fes_mujoco.studies import io as study_io
from fes_mujoco.studies import validate as validate_module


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


def test_silent_when_not_a_terminal(capsys):
    p = study_io.Progress([1.0])
    p.begin("run")
    p(1, 1)
    p.close()
    assert capsys.readouterr().err == ""


def test_validate_knows_its_whole_total_before_the_first_run(tmp_path, monkeypatch):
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
    validate_module.validate(["replayed_grf"], tmp_path, quick=True, seeds=1,
                             controllers=("afsmc",), figures=False, envelope=False)
    (p,) = seen  # the ablation rows are afsmc's, so they run with it
    assert len(p.durations) == 4 + 2 and p.run == 6  # every begin was counted up front
    strides = sum(validate_module.QUICK_STRIDES.values()) + 2 * 2  # ablations: fixed's 2
    assert abs(p.total - strides * p.durations[0] / 2) < 1e-9


def test_version(capsys):
    try:
        cli.main(["--version"])
    except SystemExit as exc:
        assert exc.code == 0
    from fes_mujoco import __version__

    assert capsys.readouterr().out.strip() == f"fes-mujoco {__version__}"
