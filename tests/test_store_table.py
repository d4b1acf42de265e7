"""A stored graph loads into an :class:`EdgeTable` of the file's arrays: the same graph, bit
for bit, as the per-edge loader it replaced (kept below as the reference), and the same
refusals, on stored examples and on tampered files whose digest was recomputed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from corral import ScenarioError
from corral.cspace.build import Cell, CSpace
from corral.cspace.slices import make_slices
from corral.planning import store
from corral.planning.graph import CellGraph, Edge, EdgeTable, ExitRegion
from corral.planning.store import _digest, load_graph, read_graph, save_graph
from corral.table import split

from .conftest import forge_stored


def _old_rebuild(meta, a, scenario, tol, *, check_slices=True):
    """``store._rebuild`` as it was before the EdgeTable (one Cell, ExitRegion and Edge per
    stored cell and edge), verbatim: the reference for the new loader."""
    f = {k: store._ro(v, np.int64 if k in store._INT_ARRAYS else np.float64)
         for k, v in a.items()}
    for k in store._INT_ARRAYS:
        if a[k].dtype.kind not in "iu":
            raise ValueError(f"array {k!r} is not integer")
    for k, v in f.items():
        if k not in store._INT_ARRAYS and k != "edge_normal" and not np.all(np.isfinite(v)):
            raise ValueError(f"array {k!r} has non-finite entries")
    slices = make_slices(scenario.abstraction, tol=tol)
    if check_slices and (f["slice_lohi"].shape != (len(slices), 2) or not np.array_equal(
            f["slice_lohi"], np.array([[s.lo, s.hi] for s in slices], float).reshape(-1, 2))):
        raise ValueError("the stored slices differ from the abstraction's")
    districts = tuple(split(f["districts_xy"], f["districts_off"]))
    obstacles = tuple(split(f["obstacles_xy"], f["obstacles_off"]))
    n = len(f["cell_slice"])
    As = split(f["cell_A"], f["cell_rows_off"])
    bs = split(f["cell_b"], f["cell_rows_off"])
    Vs = split(f["cell_V"], f["cell_vert_off"])
    sl, di = f["cell_slice"].tolist(), f["cell_district"].tolist()
    if not (len(As) == len(Vs) == len(f["cell_center"]) == len(f["cell_radius"]) == n
            == len(di)) or (n and (min(sl) < 0 or max(sl) >= len(slices))):
        raise ValueError("cell arrays of different lengths or slices out of range")
    rad = f["cell_radius"].tolist()
    cells = tuple(Cell(index=i, slice=sl[i], district=di[i], A=As[i], b=bs[i], vertices=Vs[i],
                       center=f["cell_center"][i], radius=rad[i]) for i in range(n))
    cs = CSpace(slices=slices, districts=districts, obstacles=obstacles, cells=cells,
                clearance=float(meta["clearance"]), abstraction=scenario.abstraction, tol=tol,
                build_seconds=float(meta.get("cspace_seconds", 0.0)),
                cspace_hash=str(meta["cspace_hash"]), stats=dict(meta.get("stats", {})))
    m = len(f["edge_u"])
    u, v, kind = f["edge_u"].tolist(), f["edge_v"].tolist(), f["edge_kind"].tolist()
    EA = split(f["edge_A"], f["edge_rows_off"])
    Eb = split(f["edge_b"], f["edge_rows_off"])
    if not (len(EA) == len(v) == len(kind) == len(f["edge_center"]) == m) or (
            m and (min(u) < 0 or max(v) >= n or any(x >= y for x, y in zip(u, v, strict=True))
                   or not set(kind) <= {0, 1})):
        raise ValueError("edge arrays of different lengths or cells out of range")
    lateral = f["edge_kind"] == 0
    if not np.all(np.isfinite(f["edge_normal"][lateral])):
        raise ValueError("a lateral edge has a non-finite normal")
    normal, off = f["edge_normal"], f["edge_offset"].tolist()
    theta, erad = f["edge_theta"].tolist(), f["edge_radius"].tolist()
    edges = []
    for i in range(m):
        k = store._KINDS[kind[i]]
        region = ExitRegion(k, EA[i], Eb[i], normal[i] if k == "lateral" else None, off[i],
                            (theta[i][0], theta[i][1]), f["edge_center"][i], erad[i])
        edges.append(Edge(i, u[i], v[i], k, region))
    return CellGraph(cspace=cs, edges=tuple(edges),
                     build_seconds=float(meta.get("graph_seconds", 0.0))), f["slice_lohi"]


def _same_array(x, y) -> bool:
    return (x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
            and not x.flags.writeable and not y.flags.writeable)


def _same_value(x, y) -> bool:
    """Equal bits and the same Python type (a float, not a numpy scalar)."""
    return type(x) is type(y) and (np.array(x).tobytes() == np.array(y).tobytes())


def assert_same_graph(g0: CellGraph, g1: CellGraph) -> None:
    """Every cell field and every edge's region, bit for bit, and the same types."""
    c0, c1 = g0.cspace, g1.cspace
    assert (c0.cspace_hash, c0.tol, c0.clearance, c0.build_seconds, c0.stats, c0.complete) == (
        c1.cspace_hash, c1.tol, c1.clearance, c1.build_seconds, c1.stats, c1.complete)
    assert g0.build_seconds == g1.build_seconds
    assert [(s.lo, s.hi) for s in c0.slices] == [(s.lo, s.hi) for s in c1.slices]
    for xs, ys in [(c0.districts, c1.districts), (c0.obstacles, c1.obstacles)]:
        assert len(xs) == len(ys) and all(map(_same_array, xs, ys))
    assert isinstance(c1.cells, tuple) and len(c0.cells) == len(c1.cells)
    for x, y in zip(c0.cells, c1.cells, strict=True):
        assert type(x) is type(y) is Cell and x.__dict__.keys() == y.__dict__.keys()
        for k in ("index", "slice", "district", "radius"):
            assert _same_value(getattr(x, k), getattr(y, k)), k
        for k in ("A", "b", "vertices", "center"):
            assert _same_array(getattr(x, k), getattr(y, k)), k
    assert len(g0.edges) == len(g1.edges)
    for e, d in zip(g0.edges, g1.edges, strict=True):
        for k in ("index", "u", "v", "kind"):
            assert _same_value(getattr(e, k), getattr(d, k)), k
        r, s = e.region, d.region
        assert r.kind == s.kind and _same_value(r.offset, s.offset)
        assert _same_value(r.radius, s.radius)
        assert type(r.theta) is type(s.theta) is tuple and all(map(_same_value, r.theta, s.theta))
        assert (r.normal is None) == (s.normal is None)
        for k in ("A", "b", "center") + (("normal",) if r.normal is not None else ()):
            assert _same_array(getattr(r, k), getattr(s, k)), k


