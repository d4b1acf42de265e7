"""Cells of a C-space (corral.cspace.build): views of their tasks' flat arrays, read-only, and
the C-space's table made from those arrays equal to the one packed from the cells."""

from __future__ import annotations

import numpy as np
import pytest

from corral import scenario_from_dict
from corral.cspace import build
from corral.cspace.build import Cell, build_cspace, build_inputs, cspace_from_tasks, task_pieces
from corral.cspace.decompose import Pieces
from corral.cspace.rows import clear_row_cache
from corral.planning.lazy import lazy_graph
from corral.table import CellTable, cell_table

from .conftest import small_dict

CELL_ARRAYS = ("A", "b", "vertices", "center")


def packed(cs) -> CellTable:
    """The table as :func:`corral.table.cell_table` packs it from the cells one by one."""
    return cell_table(cs.cells, [s.lo for s in cs.slices], [s.hi for s in cs.slices],
                      tol_feas=cs.tol.feas, tol_angle=cs.tol.angle)


def assert_same_table(got: CellTable, ref: CellTable) -> None:
    for name, _ in CellTable._TABLE_ARRAYS:
        x, y = getattr(got, name), getattr(ref, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), name
        assert not x.flags.writeable, name
    assert (got.tol_feas, got.tol_angle) == (ref.tol_feas, ref.tol_angle)


def assert_read_only(cells) -> None:
    for c in cells:
        for name in CELL_ARRAYS:
            a = getattr(c, name)
            with pytest.raises(ValueError, match="read-only"):
                a[...] = 0.0
            with pytest.raises(ValueError, match="read-only"):
                a.reshape(-1)[:1] = 1.0  # nor through a view of it


@pytest.fixture(scope="module")
def small():
    clear_row_cache()
    return scenario_from_dict(small_dict())


def test_full_build_table_from_flats_is_the_packed_table(small):
    cs = build_cspace(small, workers=1)
    assert cs in build._FLATS
    inputs = build_inputs(small)
    assert len(cs.cells) == sum(len(task_pieces(inputs, k, di)) for k, di in inputs.tasks)
    assert_same_table(cs.table, packed(cs))
    assert_read_only(cs.cells)


def test_lazy_table_from_flats_is_the_packed_table(small):
    graph, stats = lazy_graph(small)
    assert graph is not None and not graph.cspace.complete
    cs = graph.cspace
    assert cs in build._FLATS and len(stats.order) < stats.tasks_total
    assert_same_table(cs.table, packed(cs))
    assert_read_only(cs.cells)


def test_cells_of_pieces_and_of_flats_are_equal_and_frozen(small):
    """A task's cells made from its flat arrays (views) and from its pieces one by one
    (Cell.from_piece), and from writable copies of the pieces (copied read-only): the same
    bits; without flat arrays for every task the table is packed from the cells."""
    inputs = build_inputs(small)
    tasks = [t for t in inputs.tasks if len(task_pieces(inputs, *t))][:4]
    res = [(t, task_pieces(inputs, *t)) for t in tasks]
    flat_cs = cspace_from_tasks(small, inputs, res, seconds=0.0, complete=False)
    plain = [(t, list(p)) for t, p in res]
    piece_cs = cspace_from_tasks(small, inputs, plain, seconds=0.0, complete=False)
    writable = [(t, [type(q)(A=q.A.copy(), b=q.b.copy(), V=q.V.copy(), center=q.center.copy(),
                             radius=q.radius) for q in p]) for t, p in res]
    copy_cs = cspace_from_tasks(small, inputs, writable, seconds=0.0, complete=False)
    assert piece_cs not in build._FLATS and copy_cs not in build._FLATS
    for cs in (piece_cs, copy_cs):
        assert len(cs.cells) == len(flat_cs.cells)
        for c, d in zip(cs.cells, flat_cs.cells, strict=True):
            assert (c.index, c.slice, c.district, c.radius) == (d.index, d.slice, d.district,
                                                                 d.radius)
            for name in CELL_ARRAYS:
                x, y = getattr(c, name), getattr(d, name)
                assert x.dtype == y.dtype and x.shape == y.shape
                assert x.tobytes() == y.tobytes()
        assert_read_only(cs.cells)
        assert_same_table(flat_cs.table, cs.table)
    # tasks without cells among them (first, middle, last): skipped
    holes = [((0, 0), Pieces.empty())] + res[:2] + [((1, 0), Pieces.empty())] + res[2:] + [
        ((2, 0), Pieces.empty())]
    holed = cspace_from_tasks(small, inputs, holes, seconds=0.0, complete=False)
    assert holed in build._FLATS and len(holed.cells) == len(flat_cs.cells)
    assert_same_table(holed.table, packed(holed))
    assert_same_table(holed.table, flat_cs.table)
    # a mixture: no flat arrays kept, the packed table
    mixed = cspace_from_tasks(small, inputs, res[:1] + plain[1:], seconds=0.0, complete=False)
    assert mixed not in build._FLATS
    assert_same_table(mixed.table, flat_cs.table)


