"""A portable feedback policy: the abstraction's controller as plain arrays (docs/policy.md).

:func:`export_policy` writes a :class:`~corral.control.FeedbackPlan` to ``policy.json`` or
``policy.npz`` (schema :data:`SCHEMA_VERSION`); :func:`load_policy` reads it back as a
:class:`Policy` whose :meth:`~Policy.velocity` gives the same answer as the in-memory plan,
without rebuilding anything (no C-space, no LPs, no Qhull).

A :class:`Policy` *is* the runtime core's :class:`corral.table.PlanTable` (cells, plan,
fields: struct of arrays) plus the file's header, and the file is exactly this table on disk;
its queries are :mod:`corral.table`'s point location and field law. This module needs NumPy,
the standard library, corral's leaf modules (:mod:`corral.errors`, :mod:`corral.limits`,
:mod:`corral.archive`, :mod:`corral.fileio`) and :mod:`corral.table` only, so a robot can run
it; it sits below :mod:`corral.control` and names none of its types (README, "Layers").
Files are read in bounded memory (:mod:`corral.archive`: sizes, compression ratio and
declared shapes are checked before anything is decompressed). The checksum is unkeyed: it
catches damage, not forgery. Re-certification of the cells and exit regions against a
scenario's geometry lives above, in :mod:`corral.certify`:
``corral.load_policy(path, scenario=...)`` (or :func:`corral.certify.load_policy`) reads the
file with :func:`load_policy` here, then certifies it.

:class:`~corral.control.FeedbackPlan` itself answers its queries through a
:class:`Policy` built in memory (:func:`corral.control.policy_from_feedback`), so the two
share one implementation of the point location and of the fields, and agree bit for bit.

Coordinates
-----------
A state is ``(x, y, θ, w, h)``: centre in the world frame (m), orientation θ (rad, any value,
counter-clockwise from the world x axis), width and height (m). A velocity is
``(ẋ, ẏ, θ̇, ẇ, ḣ)`` (m/s, rad/s). The fields are stored in the *scaled local* coordinates of
each cell's slice, ``z = (x, y, ℓ_θ θ_loc, w, h)`` (all m), with ``θ_loc`` θ wrapped into
``[mid − π, mid + π)`` (``mid`` the slice's middle angle) and ℓ_θ = ``theta_scale`` (m/rad).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .archive import Member, check_shapes, nesting_depth, read_npz
from .errors import ControlError, PolicyError, write_error
from .fileio import atomic_file
from .limits import DEFAULT_LIMITS, Limits
from .table import (
    KIND_EXIT,
    KIND_GOAL,
    KIND_NONE,
    THETA,
    PlanTable,
    as_states,
    cell_velocity,
    field,
    locate,
    locate_one,
    outer_box,
    speed_limited,
    velocity_one,
)

__all__ = ["FORMAT", "SCHEMA_VERSION", "Policy", "PolicySource", "export_policy", "load_policy",
           "read_policy", "policy_format", "scenario_hash", "speed_limited", "field_at",
           "outer_box", "EDGE_KINDS", "KIND_NONE", "KIND_EXIT", "KIND_GOAL", "THETA"]

FORMAT = "corral-policy"
#: Version of the file schema written by :func:`export_policy` (docs/policy.md). Bump it on
#: any change of meaning, name, shape or unit of a field; :func:`load_policy` reads only it.
SCHEMA_VERSION = 1

FloatArray = NDArray[np.float64]
EXIT_NONE, EXIT_LATERAL, EXIT_ROTATIONAL = 0, 1, 2
EDGE_KINDS = {"": EXIT_NONE, "lateral": EXIT_LATERAL, "rotational": EXIT_ROTATIONAL}

# (name, dtype, shape with symbolic sizes): the arrays of a policy file, in checksum order.
# n = cells, q = slices, R = 4-D cell rows, X = exit-region rows.
_ARRAYS: tuple[tuple[str, str, tuple[str | int, ...]], ...] = (
    ("slice_lo", "f8", ("q",)),
    ("slice_hi", "f8", ("q",)),
    ("goal", "f8", (5,)),
    ("cell_slice", "i8", ("n",)),
    ("cell_row_start", "i8", ("n+1",)),
    ("cell_A", "f8", ("R", 4)),
    ("cell_b", "f8", ("R",)),
    ("cell_box", "f8", ("n", 2, 4)),
    ("cost_to_go", "f8", ("n",)),
    ("successor", "i8", ("n",)),
    ("successor_edge", "i8", ("n",)),
    ("field_kind", "i8", ("n",)),
    ("exit_kind", "i8", ("n",)),
    ("exit_row", "i8", ("n",)),
    ("exit_normal", "f8", ("n", 5)),
    ("exit_offset", "f8", ("n",)),
    ("exit_center", "f8", ("n", 5)),
    ("exit_radius", "f8", ("n",)),
    ("rho", "f8", ("n",)),
    ("eps", "f8", ("n",)),
    ("exit_region_row_start", "i8", ("n+1",)),
    ("exit_region_A", "f8", ("X", 5)),
    ("exit_region_b", "f8", ("X",)),
)
_ARRAY_NAMES = tuple(a[0] for a in _ARRAYS)
# header entries: name -> accepted Python types
_HEADER: dict[str, tuple[type, ...]] = {
    "format": (str,), "schema_version": (int,), "corral_version": (str,), "name": (str,),
    "cspace_hash": (str,), "scenario_hash": (str,), "theta_scale": (float, int),
    "gain": (float, int), "speed": (float, int), "limit": (str,),
    "goal_tolerance": (float, int), "blend": (bool,), "blend_time": (float, int),
    "tol_feas": (float, int), "tol_angle": (float, int),
    "num_cells": (int,), "num_slices": (int,), "checksum": (str,),
}


def _ro(x: ArrayLike, dtype: str) -> NDArray:
    """A read-only C-contiguous copy (``corral.geometry.hpoly.readonly`` is not used: it would
    import SciPy, and this module must stay NumPy-only)."""
    a = np.array(x, dtype=np.dtype(dtype).newbyteorder("="), copy=True, order="C")
    a.setflags(write=False)
    return a


def scenario_hash(cspace_hash: str, goal: ArrayLike, costs: Mapping[str, Any],
                  control: Mapping[str, Any]) -> str:
    """SHA-256 of everything a policy depends on: the C-space (``cspace_hash``, the scenario's
    workspace and abstraction), the goal ``(x, y, θ, w, h)``, the costs and the control
    parameters. The start does not enter: the plan covers the goal's whole component."""
    doc = {"cspace_hash": cspace_hash, "goal": [float(v) for v in np.asarray(goal, float)],
           "costs": dict(costs), "control": dict(control)}
    h = hashlib.sha256(b"corral-policy-scenario-v1")
    h.update(json.dumps(doc, sort_keys=True).encode())
    return h.hexdigest()


