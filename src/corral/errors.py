"""The exception hierarchy of corral.

All exceptions raised on purpose derive from :class:`CorralError`; the CLI turns them into a
message and an exit code (``ScenarioError``, ``MapError`` and ``RunFileError``: 2,
``PolicyError``: 2, ``NoPathError``: 3, ``VerificationError``: 4) without a traceback.
"""

from __future__ import annotations

import errno
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "CorralError",
    "ScenarioError",
    "MapError",
    "GeometryError",
    "EmptyCSpaceError",
    "NoPathError",
    "NoPathCertificate",
    "ControlError",
    "RunFileError",
    "PolicyError",
    "VerificationError",
    "CertificationError",
    "PlanError",
    "WriteError",
    "write_error",
]


class CorralError(Exception):
    """Base class of every error corral raises on purpose.

    Its own exit code, 6, is the CLI's "internal error": a computation failed in a way the
    input does not explain (:class:`GeometryError`, :class:`ControlError`). Input problems
    are exit 2, no path 3, a failed verification 4 (see :mod:`corral.cli` for the table).
    """

    exit_code: int = 6


class ScenarioError(CorralError, ValueError):
    """A scenario is malformed or inconsistent.

    Parameters
    ----------
    message : str
        What is wrong, in words.
    source : str, optional
        The file the scenario came from.
    key : str, optional
        The dotted key inside the file (``"workspace.obstacles[2]"``).
    """

    exit_code = 2

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None):
        self.message = message
        self.source = source
        self.key = key
        super().__init__(str(self))

    def __str__(self) -> str:
        where = ""
        if self.source:
            where += f"{self.source}: "
        if self.key:
            where += f"[{self.key}] "
        return f"{where}{self.message}"

    def with_source(self, source: str) -> ScenarioError:
        """Return a copy that names ``source`` as the file."""
        return type(self)(self.message, source=source, key=self.key)


class MapError(ScenarioError):
    """A map file (occupancy grid, polygon file) cannot be read or is invalid."""


class GeometryError(CorralError):
    """A geometric computation failed in a way the input does not explain (report it)."""


class EmptyCSpaceError(ScenarioError, GeometryError):
    """No rectangle the shape rows allow fits anywhere in the workspace: the C-space has no
    cells. An input problem (exit code 2), raised where the build finds it."""


@dataclass(frozen=True)
class NoPathCertificate:
    """Why there is no path: the start's and the goal's components of the cell graph.

    Attributes
    ----------
    start_cells : tuple of int
        The cells that contain the start state.
    goal_cells : tuple of int
        The cells that contain the goal state.
    start_component : frozenset of int
        Every cell reachable from the start cells.
    goal_component : frozenset of int
        Every cell reachable from the goal cells.
    """

    start_cells: tuple[int, ...]
    goal_cells: tuple[int, ...]
    start_component: frozenset[int]
    goal_component: frozenset[int]
    extra: dict[str, Any] = field(default_factory=dict)

    def check(self) -> bool:
        """True when the certificate is self-consistent: the components are disjoint."""
        return self.start_component.isdisjoint(self.goal_component)


class NoPathError(CorralError):
    """No sequence of cells joins the start to the goal.

    Attributes
    ----------
    certificate : NoPathCertificate
        The start and goal components; they are disjoint (``certificate.check()``).
    """

    exit_code = 3

    def __init__(self, message: str, certificate: NoPathCertificate):
        self.certificate = certificate
        super().__init__(message)


class ControlError(CorralError):
    """A state lies outside the feedback plan's domain, or a simulation broke an invariant the
    controller guarantees (the latter is a bug: report it)."""


class PlanError(CorralError):
    """A feedback plan failed its own re-check (:meth:`corral.planning.Plan.check`: a route
    that is not a chain of adjacent cells from a start cell to a goal cell at its cost-to-go).
    A bug, not an input problem: exit code 6 (internal)."""


class RunFileError(ScenarioError):
    """A run folder's file (``abstraction.csv``, ``summary.json``, ...) is missing or garbled."""


class PolicyError(CorralError, ValueError):
    """A policy file (``corral export``, :func:`corral.load_policy`) is missing, garbled, of
    another schema version, or made for another scenario."""

    exit_code = 2


class VerificationError(CorralError):
    """An independent check of a run found violations.

    Attributes
    ----------
    violations : list
        What was violated, where and when (see :mod:`corral.verify`).
    """

    exit_code = 4

    def __init__(self, message: str, violations: list[Any] | None = None):
        self.violations = list(violations or [])
        super().__init__(message)


class CertificationError(VerificationError):
    """A policy or C-space file failed its re-certification against a scenario
    (``corral certify``, ``corral.load_policy(path, scenario=...)``,
    ``corral.certify.load_graph(..., certify=True)``, ``--cspace FILE``): some cell or exit
    region is not proved safe (docs/certify.md). Exit code 4.

    Attributes
    ----------
    report : corral.certify.CertifyReport or None
        The whole report; ``violations`` holds its violations.
    """

    def __init__(self, message: str, report: Any = None):
        super().__init__(message, list(getattr(report, "violations", ()) or ()))
        self.report = report


class WriteError(CorralError):
    """The system could not write an output file (disk full, permission denied, read-only
    file system, I/O error). Nothing half-written is left, and a file that was at the path
    before is intact. Exit code 5 (the CLI's I/O failure)."""

    exit_code = 5


#: errno values that mean "the system refused the write", not "a bad output path".
_SYSTEM_ERRNOS = frozenset(getattr(errno, n) for n in (
    "ENOSPC", "EDQUOT", "EACCES", "EPERM", "EROFS", "EIO", "EFBIG", "ENOMEM", "ETXTBSY")
    if hasattr(errno, n))


def write_error(path: Any, exc: OSError, input_error: type[CorralError]) -> CorralError:
    """The typed error for an ``OSError`` met while writing ``path``: a :class:`WriteError`
    (exit 5) when the system refused (disk full, permissions, ...), else ``input_error``
    (a bad output path: a folder in the way, a parent that is a file; exit 2)."""
    why = exc.strerror or str(exc)
    cls = WriteError if exc.errno in _SYSTEM_ERRNOS else input_error
    return cls(f"cannot write {path}: {why}")