def _both(path, scenario, monkeypatch):
    """``(old, new)``: each loader's graph, or the message of its ScenarioError."""
    out = []
    for rebuild in (_old_rebuild, store._rebuild):
        with monkeypatch.context() as mp:
            mp.setattr(store, "_rebuild", rebuild)
            try:
                out.append(load_graph(path, scenario))
            except ScenarioError as exc:
                out.append(str(exc))
    return out


@pytest.fixture(scope="module")
def stored(tmp_path_factory, small_planned):
    f = tmp_path_factory.mktemp("store_table") / "small.npz"
    save_graph(f, small_planned.graph)
    return f, small_planned


@pytest.fixture(scope="module")
def paper_stored(tmp_path_factory, paper_planned):
    f = tmp_path_factory.mktemp("store_table") / "paper.npz"
    save_graph(f, paper_planned.graph, compress=True)
    return f, paper_planned


@pytest.mark.parametrize("which", ["stored", "paper_stored"])
def test_new_loader_gives_the_old_loaders_graph_and_the_saved_one(which, request,
                                                                   monkeypatch):
    f, planned = request.getfixturevalue(which)
    old, new = _both(f, planned.scenario, monkeypatch)
    assert isinstance(new.edges, EdgeTable) and isinstance(old.edges, tuple)
    assert_same_graph(old, new)
    # and what was saved: the built graph (its edges an EdgeTable too)
    built = planned.graph
    assert isinstance(built.edges, EdgeTable)
    for k in ("u", "v", "lateral", "rows", "A", "b", "normal", "offset", "theta", "center",
              "radius"):
        assert _same_array(getattr(built.edges, k), getattr(new.edges, k)), k
    for x, y in zip(built.cspace.cells, new.cspace.cells, strict=True):
        for k in ("A", "b", "vertices", "center"):
            assert _same_array(getattr(x, k), getattr(y, k))
        assert (x.index, x.slice, x.district, x.radius) == (y.index, y.slice, y.district,
                                                            y.radius)
    # saved again, the same arrays (the table's path of _arrays)
    assert _digest(store._arrays(new)) == _digest(store._arrays(built)) == _digest(
        store._arrays(old))


