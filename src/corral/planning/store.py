"""Save and load a built C-space with its cell graph (``corral build``, ``--cspace FILE``).

The C-space and the graph depend only on the workspace and the abstraction, not on the start,
goal or costs; a stored graph answers a new start, goal or costs with Dijkstra alone.

File format: a NumPy ``.npz`` archive (no pickled objects; read with ``allow_pickle=False``)
holding

- ``meta``: a JSON string: ``format`` (``"corral-cspace"``), ``version`` (:data:`FORMAT_VERSION`),
  ``cspace_hash`` (the scenario's :attr:`~corral.scenario.Scenario.cspace_hash`, the hash of
  the inputs), ``digest`` (SHA-256 of every other ``meta`` entry and of every array below:
  version 1 left ``meta`` outside it), the tolerances, clearance, build times, counts and the
  corral version;
- ragged arrays, as concatenated rows plus offsets (:func:`corral.table.pack`, read back with
  :func:`corral.table.split`): districts and obstacle pieces (x, y), cells (rows ``A z <= b``,
  vertices, Chebyshev centre and radius, slice, district), edges (u, v, kind, exit-region
  rows, normal, offset, θ range, centre, radius), and the slices' ``(lo, hi)`` (rad) as a
  check: the slices themselves are rebuilt from the abstraction.

:func:`load_graph` refuses, with a :class:`~corral.errors.ScenarioError`, a file that is not
such an archive or is damaged, has another format version, or was built for another
workspace/abstraction (hash) or other tolerances. The archive is read in bounded memory
(:func:`corral.archive.read_npz`: sizes, compression ratio and every member's declared shape
are checked before anything is decompressed, and the members' shapes against each other).

The digest is unkeyed: it catches damage, not forgery (anyone can recompute it). What makes a
file from elsewhere trustworthy is re-certification against the scenario,
:func:`corral.certify.load_graph` with ``certify=True`` (docs/certify.md), which
``corral plan/run/export --cspace FILE`` do by default. It lives above, in the verify layer:
this module reads and checks, it does not import :mod:`corral.certify`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zipfile
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from .. import __version__
from ..archive import Member, check_shapes, nesting_depth, read_npz
from ..cspace.build import Cell, CSpace
from ..cspace.slices import make_slices
from ..errors import ScenarioError, write_error
from ..fileio import atomic_file
from ..limits import DEFAULT_LIMITS, Limits
from ..scenario import Scenario
from ..table import pack, split
from ..tolerance import Tolerance
from .graph import CellGraph, EdgeTable

__all__ = ["FORMAT", "FORMAT_VERSION", "save_graph", "load_graph", "read_graph", "read_meta"]

FORMAT = "corral-cspace"
#: Bump when the layout or the meaning of any stored array (or of the digest) changes.
#: Version 2: the digest covers ``meta`` too.
FORMAT_VERSION = 2
_KINDS: tuple[Literal["lateral"], Literal["rotational"]] = ("lateral", "rotational")
# The arrays of a file and their shapes, with symbolic sizes: n cells, m edges, q slices,
# R cell rows, V cell vertices, X exit-region rows, D district and O obstacle vertices,
# d districts, o obstacles. Checked from the members' headers before anything is read.
_LAYOUT: dict[str, tuple[str | int, ...]] = {
    "districts_xy": ("D", 2), "districts_off": ("d+1",),
    "obstacles_xy": ("O", 2), "obstacles_off": ("o+1",),
    "slice_lohi": ("q", 2),
    "cell_slice": ("n",), "cell_district": ("n",),
    "cell_A": ("R", 4), "cell_rows_off": ("n+1",), "cell_b": ("R",),
    "cell_V": ("V", 4), "cell_vert_off": ("n+1",),
    "cell_center": ("n", 4), "cell_radius": ("n",),
    "edge_u": ("m",), "edge_v": ("m",), "edge_kind": ("m",),
    "edge_A": ("X", 4), "edge_rows_off": ("m+1",), "edge_b": ("X",),
    "edge_normal": ("m", 4), "edge_offset": ("m",), "edge_theta": ("m", 2),
    "edge_center": ("m", 5), "edge_radius": ("m",),
}


def _digest(arrays: dict[str, NDArray], meta: dict[str, Any] | None = None) -> str:
    """SHA-256 of ``meta`` (but its ``digest``, canonical JSON) and of every array (``meta``
    None: of the arrays alone, to compare two graphs' content)."""
    h = hashlib.sha256(b"corral-cspace-digest-v2|")
    doc = {k: v for k, v in (meta or {}).items() if k != "digest"}
    h.update(json.dumps(doc, sort_keys=True).encode())
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.data if a.size else b"")  # the bytes of a.tobytes(), without a copy
    return h.hexdigest()


