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
        Cells (width × height) of the occupancy grid a workspace is built from; a bigger map
        (up to ``max_map_pixels``) is coarsened conservatively to fit (``docs/maps.md``).
    max_map_pixels : int
        Pixels (cells) of a map image or Moving AI map, or cells of an OccupancyGrid message,
        checked from the header before any pixel is read (8000 × 8000: ~0.5 GiB peak for an
        RGBA PNG, measured in ``docs/maps.md``).
    max_robots : int
        Robots in ``[group]``. Planning does not depend on N, but ``corral run`` simulates
        every robot at every sample: on the paper example 1,000 robots take 0.5 s (formation,
        navigation) to 16 s (Voronoi) and ~260 MiB; 10,000 would take minutes and over 1 GiB.
    max_nesting : int
        Depth of nested lists and tables in TOML, JSON, GeoJSON and YAML documents.
    max_input_bytes : int
        Size of a text input file (scenario, map YAML, polygon file, run CSV or JSON), bytes.
    max_scenario_bytes : int
        Size of a scenario TOML file, bytes, checked before reading: Python's TOML parser
        reads ~2 MB/s and makes up to ~27 bytes per byte of worst-case input (``[[],[],...]``:
        8 MiB parse in ~4 s to ~215 MB; measured at 16 MiB: 7.8 s, 427 MB), while 200 000
        vertices (``max_total_vertices``) at 6 significant digits take ~4 MB of TOML. Bigger
        geometry belongs in a polygon file or a map (``max_input_bytes``).
    max_yaml_bytes : int
        Size of a YAML file (a ROS map's), bytes: PyYAML composes in pure Python at about
        70 kB/s and 300 bytes of memory per byte of flow-style input.
    max_document_items : int
        Values (numbers, strings, arrays, objects) of a JSON document, counted before parsing
        from its commas, brackets and braces (an upper bound); a parsed value costs up to
        ~64 bytes (an empty list), so a 16 MiB file of ``[],`` would take ~0.4 GiB.
    max_archive_bytes : int
        Total uncompressed size of the members of a ``.npz`` archive (policy, C-space),
        checked from the archive's directory before anything is decompressed, bytes.
    max_compression_ratio : float
        Largest uncompressed / compressed size of an archive as a whole (NumPy's own
        compression of a policy or C-space stays at 3-40x; a decompression bomb is near
        zlib's 1000x). Not per member: a sorted index column alone compresses 90x on a
        1,400-cell map (corral.archive).
    max_coordinate : float
        Largest ``|coordinate|`` of any input point, m (beyond it a double cannot resolve the
        scene's tolerances).
    max_scene_ratio : float
        Start, goal and every given length must lie within this many scene extents of the
        boundary (a length 10⁶ times the scene is a typo, not a plan).
    max_samples : int
        Samples (rows) of a run file, and dense samples a check may create.
    max_sim_steps : int
        Integration steps a simulation may need, estimated before it starts from its time
        limit (the proved bound, or ``--max-time``) and ``[control] max_step``/``sample_dt``
        (about 30,000 steps/s on the development machine).
    max_run_samples : int
        Output samples a simulation may write (time limit / ``sample_dt``), estimated likewise.
    max_coverage_samples : int
        States ``corral plan --coverage-samples`` may sample (10⁵ take ~5 s and ~190 MiB on the
        paper example).
    connect_timeout : float
        Seconds to wait for a Dask scheduler to connect and answer.
    """

    min_slice_deg: float = 1.0
    max_polygon_vertices: int = 5_000
    max_total_vertices: int = 200_000
    max_obstacles: int = 50_000
    max_districts: int = 10_000
    max_grid_cells: int = 4_000_000
    max_map_pixels: int = 64_000_000
    max_robots: int = 1_000
    max_nesting: int = 64
    max_input_bytes: int = 256 * 2**20
    max_scenario_bytes: int = 8 * 2**20
    max_yaml_bytes: int = 64 * 2**10
    max_document_items: int = 4_000_000
    max_archive_bytes: int = 512 * 2**20
    max_compression_ratio: float = 200.0
    max_coordinate: float = 1e9
    max_scene_ratio: float = 1e3
    max_samples: int = 20_000_000
    max_sim_steps: int = 10_000_000
    max_run_samples: int = 1_000_000
    max_coverage_samples: int = 200_000
    connect_timeout: float = 30.0

    def with_(self, **changes: Any) -> Limits:
        """A copy with some bounds replaced."""
        return replace(self, **changes)


#: The bounds used when a caller gives none.
DEFAULT_LIMITS = Limits()