def test_loaded_table_keeps_the_files_arrays_without_copies(stored):
    f, planned = stored
    g = load_graph(f, planned.scenario)
    E = g.edges
    for k in ("u", "v", "lateral", "rows", "A", "b", "normal", "offset", "theta", "center",
              "radius"):
        x = getattr(E, k)
        assert x.base is None and not x.flags.writeable, k
    cells = g.cspace.cells
    assert all(c.A.base is cells[0].A.base for c in cells)  # views of one stored array
    assert cells[0].A.base is not None and not cells[0].A.base.flags.writeable
    # a cell whose dict was given whole is still a frozen Cell with its cached bbox
    c = cells[-1]
    assert np.array_equal(c.bbox, planned.graph.cspace.cells[-1].bbox) and "bbox" in vars(c)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.radius = 1.0  # type: ignore[misc]
    assert c.contains(c.center[None], tol=planned.scenario.tol).all()
    # an edge made on access views the table's rows
    e = E[len(E) - 1]
    assert np.shares_memory(e.region.A, E.A) or e.region.A.size == 0


def test_owning_reshapes_a_readers_array_in_place_and_leaves_others_alone():
    own = np.arange(12.0)
    view = own.reshape(3, 4)
    got = store._owning(view)
    assert got is own and got.shape == (3, 4) and got.base is None
    assert np.array_equal(got, np.arange(12.0).reshape(3, 4))
    same = np.arange(5.0)
    assert store._owning(same[:]) is same  # a full view of the same shape: the owner
    part = np.arange(10.0)
    assert store._owning(part[2:]) is not part  # a part of it: not the owner
    assert store._owning(part[::2]).base is part  # not contiguous
    assert store._owning(part.view(np.int64)).base is part  # another dtype
    plain = np.zeros(3)
    assert store._owning(plain) is plain
    buf = np.frombuffer(b"\0" * 16, np.float64)
    assert store._owning(buf) is buf  # base a bytes object


_tampered = forge_stored


def _rot(d):
    return np.flatnonzero(d["edge_kind"] == 1)


def _lat(d):
    return np.flatnonzero(d["edge_kind"] == 0)


def _swap_inner(key):
    def change(d):
        o = d[key]
        o[1], o[2] = o[2] + 1, o[1]  # decreasing inside, same ends
    return change


def _shift_inner(key):
    def change(d):  # still a partition, other parts: loads alike
        o = d[key]
        i = int(np.flatnonzero(np.diff(o) > 1)[0]) + 1
        o[i] -= 1
    return change


# (name, change, expected): "same" both loaders load alike; a string: both refuse with that
# message; ("new", msg): the old loader loaded it, the new one refuses (a new check)
_CASES = [
    ("cell_b changed", lambda d: d["cell_b"].__setitem__(0, d["cell_b"][0] + 1e-3), "same"),
    ("edge_b changed", lambda d: d["edge_b"].__setitem__(-1, 7.0), "same"),
    ("cell_vert_off shifted", _shift_inner("cell_vert_off"), "same"),
    ("cell_rows_off shifted", _shift_inner("cell_rows_off"), "same"),
    ("edge_rows_off shifted", _shift_inner("edge_rows_off"), "same"),
    ("cell_rows_off decreasing", _swap_inner("cell_rows_off"), "bad offsets"),
    ("cell_vert_off decreasing", _swap_inner("cell_vert_off"), "bad offsets"),
    ("edge_rows_off decreasing", _swap_inner("edge_rows_off"), "bad offsets"),
    ("cell_rows_off start", lambda d: d["cell_rows_off"].__setitem__(0, 1), "bad offsets"),
    ("edge_rows_off start", lambda d: d["edge_rows_off"].__setitem__(0, -1), "bad offsets"),
    ("cell slice too large", lambda d: d["cell_slice"].__setitem__(3, 10 ** 6),
     "slices out of range"),
    ("cell slice negative", lambda d: d["cell_slice"].__setitem__(-1, -1),
     "slices out of range"),
    ("edge u negative", lambda d: d["edge_u"].__setitem__(0, -1), "cells out of range"),
    ("edge v too large", lambda d: d["edge_v"].__setitem__(-1, 10 ** 7), "cells out of range"),
    ("edge u = v", lambda d: d["edge_v"].__setitem__(2, d["edge_u"][2]), "cells out of range"),
    ("edge u > v", lambda d: d.update(edge_u=d["edge_v"].copy(), edge_v=d["edge_u"].copy()),
     "cells out of range"),
    ("edge kind 2", lambda d: d["edge_kind"].__setitem__(0, 2), "cells out of range"),
    ("edge kind -1", lambda d: d["edge_kind"].__setitem__(0, -1), "cells out of range"),
    ("lateral NaN normal", lambda d: d["edge_normal"].__setitem__((_lat(d)[0], 1), np.nan),
     "a lateral edge has a non-finite normal"),
    ("rotational made lateral", lambda d: d["edge_kind"].__setitem__(_rot(d)[0], 0),
     "a lateral edge has a non-finite normal"),
    ("center inf", lambda d: d["edge_center"].__setitem__((0, 0), np.inf),
     "'edge_center' has non-finite entries"),
    ("cell radius NaN", lambda d: d["cell_radius"].__setitem__(0, np.nan),
     "'cell_radius' has non-finite entries"),
    ("edge_u as float", lambda d: d.update(edge_u=d["edge_u"].astype(float)),
     "'edge_u' is not integer"),
    ("cell_rows_off as float", lambda d: d.update(cell_rows_off=d["cell_rows_off"] + 0.0),
     "'cell_rows_off' is not integer"),
    ("edge_u as int32", lambda d: d.update(edge_u=d["edge_u"].astype(np.int32)), "same"),
    ("edge_A as float32", lambda d: d.update(edge_A=d["edge_A"].astype(np.float32)), "same"),
    ("slices changed", lambda d: d["slice_lohi"].__setitem__((0, 0), 0.5),
     "the stored slices differ"),
    ("rotational offset", lambda d: d["edge_offset"].__setitem__(_rot(d)[0], 0.25),
     ("new", "a rotational edge has a hyperplane")),
    ("rotational offset -0", lambda d: d["edge_offset"].__setitem__(_rot(d)[0], -0.0),
     ("new", "a rotational edge has a hyperplane")),
    ("rotational normal", lambda d: d["edge_normal"].__setitem__(_rot(d)[-1], 0.5),
     ("new", "a rotational edge has a hyperplane")),
    ("lateral made rotational", lambda d: d["edge_kind"].__setitem__(_lat(d)[0], 1),
     ("new", "a rotational edge has a hyperplane")),
]