# -------------------------------------------------------------------- the field law
# One formula (METHOD.md 6) for every caller, in corral.table: ``field`` (rows of cells and
# points; one point in plain floats is a batch of one) and ``speed_limited``. Re-exported here.


def field_at(kind: int, e: Sequence[float], a: Sequence[float], rho: float, eps: float,
             z: Sequence[float], *, gain: float, speed: float, limit: str) -> list[float]:
    """The applied field ``u`` (scaled m/s) of one cell at one scaled local point ``z``: the
    batch of one of :func:`corral.table.field` (kept for callers of the old name)."""
    return field(int(kind), e, a, rho, eps, z, gain=gain, speed=speed, limit=limit)


@dataclass(frozen=True, eq=False)
class Policy(PlanTable):
    """The feedback controller of the abstraction as plain read-only arrays: a
    :class:`corral.table.PlanTable` (the cells, the plan and the fields) plus its file header.

    Build it with :func:`load_policy` (from a file) or
    :func:`corral.control.policy_from_feedback` (from a :class:`~corral.control.FeedbackPlan`).
    The field meanings, units and frames are those of docs/policy.md (schema
    :data:`SCHEMA_VERSION`); in short, per cell i: its 4-D rows
    ``cell_A[r] · (x, y, w, h) <= cell_b[r]`` for ``r`` in
    ``cell_row_start[i]:cell_row_start[i+1]`` (m), its slice ``[slice_lo, slice_hi]`` (rad),
    and, for ``field_kind[i] != 0``, the field ``V = (e − z) + ε σ(|t|/ρ) a`` of METHOD.md 6
    (``e = exit_center``, ``a = exit_normal``, scaled local coordinates, m). The queries are
    those of :mod:`corral.table` (:func:`~corral.table.locate`,
    :func:`~corral.table.cell_velocity`, :func:`~corral.table.field`) on this table.
    """

    name: str
    cspace_hash: str
    scenario_hash: str
    corral_version: str
    goal_tolerance: float
    blend: bool
    blend_time: float

    def __post_init__(self) -> None:
        for name, dtype, _ in _ARRAYS:
            a = getattr(self, name)
            if not (isinstance(a, np.ndarray) and not a.flags.writeable
                    and a.dtype == np.dtype(dtype)):
                object.__setattr__(self, name, _ro(a, dtype))
        _validate(self)

    def __repr__(self) -> str:
        return (f"Policy(name={self.name!r}, cells={self.num_cells}, slices={self.num_slices}, "
                f"schema_version={SCHEMA_VERSION}, scenario_hash={self.scenario_hash[:12]!r})")

    @property
    def schema_version(self) -> int:
        return SCHEMA_VERSION

    # ---------------------------------------------------------------- point location
    def locate(self, states: ArrayLike) -> NDArray[np.intp]:
        """The controlling cell of each state ``(x, y, θ, w, h)`` (n, 5); -1 outside the goal's
        component: :func:`corral.table.locate` (among the cells holding the state, closed,
        within ``tol_feas`` and ``tol_angle``, the least cost-to-go wins, then the least
        index; a state with NaN or inf entries is in no cell).

        Raises
        ------
        ControlError
            States that are not real numbers of shape (n, 5) or (5,).
        """
        return locate(self, states)

    def cell_of(self, state: ArrayLike) -> int:
        """The controlling cell of one state (see :meth:`locate`); -1 outside the goal's
        component (the batch of one of :func:`corral.table.locate`)."""
        return locate_one(self, as_states(state, one=True).tolist())

    # ---------------------------------------------------------------- fields
    def cell_velocity(self, cell: int | ArrayLike, states: ArrayLike) -> FloatArray:
        """``(ẋ, ẏ, θ̇, ẇ, ḣ)`` (n, 5) of the field of ``cell`` (one int, or one per state)
        at physical states, whether or not the states lie in it
        (:func:`corral.table.cell_velocity`)."""
        return cell_velocity(self, cell, states)

    def velocity_batch(self, states: ArrayLike) -> FloatArray:
        """``(ẋ, ẏ, θ̇, ẇ, ḣ)`` (n, 5) at physical states (m/s, rad/s); NaN rows outside the
        goal's component (and for states with NaN or inf entries). Vectorised over all
        states at once.

        Raises
        ------
        ControlError
            States that are not real numbers of shape (n, 5) or (5,).
        """
        S = as_states(states)
        cells = self.locate(S)
        out = np.full(S.shape, np.nan)
        ok = np.flatnonzero(cells >= 0)
        if len(ok):
            out[ok] = cell_velocity(self, cells[ok], S[ok])
        return out

    def velocity(self, state: ArrayLike) -> FloatArray:
        """``(ẋ, ẏ, θ̇, ẇ, ḣ)`` at one physical state (m/s, rad/s): the batch of one of
        :meth:`velocity_batch` (plain floats, the same bits).

        Raises
        ------
        ControlError
            When the state is in no cell of the goal's component, has NaN or inf entries,
            or is not five real numbers.
        """
        s = as_states(state, one=True).tolist()
        if not all(map(math.isfinite, s)):
            raise ControlError(f"state {s} has non-finite entries")
        c = locate_one(self, s)
        if c < 0:
            raise ControlError(f"state {s} is in no cell of the goal's component")
        return np.array(velocity_one(self, c, s))

    # ---------------------------------------------------------------- files
    def header(self) -> dict[str, Any]:
        """The scalar entries of the file (docs/policy.md), checksum included."""
        h = {
            "format": FORMAT, "schema_version": SCHEMA_VERSION,
            "corral_version": self.corral_version, "name": self.name,
            "cspace_hash": self.cspace_hash, "scenario_hash": self.scenario_hash,
            "theta_scale": self.theta_scale, "gain": self.gain, "speed": self.speed,
            "limit": self.limit, "goal_tolerance": self.goal_tolerance,
            "blend": self.blend, "blend_time": self.blend_time, "tol_feas": self.tol_feas,
            "tol_angle": self.tol_angle,
            "num_cells": self.num_cells, "num_slices": self.num_slices,
        }
        h["checksum"] = _checksum(h, self.arrays())
        return h

    def arrays(self) -> dict[str, NDArray]:
        """The arrays of the file by name (read-only views)."""
        return {name: getattr(self, name) for name in _ARRAY_NAMES}



