"""``corral view``: the self-contained page, its data, and the page itself in headless Chromium.

The browser tests load ``view.html`` from a file URL with ``chromium --headless --dump-dom``;
the page's test hook reads ``location.hash`` (``#t=20&slice=2&hover=x,y``), drives the real
controls (the time slider's ``input`` event, a ``mousemove`` on the map) and writes what it
rendered into ``<pre id="state">`` as JSON. They skip when Chromium is missing, except under
``CI=true`` (``.ci/run`` installs Debian's ``chromium``), where they fail.
"""

from __future__ import annotations

import base64
import csv
import html
import json
import math
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

from corral import load_scenario
from corral.cli import main
from corral.geometry.hpoly import chebyshev_ball
from corral.geometry.polygon import polygon_from_halfplanes
from corral.geometry.rect import clearance, rectangle_corners
from corral.pipeline import plan_scenario
from corral.verify import MANIFEST, write_manifest
from corral.viz.check import exact_clearance
from corral.viz.view import DATA_MARK, encode_array, render_view, view_payload, write_view
from tests.conftest import EXAMPLES

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
BROWSER_TIMEOUT = 90  # s, one page load (a loaded CI machine; a page normally takes ~1 s)


# ------------------------------------------------------------------ helpers

def _browser() -> str:
    if CHROMIUM is None:
        if os.environ.get("CI") == "true":
            pytest.fail("chromium is not installed but CI=true (.ci/run installs it)")
        pytest.skip("chromium is not installed (apt-get install chromium)")
    return CHROMIUM


def page_state(page: Path, hash_: str = "", *, budget_ms: int = 1500,
               size: str = "1400,950") -> dict:
    """Load ``page`` (with ``#hash_``) in headless Chromium; return the page's state JSON."""
    exe = _browser()
    url = page.resolve().as_uri() + (f"#{hash_}" if hash_ else "")
    with tempfile.TemporaryDirectory() as profile:
        proc = subprocess.run(
            [exe, "--headless", "--no-sandbox", "--disable-gpu",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--no-first-run", "--no-default-browser-check", f"--user-data-dir={profile}",
             f"--window-size={size}", f"--virtual-time-budget={budget_ms}", "--dump-dom", url],
            capture_output=True, text=True, timeout=BROWSER_TIMEOUT)
    found = re.findall(r'<pre id="state">(.*?)</pre>', proc.stdout, re.S)
    assert found and found[-1], (f"no state in the dumped page (exit {proc.returncode}): "
                                 f"{proc.stderr[-2000:]}")
    return json.loads(html.unescape(found[-1]))


def _rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as fh:
        return list(csv.reader(fh))