def _arrays(graph: CellGraph) -> dict[str, NDArray]:
    cs = graph.cspace
    cells, edges = cs.cells, graph.edges
    out: dict[str, NDArray] = {}
    out["districts_xy"], out["districts_off"] = pack(list(cs.districts), 2)
    out["obstacles_xy"], out["obstacles_off"] = pack(list(cs.obstacles), 2)
    out["slice_lohi"] = np.array([[s.lo, s.hi] for s in cs.slices], float).reshape(-1, 2)
    out["cell_slice"] = np.array([c.slice for c in cells], np.int64)
    out["cell_district"] = np.array([c.district for c in cells], np.int64)
    out["cell_A"], out["cell_rows_off"] = pack([c.A for c in cells], 4)
    out["cell_b"], _ = pack([c.b for c in cells], 0)
    out["cell_V"], out["cell_vert_off"] = pack([c.vertices for c in cells], 4)
    out["cell_center"] = np.array([c.center for c in cells], float).reshape(-1, 4)
    out["cell_radius"] = np.array([c.radius for c in cells], float)
    if isinstance(edges, EdgeTable):
        out.update(_table_arrays(edges))
        return out
    out["edge_u"] = np.array([e.u for e in edges], np.int64)
    out["edge_v"] = np.array([e.v for e in edges], np.int64)
    out["edge_kind"] = np.array([_KINDS.index(e.kind) for e in edges], np.int64)
    out["edge_A"], out["edge_rows_off"] = pack([e.region.A for e in edges], 4)
    out["edge_b"], _ = pack([e.region.b for e in edges], 0)
    out["edge_normal"] = np.array(
        [e.region.normal if e.region.normal is not None else np.full(4, np.nan) for e in edges],
        float).reshape(-1, 4)
    out["edge_offset"] = np.array([e.region.offset for e in edges], float)
    out["edge_theta"] = np.array([e.region.theta for e in edges], float).reshape(-1, 2)
    out["edge_center"] = np.array([e.region.center for e in edges], float).reshape(-1, 5)
    out["edge_radius"] = np.array([e.region.radius for e in edges], float)
    return out


def _table_arrays(edges: EdgeTable) -> dict[str, NDArray]:
    """The edge arrays of :func:`_arrays` read straight off an :class:`EdgeTable` (the same
    values, dtypes and shapes as the per-edge loop, which would first make an :class:`Edge`
    and an :class:`ExitRegion` per edge: 3.4 s of a 6 s ``corral build`` on a city map of
    84 173 edges)."""
    # asarray: the table's read-only arrays themselves where the dtype is already the file's
    # (no second copy of a city map's 40 MB of region rows while the file is written)
    return {
        "edge_u": np.asarray(edges.u, np.int64), "edge_v": np.asarray(edges.v, np.int64),
        "edge_kind": np.where(edges.lateral, _KINDS.index("lateral"),
                              _KINDS.index("rotational")).astype(np.int64),
        "edge_A": np.asarray(edges.A, float).reshape(-1, 4),
        "edge_rows_off": np.asarray(edges.rows, np.int64),
        "edge_b": np.asarray(edges.b, float),
        # rotational edges: NaN normal rows and offset 0.0 in the table, as their regions
        "edge_normal": np.asarray(edges.normal, float).reshape(-1, 4),
        "edge_offset": np.asarray(edges.offset, float),
        "edge_theta": np.asarray(edges.theta, float).reshape(-1, 2),
        "edge_center": np.asarray(edges.center, float).reshape(-1, 5),
        "edge_radius": np.asarray(edges.radius, float),
    }