@pytest.mark.parametrize("name,change,expected", _CASES, ids=[c[0] for c in _CASES])
def test_tampered_files_load_or_are_refused_as_before(stored, tmp_path, monkeypatch, name,
                                                      change, expected):
    f, planned = stored
    g = _tampered(f, tmp_path / "t.npz", change)
    old, new = _both(g, planned.scenario, monkeypatch)
    if expected == "same":
        assert not isinstance(old, str), old
        assert not isinstance(new, str), new
        assert_same_graph(old, new)
    elif isinstance(expected, tuple):
        assert not isinstance(old, str), old
        assert isinstance(new, str) and expected[1] in new, new
        assert "not a readable corral C-space file" in new and "inconsistent arrays" in new
    else:
        assert isinstance(old, str) and isinstance(new, str), (old, new)
        assert old == new and expected in new, new


def test_read_graph_gives_the_old_loaders_graph(stored, monkeypatch):
    f, planned = stored
    g1, meta1, lohi1 = read_graph(f, planned.scenario)
    monkeypatch.setattr(store, "_rebuild", _old_rebuild)
    g0, meta0, lohi0 = read_graph(f, planned.scenario)
    assert meta0 == meta1 and _same_array(lohi0, lohi1)
    assert_same_graph(g0, g1)


def test_no_edges(stored, tmp_path, monkeypatch):
    """A file whose graph has no edges (every edge array empty) loads alike."""
    f, planned = stored

    def change(d):
        d["edge_u"], d["edge_v"], d["edge_kind"] = (np.zeros(0, np.int64) for _ in range(3))
        d["edge_A"], d["edge_b"] = np.zeros((0, 4)), np.zeros(0)
        d["edge_rows_off"] = np.zeros(1, np.int64)
        d["edge_normal"], d["edge_offset"] = np.zeros((0, 4)), np.zeros(0)
        d["edge_theta"], d["edge_center"] = np.zeros((0, 2)), np.zeros((0, 5))
        d["edge_radius"] = np.zeros(0)

    g = _tampered(f, tmp_path / "e.npz", change)
    old, new = _both(g, planned.scenario, monkeypatch)
    assert not isinstance(new, str), new
    assert len(new.edges) == 0
    assert_same_graph(old, new)


def test_ro_freezes_the_view_and_its_owner():
    own = np.arange(8.0)
    view = own.reshape(2, 4)
    got = store._ro(view)
    assert got is own and got.shape == (2, 4)
    assert not view.flags.writeable and not own.flags.writeable
    ints = np.arange(4, dtype=np.int32).reshape(2, 2)
    got = store._ro(ints, np.int64)  # converted: a new array, frozen
    assert got.dtype == np.int64 and not got.flags.writeable and ints.flags.writeable