def test_from_piece_copies_what_is_not_frozen():
    """Cell.from_piece keeps frozen float64 C-contiguous arrays and copies anything else
    (writable, a view of a writable array, another dtype or order): never an array someone
    can still write through."""
    base = np.arange(24, dtype=float).reshape(6, 4)
    frozen = base.copy()
    frozen.setflags(write=False)
    view_of_writable = base[1:3]
    view_of_writable.setflags(write=False)  # the view is read-only, its base is not
    cases = {"frozen": (frozen, True), "writable": (base, False),
             "view of writable": (view_of_writable, False),
             "float32": (np.asarray(frozen, np.float32), False),
             "fortran": (np.asfortranarray(np.arange(24.0).reshape(6, 4)), False),
             "big-endian": (frozen.astype(">f8"), False)}
    for name, (arr, kept) in cases.items():
        if name in ("float32", "fortran", "big-endian"):
            arr.setflags(write=False)
        out = build._frozen(arr)
        assert (out is arr) == kept, name
        assert out.dtype == np.float64 and out.flags.c_contiguous and not out.flags.writeable
        np.testing.assert_array_equal(out, arr)
    piece = Pieces.empty()
    assert len(piece) == 0
    c = Cell.from_piece(type("P", (), {"A": base, "b": base[:, 0], "V": base, "center": base[0],
                                       "radius": 1})(), index=0, slice=0, district=1)
    assert_read_only([c])
    base[0, 0] = 99.0  # the caller's arrays stay theirs
    assert c.A[0, 0] == 0.0 and c.center[0] == 0.0 and type(c.radius) is float


def test_cells_of_pieces_views_or_copies_the_same_cells(small):
    """cells_of_pieces of a task's Pieces (views of its flat arrays, no Piece objects) and of
    its pieces as a list (Cell.from_piece each): equal cells, numbered from ``start``."""
    from corral.cspace.build import cells_of_pieces

    inputs = build_inputs(small)
    pieces = task_pieces(inputs, 2, 0)
    assert len(pieces)
    fresh_pieces = Pieces(pieces.flat)  # not iterated yet: no Piece objects
    a = cells_of_pieces(fresh_pieces, 7, 2, 1)
    assert fresh_pieces._list is None
    b = cells_of_pieces(list(pieces), 7, 2, 1)
    assert [c.index for c in a] == list(range(7, 7 + len(pieces))) == [c.index for c in b]
    for c, d in zip(a, b, strict=True):
        assert (c.slice, c.district, c.radius) == (d.slice, d.district, d.radius) == (
            2, 1, c.radius)
        for name in CELL_ARRAYS:
            x, y = getattr(c, name), getattr(d, name)
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
            assert np.shares_memory(x, pieces.flat[{"A": 0, "b": 1, "vertices": 3,
                                                    "center": 5}[name]])
    assert_read_only(a + b)
    assert cells_of_pieces(Pieces.empty(), 0, 0, 1) == [] == cells_of_pieces([], 0, 0, 1)
