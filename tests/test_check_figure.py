"""``corral check --figure FILE`` and :mod:`corral.viz.check`: where and when a run violated
its requirements, or its minimum-clearance moment."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from matplotlib.patches import Polygon as MplPolygon
from matplotlib.text import Annotation

from corral import load_scenario
from corral.cli import main
from corral.geometry.rect import rectangle_corners
from corral.verify import MANIFEST, read_run, verify_run, write_manifest
from corral.viz.check import min_clearance_moment, plot_violations, write_check_figure
from tests.conftest import EXAMPLES

PAPER = EXAMPLES / "paper.toml"


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> tuple[Path, Path]:
    """The paper run, and a copy with samples 400-420 pushed 0.6 m down onto the wall."""
    base = tmp_path_factory.mktemp("checkfig")
    ok = base / "ok"
    assert main(["-q", "run", str(PAPER), "--out", str(ok), "--no-figures"]) == 0
    bad = base / "bad"
    shutil.copytree(ok, bad)
    with (bad / "abstraction.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    for i in range(400, 421):
        rows[i][2] = repr(float(rows[i][2]) - 0.6)
    with (bad / "abstraction.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    write_manifest(bad, command="run")  # the forger reseals: the check must catch the content
    return ok, bad


def _rects(arts, gid: str) -> list[np.ndarray]:
    return [a.get_xy()[:4] for a in arts if isinstance(a, MplPolygon) and a.get_gid() == gid]


def test_violations_drawn_where_and_when(runs):
    _, bad = runs
    scen = load_scenario(PAPER)
    rep = verify_run(scen, bad)
    assert not rep.ok
    rf = read_run(bad)
    arts = plot_violations(scen, rf.t, rf.states, rep)
    timed = [v for v in rep.violations if v.t is not None]
    times = sorted({v.t for v in timed})
    rects = _rects(arts, "violation")
    assert len(rects) == len(times) >= 2
    labels = [a.get_text() for a in arts if isinstance(a, Annotation)]
    assert len(labels) == len(times)
    for v in timed:  # every violation: its time and what was hit in a label ...
        label = next(lab for lab in labels if lab.startswith(f"t={v.t:.2f} s"))
        assert v.kind in label and (v.where or "-").split()[0] in label
        if v.state is not None:  # ... and the true rectangle at its state
            assert any(np.allclose(R, rectangle_corners(v.state), atol=1e-12) for R in rects)
    hit = [v for v in timed if v.kind in ("collision", "clearance")]
    assert hit and all(f"{v.kind}: {v.where}" in " ".join(labels) for v in hit)


def test_pass_shows_the_minimum_clearance_moment(runs):
    ok, _ = runs
    scen = load_scenario(PAPER)
    rep = verify_run(scen, ok)
    assert rep.ok
    rf = read_run(ok)
    m = min_clearance_moment(scen, rf.t, rf.states)
    assert m.clearance == rep.min_clearance  # the same dense samples as the check
    assert rf.t[0] <= m.t <= rf.t[-1] and m.where
    at = rep.extra["min_clearance_at"]  # and the same sample as the check reports
    assert at["t"] == m.t
    np.testing.assert_allclose(at["state"], m.state, rtol=0, atol=1e-12)
    arts = plot_violations(scen, rf.t, rf.states, rep)
    assert _rects(arts, "violation") == []
    (rect,) = _rects(arts, "min_clearance")
    np.testing.assert_allclose(rect, rectangle_corners(m.state), atol=1e-12)
    label = next(a.get_text() for a in arts if isinstance(a, Annotation))
    assert f"{rep.min_clearance:.4g} m" in label and f"t={m.t:.2f} s" in label


def test_cli_check_figure(runs, tmp_path, capsys):
    ok, bad = runs
    f_ok = tmp_path / "ok.png"
    assert main(["-q", "check", str(PAPER), str(ok), "--figure", str(f_ok)]) == 0
    assert f_ok.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    f_bad = tmp_path / "bad.svg"
    assert main(["-q", "check", str(PAPER), str(bad), "--figure", str(f_bad)]) == 4
    text = f_bad.read_text()
    assert "<svg" in text and "collision" in text
    capsys.readouterr()
    assert main(["-q", "check", str(PAPER), str(ok), "--figure", str(tmp_path / "x.docx")]) == 2
    err = capsys.readouterr().err
    assert "--figure" in err and "x.docx" in err and len(err.strip().splitlines()) == 1
    assert main(["-q", "check", str(PAPER), str(ok), "--figure",
                 str(tmp_path / "missing" / "f.png")]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.svg", "ok.png"]


def test_figure_in_the_run_folder_keeps_it_checkable(runs, tmp_path):
    ok, _ = runs
    d = tmp_path / "run"
    shutil.copytree(ok, d)
    assert main(["-q", "check", str(PAPER), str(d), "--figure", str(d / "check.png")]) == 0
    assert "check.png" in json.loads((d / MANIFEST).read_text())["files"]
    assert main(["-q", "check", str(PAPER), str(d)]) == 0


def test_figure_write_is_atomic(runs, tmp_path, monkeypatch):
    ok, _ = runs
    scen = load_scenario(PAPER)
    rep = verify_run(scen, ok)
    target = tmp_path / "f.pdf"
    target.write_bytes(b"old")

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("corral.fileio.os.replace", boom)
    with pytest.raises(OSError):
        write_check_figure(scen, ok, rep, target)
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["f.pdf"]