#: zlib level of a compressed archive (``save_graph(..., compress=True)``, ``corral build
#: --compress``). 1, the fastest, compresses a city map's 78 MB of arrays in 0.39-0.49 s to
#: 9.7 MB; ``np.savez_compressed`` (zlib's default 6) took 0.78 s for 6.9 MB.
ZIP_LEVEL = 1


def _write_npz(f: Any, arrays: dict[str, NDArray], *, compress: bool = False,
               last: Callable[[], dict[str, NDArray]] | None = None) -> None:
    """``np.savez(f, **arrays)`` (``compress`` false: members stored, as ``np.savez``), or
    ``np.savez_compressed`` at :data:`ZIP_LEVEL` (numpy fixes the level): the same members,
    written as numpy writes them; either is read by ``np.load`` and :func:`load_graph`.
    ``last()``, when given, is called once ``arrays`` are written, and its members follow them
    (readers look members up by name, not by place)."""
    how = (zipfile.ZIP_DEFLATED, ZIP_LEVEL) if compress else (zipfile.ZIP_STORED, None)
    with zipfile.ZipFile(f, "w", how[0], compresslevel=how[1]) as z:

        def put(members: dict[str, NDArray]) -> None:
            for name, a in members.items():
                with z.open(f"{name}.npy", "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asanyarray(a), allow_pickle=False)

        put(arrays)
        if last is not None:
            put(last())


def save_graph(path: str | Path, graph: CellGraph, *, compress: bool = False) -> Path:
    """Write ``graph`` (and its C-space) to ``path`` atomically (a temporary file, renamed).

    Parameters
    ----------
    path : path
    graph : CellGraph
    compress : bool
        Deflate the members (zlib level :data:`ZIP_LEVEL`). Off by default: on a city map
        (``benchmarks/data/berlin_81x65.toml``: 142 707 cell and 1 262 735 exit-region rows)
        zlib took 0.38 of save_graph's 0.49 s, for a file of 9.7 MB instead of 78 MB; the
        arrays, the digest and the file's reading are the same either way (files of either
        kind, and those written compressed before this option existed, load alike).

    Returns
    -------
    Path
        ``path`` as given (no ``.npz`` is appended).

    Raises
    ------
    ValueError
        For the graph of a lazy build (``cspace.complete`` false): a stored C-space is reused
        for any start and goal, so it must hold every cell.
    ScenarioError
        ``path`` is a folder, or its parent cannot be made (exit 2).
    WriteError
        The system refused the write (disk full, permission denied: exit 5). In every error
        case the temporary file is removed and a file already at ``path`` is left intact.
    """
    path = Path(path)
    cs = graph.cspace
    if not cs.complete:
        raise ValueError("this C-space is a lazy build's (only the tasks of one route were "
                         "built); store a complete build (`corral build`, lazy=False)")
    check_output_path(path)
    arrays = _arrays(graph)
    meta = {
        "format": FORMAT, "version": FORMAT_VERSION, "corral_version": __version__,
        "cspace_hash": cs.cspace_hash,
        "tol": dataclasses.asdict(cs.tol), "clearance": cs.clearance,
        "cspace_seconds": cs.build_seconds, "graph_seconds": graph.build_seconds,
        "cells": len(cs.cells), "edges": len(graph.edges), "slices": len(cs.slices),
        "stats": cs.stats,
    }
    meta = json.loads(json.dumps(meta))  # the digest sees what a reader will parse

    def meta_member() -> dict[str, NDArray]:
        meta["digest"] = digest.result()
        return {"meta": np.array(json.dumps(meta, sort_keys=True))}

    try:
        (path.parent if str(path.parent) else Path(".")).mkdir(parents=True, exist_ok=True)
        # The digest (SHA-256 of every array: 0.06 s on a city map's 78 MB) is computed in a
        # thread while the arrays are written (hashlib, zlib and the writes release the GIL on
        # large buffers); ``meta``, which holds it, is written last.
        with ThreadPoolExecutor(1) as pool, atomic_file(path) as f:
            digest = pool.submit(_digest, arrays, meta)
            _write_npz(f, arrays, compress=compress, last=meta_member)
    except OSError as exc:
        raise write_error(path, exc, ScenarioError) from None
    return path


def check_output_path(path: str | Path) -> None:
    """Refuse, before any work, an output path that is a folder (exit 2)."""
    path = Path(path)
    if path.is_dir():
        raise ScenarioError(f"--out {path} is a folder; give a file name, e.g. "
                            f"{path / 'cspace.npz'}")


def _garbled(path: Path, why: str) -> ScenarioError:
    return ScenarioError(f"{path} is not a readable corral C-space file ({why}); "
                         f"rebuild it with `corral build`")


class _Unreadable(ScenarioError):
    """Raised by the archive reader; re-raised as :func:`_garbled`."""


def _check_layout(members: dict[str, Member]) -> None:
    """Every array's shape from its header: the sizes of :data:`_LAYOUT` agree across
    members (so the arrays are as large as the file's data, no larger), meta is a string."""
    meta = members.get("meta")
    if meta is None or meta.shape != () or meta.dtype.kind != "U":
        raise _Unreadable("'meta' is not a string")
    missing = [k for k in _LAYOUT if k not in members]
    if missing:
        raise _Unreadable(f"missing arrays {', '.join(missing)}")
    check_shapes(members, _LAYOUT, _Unreadable, numeric=True)


def _read(path: Path, limits: Limits = DEFAULT_LIMITS
          ) -> tuple[dict[str, Any], dict[str, NDArray]]:
    if not path.exists():
        raise ScenarioError(f"{path}: no such C-space file")
    if path.is_dir():
        raise ScenarioError(f"{path} is a folder, not a C-space file")
    try:
        data = read_npz(path, names={"meta", *_LAYOUT}, required=("meta",),
                        error=_Unreadable, limits=limits, check=_check_layout)
    except _Unreadable as exc:
        raise _garbled(path, str(exc).removeprefix(f"{path}: ")) from None
    try:
        meta = json.loads(str(data.pop("meta")))
    except (json.JSONDecodeError, TypeError, RecursionError) as exc:
        raise _garbled(path, f"bad meta: {exc}") from None
    if nesting_depth(meta, limits.max_nesting) > limits.max_nesting:
        raise _garbled(path, f"meta is nested deeper than max_nesting = {limits.max_nesting}")
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise _garbled(path, f"format is {meta.get('format') if isinstance(meta, dict) else meta!r}"
                             f", expected {FORMAT!r}")
    return meta, data


def read_meta(path: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> dict[str, Any]:
    """The ``meta`` entry of a stored C-space (format, version, hash, counts, times)."""
    return _read(Path(path), limits)[0]


def _check_version(path: Path, meta: dict[str, Any]) -> None:
    if meta.get("version") != FORMAT_VERSION:
        raise ScenarioError(
            f"{path} has C-space format version {meta.get('version')!r} (written by corral "
            f"{meta.get('corral_version', '?')}); this corral reads version {FORMAT_VERSION}: "
            f"rebuild it with `corral build`")


def load_graph(path: str | Path, scenario: Scenario, *, limits: Limits = DEFAULT_LIMITS
               ) -> CellGraph:
    """Load a graph saved by :func:`save_graph`, checked against ``scenario``.

    Parameters
    ----------
    path : str or Path
    scenario : Scenario
        Its workspace and abstraction must be those the file was built from (same
        ``cspace_hash``); start, goal and costs may differ.
    limits : Limits
        Bounds on the archive (size, compression ratio), checked before decompressing.

    Returns
    -------
    CellGraph
        With its :class:`CSpace`; arrays are read-only views into the loaded data, and the
        edges an :class:`EdgeTable` of the stored arrays (an :class:`Edge` is made on first
        access: iterating all of a city map's 84 173 edges costs ~0.5 s, counting kinds from
        :func:`~corral.planning.graph.edge_arrays` nothing).

    Raises
    ------
    ScenarioError
        Unreadable or damaged file, other format version, other hash or tolerances.

    Notes
    -----
    This checks the digest, which only catches damage. To also re-certify every cell and exit
    region against the scenario's geometry (which refuses a forged file, one whose arrays were
    changed and whose digest was recomputed), load with
    ``corral.certify.load_graph(path, scenario, certify=True)``.
    """
    path = Path(path)
    meta, a = _read(path, limits)
    _check_version(path, meta)
    if meta.get("cspace_hash") != scenario.cspace_hash:
        raise ScenarioError(
            f"{path} was built for another workspace or abstraction (cspace_hash "
            f"{str(meta.get('cspace_hash'))[:12]}…, this scenario's is "
            f"{scenario.cspace_hash[:12]}…): rebuild it with `corral build`",
            source=scenario.source)
    try:
        tol = Tolerance(**meta["tol"])
    except (KeyError, TypeError, ValueError) as exc:
        raise _garbled(path, f"bad tolerances: {exc}") from None
    if tol != scenario.tol:
        raise ScenarioError(f"{path} was built with other tolerances ({tol}) than this "
                            f"scenario's ({scenario.tol}): rebuild it with `corral build`")
    if meta.get("digest") != _digest(a, meta):
        raise _garbled(path, "content digest does not match")
    try:
        graph, _ = _rebuild(meta, a, scenario, tol)
    except (KeyError, IndexError, ValueError, TypeError) as exc:
        raise _garbled(path, f"inconsistent arrays: {type(exc).__name__}: {exc}") from None
    return graph


def read_graph(path: str | Path, scenario: Scenario, *, limits: Limits = DEFAULT_LIMITS
               ) -> tuple[CellGraph, dict[str, Any], NDArray]:
    """Read a stored graph for :mod:`corral.certify`, trusting none of its claims.

    Nothing is compared (neither the digest, nor the hash, nor the tolerances, nor the stored
    slices): the file only has to be readable and self-consistent. The cells take the
    scenario's slices and tolerances.

    Returns
    -------
    graph : CellGraph
        As :func:`load_graph` returns it (its edges an :class:`EdgeTable`).
    meta : dict
        The file's ``meta`` entry, as stored.
    slice_lohi : (q, 2) ndarray
        The slices ``(lo, hi)`` (rad) the file says its cells were built for.

    Raises
    ------
    ScenarioError
        Unreadable, damaged or self-inconsistent file, or another format version (exit 2).
    """
    path = Path(path)
    meta, a = _read(path, limits)
    _check_version(path, meta)
    try:
        graph, lohi = _rebuild(meta, a, scenario, scenario.tol, check_slices=False)
    except (KeyError, IndexError, ValueError, TypeError) as exc:
        raise _garbled(path, f"inconsistent arrays: {type(exc).__name__}: {exc}") from None
    return graph, meta, lohi


def _owning(x: NDArray) -> NDArray:
    """``x``'s data as the array that owns it (``base`` None), reshaped in place to ``x``'s
    shape, when ``x`` is a view of all of an owning C-contiguous array of its dtype (what
    ``np.lib.format.read_array`` returns from a zip member: ``array.reshape(shape)``); else
    ``x``. :class:`EdgeTable` keeps an array as it is only when it owns its data, and would
    otherwise copy it: a city map's 40 MB of region rows again, ~0.1 s of a load."""
    o = x.base
    if not (isinstance(o, np.ndarray) and o.base is None and o.flags.owndata
            and o.flags.c_contiguous and x.flags.c_contiguous and o.dtype == x.dtype
            and o.size == x.size and o.ctypes.data == x.ctypes.data):
        return x
    if o.shape != x.shape:
        # the same number of elements: numpy reshapes in place, without reallocating (x, the
        # only other view, stays valid); refcheck off because x refers to o
        o.resize(x.shape, refcheck=False)
    return o


def _ro(x: NDArray, dtype=np.float64) -> NDArray:
    """``x`` as a read-only C-contiguous array of ``dtype``: the data's owner when ``x`` is a
    view of all of it (:func:`_owning`), so that both are frozen."""
    x = np.ascontiguousarray(x, dtype=dtype)
    x.setflags(write=False)
    o = _owning(x)
    o.setflags(write=False)
    return o


_INT_ARRAYS = ("districts_off", "obstacles_off", "cell_slice", "cell_district",
               "cell_rows_off", "cell_vert_off", "edge_u", "edge_v", "edge_kind",
               "edge_rows_off")


def _check_offsets(flat: NDArray, off: NDArray) -> None:
    """What :func:`corral.table.split` checks of ``off`` (a partition of ``flat``: starts at
    0, ends at ``len(flat)``, never decreases), without making its list of views."""
    if (off.ndim != 1 or len(off) == 0 or off[0] != 0 or off[-1] != len(flat)
            or np.any(off[1:] < off[:-1])):
        raise ValueError("bad offsets")


def _cells(f: dict[str, NDArray], sl: list[int], di: list[int]) -> tuple[Cell, ...]:
    """The cells, read-only views of the stored arrays (:func:`_rebuild` checked them).

    The fields go to each cell's dict at once, as :func:`corral.cspace.build.cells_of_pieces`
    makes a task's cells: the frozen dataclass' ``__init__`` sets them one by one through
    ``object.__setattr__`` (a city map's 18 596 cells: ~0.07 s of a 0.9 s load)."""
    A, b, V = f["cell_A"], f["cell_b"], f["cell_V"]
    rl, vl = f["cell_rows_off"].tolist(), f["cell_vert_off"].tolist()
    rad = f["cell_radius"].tolist()
    new, put = object.__new__, object.__setattr__
    cells = []
    # zip rather than indexing six lists per cell, and the instance dict given whole (a dict
    # display, set past the frozen dataclass' __setattr__) rather than updated from keyword
    # arguments: 0.035 s instead of 0.05 on a city map
    for i, (s, d, r, c, lo, hi, vlo, vhi) in enumerate(zip(
            sl, di, rad, f["cell_center"], rl, rl[1:], vl, vl[1:], strict=False)):
        cell = new(Cell)
        put(cell, "__dict__", {"index": i, "slice": s, "district": d, "A": A[lo:hi],
                               "b": b[lo:hi], "vertices": V[vlo:vhi], "center": c,
                               "radius": r})
        cells.append(cell)
    return tuple(cells)


def _rebuild(meta: dict, a: dict[str, NDArray], scenario: Scenario, tol: Tolerance, *,
             check_slices: bool = True) -> tuple[CellGraph, NDArray]:
    """The graph of a file's arrays ``a``, checked for consistency (ValueError, else).

    The edges are an :class:`EdgeTable` of the stored arrays themselves (read-only; an
    :class:`Edge` is made on first access): one :class:`ExitRegion` and one :class:`Edge` per
    stored edge were most of a city map's 0.9 s load (84 173 edges), while Dijkstra reads
    ``u``, ``v`` and ``lateral`` only. What a per-edge loop would give is what the table's
    edges are, bit for bit (tests/test_store_table.py compares the two)."""
    # read-only base arrays: the per-cell / per-edge slices below are read-only views (no
    # copy: read_npz's arrays own their data, so the EdgeTable keeps them as they are)
    f = {k: _ro(v, np.int64 if k in _INT_ARRAYS else np.float64) for k, v in a.items()}
    for k in _INT_ARRAYS:
        if a[k].dtype.kind not in "iu":
            raise ValueError(f"array {k!r} is not integer")
    for k, v in f.items():
        if k not in _INT_ARRAYS and k != "edge_normal" and not np.all(np.isfinite(v)):
            raise ValueError(f"array {k!r} has non-finite entries")
    slices = make_slices(scenario.abstraction, tol=tol)
    if check_slices and (f["slice_lohi"].shape != (len(slices), 2) or not np.array_equal(
            f["slice_lohi"], np.array([[s.lo, s.hi] for s in slices], float).reshape(-1, 2))):
        raise ValueError("the stored slices differ from the abstraction's")
    districts = tuple(split(f["districts_xy"], f["districts_off"]))
    obstacles = tuple(split(f["obstacles_xy"], f["obstacles_off"]))
    n = len(f["cell_slice"])
    _check_offsets(f["cell_A"], f["cell_rows_off"])
    _check_offsets(f["cell_b"], f["cell_rows_off"])
    _check_offsets(f["cell_V"], f["cell_vert_off"])
    slice_ = f["cell_slice"]
    if not (len(f["cell_rows_off"]) - 1 == len(f["cell_vert_off"]) - 1 == len(f["cell_center"])
            == len(f["cell_radius"]) == n == len(f["cell_district"])) or (
            n and (slice_.min() < 0 or slice_.max() >= len(slices))):
        raise ValueError("cell arrays of different lengths or slices out of range")
    cells = _cells(f, slice_.tolist(), f["cell_district"].tolist())
    cs = CSpace(slices=slices, districts=districts, obstacles=obstacles, cells=cells,
                clearance=float(meta["clearance"]), abstraction=scenario.abstraction, tol=tol,
                build_seconds=float(meta.get("cspace_seconds", 0.0)),
                cspace_hash=str(meta["cspace_hash"]), stats=dict(meta.get("stats", {})))
    u, v, kind = f["edge_u"], f["edge_v"], f["edge_kind"]
    m = len(u)
    _check_offsets(f["edge_A"], f["edge_rows_off"])
    _check_offsets(f["edge_b"], f["edge_rows_off"])
    if not (len(f["edge_rows_off"]) - 1 == len(v) == len(kind) == len(f["edge_center"]) == m) or (
            m and (u.min() < 0 or v.max() >= n or bool(np.any(u >= v))
                   or not bool(np.all((kind == 0) | (kind == 1))))):
        raise ValueError("edge arrays of different lengths or cells out of range")
    # the table reads these by edge: a length the layout check let through would fail later
    if not (len(f["edge_normal"]) == len(f["edge_offset"]) == len(f["edge_theta"])
            == len(f["edge_radius"]) == m):
        raise ValueError("edge arrays of different lengths")
    lateral = kind == 0
    lateral.setflags(write=False)
    normal, offset = f["edge_normal"], f["edge_offset"]
    if not np.all(np.isfinite(normal[lateral])):
        raise ValueError("a lateral edge has a non-finite normal")
    # A rotational region has no hyperplane: every writer stores NaN normals and offset 0.0
    # (+0.0) for it, and the table's edges say normal None, offset 0.0. Anything else would
    # be a table array that differs from its edges: refused.
    rot = ~lateral
    if not np.all(np.isnan(normal[rot])) or np.any(offset[rot].view(np.int64) != 0):
        raise ValueError("a rotational edge has a hyperplane (a normal or an offset)")
    edges = EdgeTable(u, v, lateral, f["edge_rows_off"], f["edge_A"], f["edge_b"], normal,
                      offset, f["edge_theta"], f["edge_center"], f["edge_radius"])
    return CellGraph(cspace=cs, edges=edges,
                     build_seconds=float(meta.get("graph_seconds", 0.0))), f["slice_lohi"]