def _csv_run(d: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows = _rows(d / "abstraction.csv")[1:]
    V = np.array([[float(x) for x in r[:6]] for r in rows])
    return V[:, 0], V[:, 1:6], np.array([int(r[6]) for r in rows])


def _decode(o: dict) -> np.ndarray:
    dt = {"f8": "<f8", "f4": "<f4", "i4": "<i4"}[o["dtype"]]
    return np.frombuffer(base64.b64decode(o["b64"]), dtype=dt).reshape(o["shape"])


def _view(scenario: Path, d: Path, *extra: str) -> int:
    return main(["-q", "view", str(scenario), str(d), *extra])


# ------------------------------------------------------------------ fixtures

@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    """The paper run, never viewed (tests copy it)."""
    d = tmp_path_factory.mktemp("view") / "pristine"
    assert main(["-q", "run", str(EXAMPLES / "paper.toml"), "--out", str(d),
                 "--no-figures"]) == 0
    return d


@pytest.fixture(scope="module")
def paper_run(pristine, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("view") / "paper-run"
    shutil.copytree(pristine, d)
    assert _view(EXAMPLES / "paper.toml", d) == 0
    return d


@pytest.fixture(scope="module")
def room_plan(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("view") / "room-plan"
    assert main(["-q", "plan", str(EXAMPLES / "room_32_32_4.toml"), "--out", str(d),
                 "--no-figures", "--coverage-samples", "0"]) == 0
    assert _view(EXAMPLES / "room_32_32_4.toml", d) == 0
    return d


@pytest.fixture(scope="module")
def bad_run(pristine, tmp_path_factory) -> Path:
    """The paper run with samples 400-420 pushed 0.6 m in -y: onto the bottom wall (the
    forger rewrites the manifest too: the check must catch the content)."""
    d = tmp_path_factory.mktemp("view") / "bad-run"
    shutil.copytree(pristine, d)
    rows = _rows(d / "abstraction.csv")
    for i in range(400, 421):
        rows[i][2] = repr(float(rows[i][2]) - 0.6)
    with (d / "abstraction.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    write_manifest(d, command="run")
    assert _view(EXAMPLES / "paper.toml", d) == 0  # the page is written, violations marked
    return d


def _doc(page: Path) -> dict:
    text = page.read_text()
    m = re.search(r'<script type="application/json" id="corral-data">(.*?)</script>', text, re.S)
    assert m
    return json.loads(m.group(1))


# ------------------------------------------------------------------ the file

def test_page_is_self_contained(paper_run):
    text = (paper_run / "view.html").read_text()
    assert DATA_MARK not in text
    # nothing fetched from anywhere: no external src/href, no script or style files, no imports
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", text, re.I)
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.I)
    assert not re.search(r"<link\b", text, re.I)
    assert "@import" not in text
    assert not re.search(r"\burl\(\s*['\"]?(https?:)?//", text, re.I)
    assert not re.search(r"\b(fetch|XMLHttpRequest|importScripts|WebSocket)\s*\(", text)


def test_page_data_is_the_plan_and_the_run(paper_run, paper_planned):
    doc = _doc(paper_run / "view.html")
    plan = json.loads((paper_run / "plan.json").read_text())
    P = doc["plan"]
    assert P["cells"]["count"] == plan["cells"]
    assert [r["cell"] for r in P["route"]] == [p["cell"] for p in plan["path"]]
    assert sum(r["edge"] == "rotational" for r in P["route"]) == plan["rotations"]
    planned = paper_planned
    rs = _decode(P["cells"]["row_start"])
    A, b = _decode(P["cells"]["A"]), _decode(P["cells"]["b"])
    for c in (0, plan["start_cell"], len(planned.cspace.cells) - 1):
        cell = planned.cspace.cells[c]
        np.testing.assert_array_equal(A[rs[c]:rs[c + 1]], cell.A)
        np.testing.assert_array_equal(b[rs[c]:rs[c + 1]], cell.b)
    np.testing.assert_array_equal(_decode(P["cells"]["cost_to_go"]), planned.plan.cost_to_go)
    t, S, cells = _csv_run(paper_run)
    R = doc["run"]
    np.testing.assert_array_equal(_decode(R["t"]), t)
    np.testing.assert_array_equal(_decode(R["states"]), S)
    np.testing.assert_array_equal(_decode(R["cell"]), cells)
    scen = load_scenario(EXAMPLES / "paper.toml")
    np.testing.assert_allclose(_decode(R["clearance"]), clearance(S, scen.workspace.blocked),
                               rtol=0, atol=0)  # every centre inside: plain shapely distance
    np.testing.assert_array_equal(exact_clearance(S, scen), clearance(S, scen.workspace.blocked))
    assert R["check"]["ok"] and R["violations"] == []
    assert R["robot_count"] == 9 and _decode(R["robots"]).shape == (len(t), 9, 2)


def test_violations_are_embedded(bad_run):
    R = _doc(bad_run / "view.html")["run"]
    assert not R["check"]["ok"]
    kinds = {v["kind"] for v in R["violations"]}
    assert kinds & {"collision", "clearance"}
    hit = [v for v in R["violations"] if v["kind"] in ("collision", "clearance")]
    t, S, _ = _csv_run(bad_run)
    # file rows 400-420 are data samples 399-419 (row 0 is the header); the dense check may
    # find the violation on the segments into and out of the forged stretch: t[398] .. t[420]
    assert all(t[398] <= v["t"] <= t[420] for v in hit)


def test_data_cannot_close_the_script(tmp_path, paper_planned):
    doc = view_payload(paper_planned)
    doc["plan"]["name"] = "</script><script>window.PWNED=1</script><!--"
    text = render_view(doc)
    body = text.split('id="corral-data">', 1)[1]
    assert body.index("</script>") > body.index("window.PWNED")  # escaped: no early close
    assert json.loads(body.split("</script>", 1)[0])["plan"]["name"] == doc["plan"]["name"]


def test_robots_beyond_the_page_bound_are_left_out(pristine, paper_planned, monkeypatch,
                                                    caplog):
    import corral.viz.view as view

    monkeypatch.setattr(view, "MAX_ROBOT_POSITIONS", 9 * 1000)  # the run has 1195 x 9
    doc = view.view_payload(paper_planned, pristine)
    assert doc["run"]["robots"] is None and doc["run"]["robot_count"] == 0
    assert "MAX_ROBOT_POSITIONS" in caplog.text


def test_encode_array_round_trip():
    a = np.array([[1.5, -np.inf], [np.pi, 1e-300]])
    np.testing.assert_array_equal(_decode(encode_array(a, "f8")), a)
    np.testing.assert_array_equal(_decode(encode_array([3, -1], "i4")), [3, -1])


# ------------------------------------------------------------------ errors

def test_view_keeps_the_folder_checkable(paper_run, capsys):
    man = json.loads((paper_run / MANIFEST).read_text())
    assert "view.html" in man["files"] and man["complete"] is True
    assert main(["-q", "check", str(EXAMPLES / "paper.toml"), str(paper_run)]) == 0
    assert _view(EXAMPLES / "paper.toml", paper_run) == 0  # again: the page is replaced
    assert main(["-q", "check", str(EXAMPLES / "paper.toml"), str(paper_run)]) == 0


def test_view_refuses_a_folder_without_manifest(pristine, tmp_path, capsys):
    d = tmp_path / "copy"
    shutil.copytree(pristine, d)
    (d / MANIFEST).unlink()
    assert _view(EXAMPLES / "paper.toml", d) == 2
    assert "manifest" in capsys.readouterr().err
    assert not (d / "view.html").exists()


def test_view_refuses_a_folder_of_another_plan(pristine, tmp_path, capsys):
    d = tmp_path / "copy"
    shutil.copytree(pristine, d)
    # same C-space, other costs: another route
    code = _view(EXAMPLES / "paper_rotation_cost2.toml", d)
    err = capsys.readouterr().err
    assert code == 2
    assert "plan.json" in err and "[path]" in err and len(err.strip().splitlines()) == 1
    assert not (d / "view.html").exists()
    assert not list(d.glob(".view.html.*"))


@pytest.mark.parametrize("damage", ["missing", "garbled", "csv"])
def test_view_bad_folder(pristine, tmp_path, capsys, damage):
    d = tmp_path / "copy"
    shutil.copytree(pristine, d)
    if damage == "missing":
        (d / "plan.json").unlink()
    elif damage == "garbled":
        (d / "plan.json").write_text("{not json")
    else:
        (d / "abstraction.csv").write_text("t,x,y\n1,2,3\n")
    code = _view(EXAMPLES / "paper.toml", d)
    err = capsys.readouterr().err
    assert code == 2, err
    assert ("plan.json" if damage != "csv" else "abstraction.csv") in err
    assert "Traceback" not in err
    assert not (d / "view.html").exists()


def test_view_bad_out(paper_run, tmp_path, capsys):
    code = _view(EXAMPLES / "paper.toml", paper_run, "--out", str(tmp_path / "no" / "v.html"))
    assert code == 2
    assert "--out" in capsys.readouterr().err


def test_view_of_a_lazy_plan(tmp_path):
    d = tmp_path / "lazy"
    assert main(["-q", "plan", str(EXAMPLES / "doorway.toml"), "--out", str(d), "--lazy",
                 "--no-figures", "--coverage-samples", "0"]) == 0
    assert json.loads((d / "plan.json").read_text())["complete"] is False
    assert _view(EXAMPLES / "doorway.toml", d) == 0  # rebuilt lazily by itself
    P = _doc(d / "view.html")["plan"]
    assert P["complete"] is False
    assert P["cells"]["count"] == json.loads((d / "plan.json").read_text())["cells"]


def test_write_view_leaves_nothing_on_failure(tmp_path, paper_planned, monkeypatch):
    doc = view_payload(paper_planned)
    target = tmp_path / "v.html"

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("corral.fileio.os.replace", boom)
    with pytest.raises(OSError):
        write_view(doc, target)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ in the browser

def test_browser_time_slider_moves_the_rectangle(paper_run):
    t, S, cells = _csv_run(paper_run)
    scen = load_scenario(EXAMPLES / "paper.toml")
    for when in (20.0, 47.3):
        st = page_state(paper_run / "view.html", f"t={when}")
        assert st["ready"] and st["errors"] == []
        i = int(np.searchsorted(t, when, side="right") - 1)  # the last sample at or before
        assert st["index"] == i and st["t"] == t[i]
        np.testing.assert_allclose(st["corners"], rectangle_corners(S[i]), rtol=0, atol=1e-12)
        v = st["view"]  # drawn where the world-to-screen transform puts the true corners
        px = np.column_stack([v["ox"] + v["s"] * rectangle_corners(S[i])[:, 0],
                              v["oy"] - v["s"] * rectangle_corners(S[i])[:, 1]])
        np.testing.assert_allclose(st["corners_px"], px, atol=1e-9)
        assert 0 <= px[:, 0].min() and px[:, 0].max() <= v["W"]
        assert 0 <= px[:, 1].min() and px[:, 1].max() <= v["H"]
        # the canvas really holds the rectangle's stroke at its first edge's middle
        rgba = st["rect_edge_rgba"]
        want = [int(st["rect_stroke"][k:k + 2], 16) for k in (1, 3, 5)]
        assert rgba[3] == 255, rgba
        assert max(abs(a - w) for a, w in zip(rgba[:3], want, strict=True)) <= 8, rgba
        assert st["cell"] == cells[i]
        assert st["clearance"] == pytest.approx(
            float(clearance(S[i:i + 1], scen.workspace.blocked)[0]), abs=1e-12)
        assert f"cell {cells[i]} " in st["now_text"]
        assert st["robots_drawn"] == 9
        rows = np.loadtxt(paper_run / "robots.csv", delimiter=",", skiprows=1)
        r0 = rows[(rows[:, 0] == t[i]) & (rows[:, 1] == 0)][0]
        np.testing.assert_allclose(st["robot0"], r0[2:4], rtol=0, atol=0)
        assert st["plot_clearance"] == st["clearance"]


def test_browser_follow_and_hover(paper_run, paper_planned):
    t, S, cells = _csv_run(paper_run)
    i = int(np.searchsorted(t, 20.0, side="right") - 1)
    # the roundest route cell: its Chebyshev ball holds the pixel the hover lands on
    cell = max((paper_planned.cspace.cells[c] for c in paper_planned.plan.route),
               key=lambda c: c.radius)
    c = cell.index
    x, y, w, h = (float(v) for v in cell.center)
    st = page_state(paper_run / "view.html",
                    f"slice={cell.slice}&w={w!r}&h={h!r}&hover={x!r},{y!r}")
    assert st["errors"] == []
    assert st["slice"] == cell.slice and st["w"] == w and st["h"] == h
    hv = st["hover"]
    assert c in hv["cells"]  # the hover, a pixel from the Chebyshev centre, finds the cell
    assert abs(hv["x"] - x) < 2 / st["view"]["s"] and abs(hv["y"] - y) < 2 / st["view"]["s"]
    for k in hv["cells"]:
        assert paper_planned.cspace.cells[k].contains([hv["x"], hv["y"], w, h],
                                                      tol=paper_planned.scenario.tol)[0]
    first = paper_planned.cspace.cells[hv["cells"][0]]
    succ = int(paper_planned.plan.successor[first.index])
    assert hv["successor"] == succ
    assert f"district {first.district}" in hv["text"]
    assert f"cost-to-go {paper_planned.plan.cost_to_go[first.index]:.4f}" in hv["text"]
    # follow: slice and shape of the current sample (the shape snapped to 1/400 of its range)
    st = page_state(paper_run / "view.html", "t=20&follow=1")
    assert st["follow"] and st["slice"] == paper_planned.cspace.cells[cells[i]].slice
    box = paper_planned.scenario.abstraction.shape_vertices
    step = (box[:, 0].max() - box[:, 0].min()) / 400
    assert abs(st["w"] - S[i, 3]) <= step / 2 + 1e-12


def test_browser_cells_cut_at_a_shape(room_plan):
    """The page's cuts of a slice at (w, h) are the cells' exact 2-D sections."""
    planned = plan_scenario(load_scenario(EXAMPLES / "room_32_32_4.toml"))
    cs, tol = planned.cspace, planned.scenario.tol
    k, w, h = 1, 0.42, 0.77
    st = page_state(room_plan / "view.html", f"slice={k}&w={w}&h={h}")
    assert st["errors"] == [] and "index" not in st  # a plan folder: no run
    drawn = set(st["cells_drawn_ids"])
    area = 0.0
    for c in cs.cells:
        if c.slice != k:
            continue
        G, e = c.A[:, :2], c.b - c.A[:, 2:] @ np.array([w, h])
        nz = np.linalg.norm(G, axis=1) > 0
        if np.any(e[~nz] < -tol.feas):
            ctr, r = None, -1.0
        else:
            ctr, r = chebyshev_ball(G[nz], e[nz])
        if ctr is not None and r > tol.min_radius:
            assert c.index in drawn, f"cell {c.index} (radius {r}) not drawn"
            Pv = polygon_from_halfplanes(G[nz], e[nz], tol=tol)
            x, yv = Pv[:, 0], Pv[:, 1]
            area += 0.5 * abs(np.dot(x, np.roll(yv, -1)) - np.dot(yv, np.roll(x, -1)))
        elif ctr is None:
            assert c.index not in drawn, f"cell {c.index} is empty at ({w}, {h}) but drawn"
    assert st["cells_drawn_area"] == pytest.approx(area, rel=1e-9)


@pytest.mark.parametrize("name, options", [("blocked", []), ("blocked_diagonal", []),
                                           ("paper_voronoi", ["--lazy"])])
def test_browser_other_examples(name, options, tmp_path):
    """The examples not loaded above, as plan folders (two of them without a path; the
    Voronoi example's 1768-cell build takes 10 s here, so lazily)."""
    d = tmp_path / name
    code = main(["-q", "plan", str(EXAMPLES / f"{name}.toml"), "--out", str(d), "--no-figures",
                 "--coverage-samples", "0", *options])
    assert code == (3 if name.startswith("blocked") else 0)
    assert _view(EXAMPLES / f"{name}.toml", d) == 0
    st = page_state(d / "view.html")
    assert st["errors"] == [] and st["cells_drawn"] > 0
    scen = load_scenario(EXAMPLES / f"{name}.toml")
    doc = _doc(d / "view.html")
    assert scen.abstraction.num_slices == len(doc["plan"]["slices"])
    sl = doc["plan"]["slices"][st["slice"]]  # the page opens on a slice holding the start
    assert (scen.start.theta - sl["lo"]) % (2 * math.pi) <= sl["hi"] - sl["lo"] + scen.tol.angle
    if name.startswith("blocked"):
        assert st["status"] == "no_path" and "no path" in st["plan_text"]
        assert doc["plan"]["route"] == [] and doc["plan"]["message"]


def test_browser_violations_marked(bad_run):
    doc = _doc(bad_run / "view.html")
    with_state = [v for v in doc["run"]["violations"] if v["state"] is not None]
    hit = next(v for v in with_state if v["kind"] in ("collision", "clearance"))
    t, _, _ = _csv_run(bad_run)
    # the page shows the sample at or before a time; the violation may lie inside the segment
    # into the forged stretch, so look at the first sample at or after it (a forged one)
    t_show = float(t[np.searchsorted(t, hit["t"])])
    assert t_show <= t[419]
    st = page_state(bad_run / "view.html", f"t={t_show!r}")
    assert st["errors"] == []
    assert st["violations_marked"] == len(with_state) > 0
    assert st["clearance"] < st["required_clearance"]  # a forged sample: on the wall
    assert st["rect_stroke"] == "#c0392b"  # drawn red


def test_browser_play(paper_run):
    st = page_state(paper_run / "view.html", "play=1", budget_ms=3000)
    # 3 s of (virtual) time at the default 5x: about 15 s of the run
    assert st["errors"] == [] and st["playing"] and 5 < st["t"] < 30, st["t"]
    t, S, _ = _csv_run(paper_run)
    np.testing.assert_allclose(st["corners"], rectangle_corners(S[st["index"]]), atol=1e-12)


def _synthetic_doc(paper_planned, n_side: int = 100, slices: int = 4) -> dict:
    """A document of ``slices`` x ``n_side`` x ``n_side / 2`` cells (20 000 by default) of 8
    rows each, on the paper's scene scaled up: a stress test of the page, not a plan."""
    doc = view_payload(paper_planned)
    P = doc["plan"]
    ny = n_side // 2
    xs, ys = np.meshgrid(np.arange(n_side, dtype=float), np.arange(ny, dtype=float),
                         indexing="ij")
    x0, y0 = xs.ravel(), ys.ravel()
    m = len(x0)
    r2 = 1 / math.sqrt(2)
    rows_A, rows_b = [], []
    for a, bfun in (([-1, 0, 0, 0], lambda: -x0), ([1, 0, 0, 0], lambda: x0 + 1),
                    ([0, -1, 0, 0], lambda: -y0), ([0, 1, 0, 0], lambda: y0 + 1),
                    ([r2, r2, 0.1, 0.1], lambda: r2 * (x0 + y0 + 1.8) + 0.5),
                    ([-r2, -r2, 0.1, 0], lambda: -r2 * (x0 + y0 + 0.2) + 0.4),
                    ([r2, -r2, 0, 0.1], lambda: r2 * (x0 - y0 + 0.8) + 0.4),
                    ([-r2, r2, 0.05, 0.05], lambda: r2 * (y0 - x0 + 0.8) + 0.3)):
        rows_A.append(np.broadcast_to(np.array(a, float), (m, 4)))
        rows_b.append(bfun())
    A1 = np.stack(rows_A, axis=1).reshape(-1, 4)  # cell-major: 8 rows per cell
    b1 = np.stack(rows_b, axis=1).ravel()
    n = m * slices
    P["cells"] = {
        "count": n,
        "slice": encode_array(np.repeat(np.arange(slices), m), "i4"),
        "district": encode_array(np.ones(n), "i4"),
        "row_start": encode_array(np.arange(n + 1) * 8, "i4"),
        "A": encode_array(np.tile(A1, (slices, 1)), "f8"),
        "b": encode_array(np.tile(b1, slices), "f8"),
        "box": encode_array(np.tile(np.column_stack([x0, y0, x0 + 1, y0 + 1]), (slices, 1)),
                            "f8"),
        "cost_to_go": encode_array(np.arange(n, dtype=float), "f8"),
        "successor": encode_array(np.arange(n) - 1, "i4"),
    }
    P["bounds"] = [0.0, 0.0, float(n_side), float(ny)]
    P["boundary"] = [[0.0, 0.0], [float(n_side), 0.0], [float(n_side), float(ny)],
                     [0.0, float(ny)]]
    P["obstacles"], P["districts"], P["route"] = [], [], []
    P["start_cell"] = None
    return doc


def test_browser_20000_cells_stay_responsive(tmp_path, paper_planned):
    doc = _synthetic_doc(paper_planned)
    page = write_view(doc, tmp_path / "big.html")
    w, h = 3.0, 3.0
    st = page_state(page, f"slice=2&w={w}&h={h}&hover=40.5,20.5", budget_ms=4000)
    assert st["errors"] == []
    assert st["cells_in_slice"] == 5000 and st["cells_drawn"] == 5000
    assert st["hover"]["cells"] == [2 * 5000 + 40 * 50 + 20]
    tm = st["timings"]
    # measured ~10-40 ms to cut and ~20-60 ms to draw the slice on the 2-core machine, hover
    # well below 1 ms; the bounds only catch a regression by an order of magnitude
    assert tm["cut_ms"] < 1000 and tm["layer_ms"] < 1000 and tm["hover_ms"] < 50, tm