# -------------------------------------------------------------------- validation
def _validate(p: Policy) -> None:
    """Shapes, index ranges and consistency; raises PolicyError."""
    n, q = len(p.cell_slice), len(p.slice_lo)
    R, X = len(p.cell_b), len(p.exit_region_b)
    sizes = {"n": n, "n+1": n + 1, "q": q, "R": R, "X": X}
    for name, _, shape in _ARRAYS:
        want = tuple(sizes[d] if isinstance(d, str) else d for d in shape)
        got = getattr(p, name).shape
        if got != want:
            raise PolicyError(f"array {name!r} has shape {got}, expected {want}")
    if p.limit not in ("norm", "axis"):
        raise PolicyError(f"limit must be 'norm' or 'axis', got {p.limit!r}")
    for k in ("theta_scale", "gain", "speed", "goal_tolerance", "blend_time"):
        v = getattr(p, k)
        if not (math.isfinite(v) and v > 0):
            raise PolicyError(f"{k} must be a finite number > 0, got {v!r}")
    if not (p.tol_feas >= 0 and p.tol_angle >= 0):
        raise PolicyError("tolerances must be >= 0")
    for start, total, what in ((p.cell_row_start, R, "cell"),
                               (p.exit_region_row_start, X, "exit_region")):
        if n and (start[0] != 0 or start[-1] != total or np.any(np.diff(start) < 0)):
            raise PolicyError(f"{what}_row_start is not a partition of the rows")
    if np.any(np.diff(p.cell_row_start) == 0):
        raise PolicyError("a cell has no rows")
    if np.any((p.cell_slice < 0) | (p.cell_slice >= q)):
        raise PolicyError("cell_slice out of range")
    if np.any(~np.isin(p.field_kind, (KIND_NONE, KIND_EXIT, KIND_GOAL))):
        raise PolicyError("field_kind must be 0, 1 or 2")
    has = p.field_kind != KIND_NONE
    ex = p.field_kind == KIND_EXIT
    if np.any(np.isnan(p.cost_to_go)) or np.any(~np.isfinite(p.cost_to_go[has])):
        raise PolicyError("cost_to_go must be finite exactly on the cells with a field")
    if np.any(np.isfinite(p.cost_to_go[~has])):
        raise PolicyError("cost_to_go must be finite exactly on the cells with a field")
    if np.any((p.successor[ex] < 0) | (p.successor[ex] >= n)) or np.any(p.successor[~ex] != -1):
        raise PolicyError("successor must be a cell for exit fields and -1 elsewhere")
    if np.any(p.field_kind[p.successor[ex]] == KIND_NONE):
        raise PolicyError("a successor has no field")
    if np.any(~np.isin(p.exit_kind[ex], (EXIT_LATERAL, EXIT_ROTATIONAL))):
        raise PolicyError("exit_kind must be 1 or 2 for exit fields")
    floats = ("slice_lo", "slice_hi", "goal", "cell_A", "cell_b", "cell_box", "exit_normal",
              "exit_offset", "exit_center", "exit_radius", "rho", "eps", "exit_region_A",
              "exit_region_b")
    for name in floats:
        if not np.all(np.isfinite(getattr(p, name))):
            raise PolicyError(f"array {name!r} has non-finite entries")
    if np.any(p.cell_box[:, 0] > p.cell_box[:, 1]):
        raise PolicyError("cell_box: a lower corner above its upper corner")
    if np.any(p.slice_hi <= p.slice_lo):
        raise PolicyError("every slice needs slice_hi > slice_lo")
    if np.any(p.rho[ex] <= 0) or np.any(p.eps[ex] <= 0):
        raise PolicyError("rho and eps must be > 0 for exit fields")


