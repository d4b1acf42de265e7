"""The one limits object of corral: how much work any input may ask for.

Every reader and every stage that a hostile or mistaken input could make run without bound
(a huge grid, a tiny ``slice_deg``, a decompression bomb, a deeply nested document) checks
against a :class:`Limits`, passed explicitly as ``limits=`` where a caller may want other
bounds, and raises a :class:`~corral.errors.CorralError` with exit code 2 that names the key
and the limit. No other module hard-codes such a bound.

The defaults are chosen so that every input within them is read and validated in seconds and
well under 1 GiB on a 2-core machine, while the largest maps the project ships and benchmarks
(a 300 × 180 m warehouse, Moving AI city maps) stay inside them. A user with a bigger problem
raises a limit knowingly: ``scenario_from_dict(data, limits=Limits(max_grid_cells=...))``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

__all__ = ["Limits", "DEFAULT_LIMITS"]


@dataclass(frozen=True, slots=True)
class Limits:
    """Named bounds on input sizes.

    Attributes
    ----------
    min_slice_deg : float
        Smallest θ-slice width, degrees (360 / this is the most slices).
    max_polygon_vertices : int
        Vertices of one polygon (boundary, obstacle, district, one ring of a file's polygon).
    max_total_vertices : int
        Vertices of all polygons of a scenario together.
    max_obstacles : int
        Obstacle polygons (given, from a polygon file, or rectangles from a grid map).
    max_districts : int
        Districts given explicitly.
    max_grid_cells : int
        Cells (width × height) of an occupancy grid, checked from the header before any pixel
        is read.
    max_robots : int
        Robots in ``[group]``.
    max_nesting : int
        Depth of nested lists and tables in TOML, JSON, GeoJSON and YAML documents.
    max_input_bytes : int
        Size of a text input file (scenario, map YAML, polygon file, run CSV or JSON), bytes.
    max_archive_bytes : int
        Total uncompressed size of the members of a ``.npz`` archive (policy, C-space),
        checked from the archive's directory before anything is decompressed, bytes.
    max_compression_ratio : float
        Largest uncompressed / compressed size of an archive member (NumPy's own compression
        of float tables stays far below it; a decompression bomb does not).
    max_coordinate : float
        Largest ``|coordinate|`` of any input point, m (beyond it a double cannot resolve the
        scene's tolerances).
    max_scene_ratio : float
        Start, goal and every given length must lie within this many scene extents of the
        boundary (a length 10⁶ times the scene is a typo, not a plan).
    max_samples : int
        Samples (rows) of a run file, and dense samples a check may create.
    connect_timeout : float
        Seconds to wait for a Dask scheduler to connect and answer.
    """

    min_slice_deg: float = 1.0
    max_polygon_vertices: int = 5_000
    max_total_vertices: int = 200_000
    max_obstacles: int = 50_000
    max_districts: int = 10_000
    max_grid_cells: int = 4_000_000
    max_robots: int = 10_000
    max_nesting: int = 64
    max_input_bytes: int = 256 * 2**20
    max_archive_bytes: int = 512 * 2**20
    max_compression_ratio: float = 200.0
    max_coordinate: float = 1e9
    max_scene_ratio: float = 1e3
    max_samples: int = 20_000_000
    connect_timeout: float = 30.0

    def with_(self, **changes: Any) -> Limits:
        """A copy with some bounds replaced."""
        return replace(self, **changes)


#: The bounds used when a caller gives none.
DEFAULT_LIMITS = Limits()