def _canonical(name: str, a: ArrayLike, dtype: str) -> NDArray:
    return np.ascontiguousarray(np.asarray(a), dtype=np.dtype(dtype).newbyteorder("<"))


def _checksum(header: Mapping[str, Any], arrays: Mapping[str, ArrayLike]) -> str:
    """SHA-256 of the header (without ``checksum``, canonical JSON) and of every array
    (little-endian, C order, in schema order): the same for a JSON and an npz file."""
    h = hashlib.sha256(b"corral-policy-checksum-v1")
    hd = {k: v for k, v in header.items() if k != "checksum"}
    h.update(json.dumps(hd, sort_keys=True).encode())
    for name, dtype, _ in _ARRAYS:
        a = _canonical(name, arrays[name], dtype)
        h.update(f"|{name}:{dtype}:{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


# -------------------------------------------------------------------- files
def policy_format(path: str | os.PathLike, fmt: str | None = None) -> str:
    """``"json"`` or ``"npz"``: ``fmt`` if given, else from the suffix of ``path``.

    Raises
    ------
    PolicyError
        For any other format or suffix.
    """
    path = Path(path)
    fmt = fmt or path.suffix.lower().lstrip(".")
    if fmt not in ("json", "npz"):
        raise PolicyError(f"{path}: a policy file ends in .json or .npz (or give the format)")
    return fmt


def _json_array(a: NDArray) -> Any:
    """Nested lists; non-finite floats (only +inf in cost_to_go) as null."""
    if a.dtype.kind == "f":
        obj = a.astype(object)
        obj[~np.isfinite(a)] = None
        return obj.tolist()
    return a.tolist()


class PolicySource(Protocol):
    """What makes a :class:`Policy`: a :class:`corral.control.FeedbackPlan` (this module, below
    the control layer, names none of its types)."""

    def to_policy(self, *, name: str = "") -> Policy:
        """The policy, stored with ``name``."""
        ...


def export_policy(source: PolicySource | Policy, path: str | os.PathLike, *,
                  format: str | None = None, name: str = "") -> Path:
    """Write a policy file (schema :data:`SCHEMA_VERSION`, docs/policy.md), atomically.

    Parameters
    ----------
    source : FeedbackPlan or Policy
        A :class:`Policy`, or anything with ``to_policy(name=)`` (:class:`PolicySource`, e.g.
        a :class:`corral.control.FeedbackPlan`).
    path : path-like
        ``*.json`` (text, exact: floats are written with ``repr``) or ``*.npz`` (compressed
        NumPy arrays plus a JSON header); or choose with ``format``.
    format : {"json", "npz"}, optional
    name : str
        Stored as ``name`` (e.g. the scenario's), when ``source`` is not a Policy.

    Returns
    -------
    Path
        The file written. On any error nothing is left at ``path`` (or the old file stays).

    Raises
    ------
    PolicyError
        A bad suffix or format, ``path`` is a folder, or its parent cannot be made (exit 2).
    WriteError
        The system refused the write (disk full, permission denied: exit 5); the temporary
        file is removed and a file already at ``path`` is intact.
    """
    path = Path(path)
    fmt = policy_format(path, format)
    check_output_path(path)
    pol = source if isinstance(source, Policy) else source.to_policy(name=name)
    header = pol.header()
    arrays = pol.arrays()
    try:
        (path.parent if str(path.parent) else Path(".")).mkdir(parents=True, exist_ok=True)
        with atomic_file(path) as fh:
            if fmt == "json":
                doc = dict(header)
                doc["arrays"] = {k: _json_array(v) for k, v in arrays.items()}
                fh.write((json.dumps(doc, allow_nan=False, separators=(",", ":")) + "\n")
                         .encode())
            else:
                hb = np.frombuffer(json.dumps(header, sort_keys=True).encode(), np.uint8)
                # numpy's stubs match **arrays against allow_pickle: bool; the keys are names
                np.savez_compressed(fh, header=hb, **arrays)  # type: ignore[arg-type]
    except OSError as exc:
        raise write_error(path, exc, PolicyError) from None
    return path


def check_output_path(path: str | os.PathLike) -> None:
    """Refuse, before any work, a policy output path that is a folder (exit 2)."""
    path = Path(path)
    if path.is_dir():
        raise PolicyError(f"--out {path} is a folder; give a file name, e.g. "
                          f"{path / 'policy.npz'}")


def _check_layout(members: Mapping[str, Member]) -> None:
    """Shapes from the members' headers, before anything is decompressed: the symbolic sizes
    of :data:`_ARRAYS` agree across arrays (so no array is larger than the file's data
    says), the header is a byte string."""
    h = members.get("header")
    if h is None or h.dtype != np.uint8 or len(h.shape) != 1:
        raise PolicyError("not a policy file (no header)")
    # a missing name is reported, with every other missing name, by load_policy
    check_shapes(members, {name: shape for name, _, shape in _ARRAYS}, PolicyError)


def _read(path: Path, fmt: str, limits: Limits) -> tuple[dict[str, Any], dict[str, Any]]:
    if fmt == "json":
        size = path.stat().st_size
        if size > limits.max_input_bytes:
            raise PolicyError(f"{path}: the file has {size} bytes, more than the limit "
                              f"max_input_bytes = {limits.max_input_bytes}")
        text = path.read_bytes()
        # an upper bound on the document's values, before parsing (a parsed value costs up
        # to ~64 bytes: a file of "[]," would take ~20x its size); a JSON policy takes ~5x its
        # size to read (measured: 12 MB for the 2.3 MB policy of examples/room_32_32_4.toml)
        items = text.count(b",") + text.count(b"[") + text.count(b"{") + 1
        if items > limits.max_document_items:
            raise PolicyError(f"{path}: about {items} JSON values, more than the limit "
                              f"max_document_items = {limits.max_document_items} (use the "
                              ".npz format for large policies)")
        try:
            doc = json.loads(text.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise PolicyError(f"{path}: not a JSON policy file ({exc})") from None
        except RecursionError:
            raise PolicyError(f"{path}: nested deeper than max_nesting = "
                              f"{limits.max_nesting}") from None
        if nesting_depth(doc, limits.max_nesting) > limits.max_nesting:
            raise PolicyError(f"{path}: nested deeper than max_nesting = "
                              f"{limits.max_nesting}")
        if not isinstance(doc, dict) or not isinstance(doc.get("arrays"), dict):
            raise PolicyError(f"{path}: not a policy file (no 'arrays' object)")
        raw = doc.pop("arrays")
        extra = sorted(set(raw) - set(_ARRAY_NAMES))
        if extra:
            raise PolicyError(f"{path}: unknown arrays {', '.join(map(repr, extra[:5]))}")
        return doc, raw

    def check(members: Mapping[str, Member]) -> None:
        try:
            _check_layout(members)
        except PolicyError as exc:
            raise PolicyError(f"{path}: {exc}") from None

    data = read_npz(path, names={"header", *_ARRAY_NAMES}, error=PolicyError, limits=limits,
                    check=check)
    try:
        header = json.loads(data.pop("header").tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PolicyError(f"{path}: garbled header ({exc})") from None
    except RecursionError:
        raise PolicyError(f"{path}: header nested deeper than max_nesting = "
                          f"{limits.max_nesting}") from None
    if not isinstance(header, dict) or nesting_depth(header, limits.max_nesting) > \
            limits.max_nesting:
        raise PolicyError(f"{path}: garbled header")
    return header, data


def _as_array(name: str, value: Any, dtype: str, path: Path) -> NDArray:
    """A read-only array of ``dtype`` (native byte order) from a file's value, copied only
    when its dtype or layout differs."""
    try:
        if name == "cost_to_go" and isinstance(value, list):
            # JSON null stands for +inf (outside the goal's component), here only
            value = [math.inf if v is None else v for v in value]
        a = np.asarray(value)
        if dtype == "i8" and a.dtype.kind not in "iu" and a.size:
            raise TypeError("not integers")
        if dtype == "f8" and a.dtype.kind not in "fiu" and a.size:
            raise TypeError("not numbers")
        a = np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("="))
    except (TypeError, ValueError, OverflowError) as exc:
        raise PolicyError(f"{path}: array {name!r} is garbled ({exc})") from None
    a.setflags(write=False)
    return a


def _load(path: Path, fmt: str, limits: Limits, *, require_checksum: bool
          ) -> tuple[Policy, bool]:
    """The policy of a file, and whether its checksum holds (with ``require_checksum`` a
    mismatch is refused before the arrays are validated)."""
    if not path.exists():
        raise PolicyError(f"{path}: no such file")
    if not path.is_file():
        raise PolicyError(f"{path}: not a file")
    header, raw = _read(path, fmt, limits)
    if header.get("format") != FORMAT:
        raise PolicyError(f"{path}: not a corral policy file (format {header.get('format')!r})")
    ver = header.get("schema_version")
    if ver != SCHEMA_VERSION:
        raise PolicyError(f"{path}: schema version {ver!r} is not supported (this corral reads "
                          f"version {SCHEMA_VERSION})")
    for k, types in _HEADER.items():
        v = header.get(k)
        if not isinstance(v, types) or (isinstance(v, bool) and bool not in types):
            raise PolicyError(f"{path}: header entry {k!r} is missing or garbled ({v!r})")
    missing = [n for n in _ARRAY_NAMES if n not in raw]
    if missing:
        raise PolicyError(f"{path}: missing arrays {', '.join(missing)}")
    # Any: the arrays are passed by name to Policy, whose fields mypy checks one by one
    arrays: dict[str, Any] = {name: _as_array(name, raw[name], dtype, path)
                              for name, dtype, _ in _ARRAYS}
    del raw
    try:
        checksum_ok = _checksum(header, arrays) == header["checksum"]
    except (ValueError, TypeError, RecursionError) as exc:
        raise PolicyError(f"{path}: garbled arrays ({exc})") from None
    if require_checksum and not checksum_ok:
        raise PolicyError(f"{path}: checksum mismatch (the file was modified or damaged)")
    kw = {f.name: header[f.name] for f in fields(Policy) if f.name in header}
    for k in ("theta_scale", "gain", "speed", "goal_tolerance", "blend_time", "tol_feas",
              "tol_angle"):
        kw[k] = float(kw[k])
    try:
        pol = Policy(**kw, **arrays)
    except PolicyError as exc:
        raise PolicyError(f"{path}: {exc}") from None
    if pol.num_cells != header["num_cells"] or pol.num_slices != header["num_slices"]:
        raise PolicyError(f"{path}: num_cells/num_slices do not match the arrays")
    return pol, checksum_ok


def read_policy(path: str | os.PathLike, *, format: str | None = None,
                limits: Limits = DEFAULT_LIMITS) -> tuple[Policy, bool]:
    """Read a policy file without trusting its checksum (for :mod:`corral.certify`).

    The file must still be readable and self-consistent (format, schema, header types,
    array shapes and index ranges).

    Returns
    -------
    policy : Policy
    checksum_ok : bool
        Whether the file's checksum matches its content.

    Raises
    ------
    PolicyError
        An unreadable or inconsistent file (exit 2).
    """
    path = Path(path)
    return _load(path, policy_format(path, format), limits, require_checksum=False)


def load_policy(path: str | os.PathLike, *, format: str | None = None,
                expect_scenario_hash: str | None = None,
                limits: Limits = DEFAULT_LIMITS) -> Policy:
    """Read a policy file written by :func:`export_policy`; nothing is rebuilt.

    This reads only (NumPy only). To also re-certify the file against a scenario's geometry,
    use ``corral.load_policy(path, scenario=...)`` (:func:`corral.certify.load_policy`,
    docs/certify.md): certification needs the geometry layers, which sit above this module.

    Parameters
    ----------
    path : path-like
        ``*.json`` or ``*.npz`` (or choose with ``format``).
    expect_scenario_hash : str, optional
        Reject the file unless its ``scenario_hash`` is this one.
    limits : Limits
        Bounds on the file (size, compression ratio, nesting), checked before decompressing
        or parsing.

    Raises
    ------
    PolicyError
        Missing, garbled or truncated file, wrong format or schema version, failed checksum,
        inconsistent arrays, or a different scenario hash (exit 2).
    """
    path = Path(path)
    pol, _ = _load(path, policy_format(path, format), limits, require_checksum=True)
    if expect_scenario_hash is not None and pol.scenario_hash != expect_scenario_hash:
        raise PolicyError(f"{path}: made for scenario hash {pol.scenario_hash[:12]}..., "
                          f"expected {expect_scenario_hash[:12]}...")
    return pol
