"""ROS ``map_server`` occupancy maps (a YAML file next to a PGM/PNG image).

YAML keys: ``image`` (path, relative to the YAML file's folder), ``resolution`` (m per pixel),
``origin`` ``[x, y, yaw]`` (pose of the lower-left pixel's corner, m and rad), ``occupied_thresh``,
``free_thresh``, ``negate`` (0/1) and optional ``mode`` (``trinary`` default, ``scale``, ``raw``).

Classification follows ``map_server``'s image loader (ROS 1 ``map_server`` and ROS 2
``nav2_map_server`` agree on it). For each pixel the mean ``x`` of its channels is taken,
``x ← 255 − x`` when ``negate``, then

- ``trinary`` (default): the mean includes the alpha channel (``(R + G + B + A) / 4``, a grey
  and alpha pixel counting as ``(3 L + A) / 4``), as both loaders do "to preserve existing
  behaviour"; ``p = (255 − x) / 255``; occupied when ``p > occupied_thresh``, free when
  ``p < free_thresh`` (strictly), otherwise unknown;
- ``scale``: the mean of the colour channels only (alpha excluded), the same ``p`` and
  thresholds, in between a partial cost; a pixel that is not fully opaque is unknown
  (``nav2``; ROS 1 lets a transparent pixel below ``free_thresh`` be free: corral takes the
  stricter reading);
- ``raw``: the colour mean ``x`` itself is the occupancy in percent (0 free ... 100 occupied,
  larger values such as 255 unknown); free when ``x < 100 · free_thresh``.

corral keeps only *free* cells free: occupied, unknown and partially occupied cells are
obstacles. Image row 0 is the top of the map; the yaw rotates the map about the origin.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import MapError
from ..limits import DEFAULT_LIMITS, Limits
from .files import check_file_size, read_text, short_repr
from .grid import OccupancyGrid

__all__ = ["MODES", "read_ros_map", "classify_pixels", "load_map_yaml"]

MODES = ("trinary", "scale", "raw")

#: Image rows classified at a time (bounds the float work arrays to ~8 bytes x channels x
#: this many pixels, whatever the image size).
_STRIP_PIXELS = 1 << 20


class _RefusedYAML(Exception):
    """Raised inside the loader; turned into a MapError by :func:`load_map_yaml`."""


class _MapYAMLLoader(yaml.SafeLoader):
    """PyYAML's SafeLoader without aliases and with a depth bound.

    An alias (``*name``) is refused when the composer meets it, before any value is built:
    aliases are what make a 1 kB file into a "billion laughs" structure, and a ROS map file
    never needs one. Nesting deeper than ``max_depth`` is refused likewise (PyYAML composes
    recursively, so a deep document would otherwise end in a RecursionError).
    """

    max_depth = DEFAULT_LIMITS.max_nesting

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:  # noqa: D102
        if self.check_event(yaml.AliasEvent):
            ev = self.peek_event()
            raise _RefusedYAML(f"line {ev.start_mark.line + 1}: YAML aliases (*{ev.anchor}) "
                               "are not accepted in a map file")
        self._depth += 1
        if self._depth > self.max_depth:
            ev = self.peek_event()
            raise _RefusedYAML(f"line {ev.start_mark.line + 1}: nested deeper than "
                               f"Limits.max_nesting = {self.max_depth}")
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def load_map_yaml(text: str, *, src: str, key: str | None,
                  limits: Limits = DEFAULT_LIMITS) -> Any:
    """Parse a map YAML document safely (no aliases, depth at most ``limits.max_nesting``).

    Raises
    ------
    MapError
        Invalid YAML, an alias, too deep, or a value PyYAML cannot build (an integer of more
        digits than Python converts).
    """
    loader = _MapYAMLLoader(text)
    loader.max_depth = limits.max_nesting
    try:
        return loader.get_single_data()
    except _RefusedYAML as exc:
        raise MapError(str(exc), key=key, source=src) from None
    except yaml.YAMLError as exc:
        raise MapError(f"not valid YAML: {str(exc)[:300]}", key=key, source=src) from None
    except (ValueError, OverflowError, RecursionError) as exc:
        raise MapError(f"not a usable YAML value: {str(exc)[:200]}", key=key,
                       source=src) from None
    finally:
        loader.dispose()


def classify_pixels(pixels: np.ndarray, *, negate: bool, occupied_thresh: float,
                    free_thresh: float, mode: str = "trinary") -> np.ndarray:
    """Free/blocked classification of image pixels, as ``map_server`` does it.

    Parameters
    ----------
    pixels : (rows, cols) or (rows, cols, channels) uint8 ndarray
        Channels: L, LA, RGB or RGBA (alpha last when there are 2 or 4).
    negate : bool
    occupied_thresh, free_thresh : float
        Probabilities in [0, 1].
    mode : {"trinary", "scale", "raw"}

    Returns
    -------
    (rows, cols) bool ndarray
        ``True`` where the cell is blocked (not free), rows in image order (top first).
    """
    P = np.asarray(pixels, float)
    alpha = None
    if P.ndim == 3:
        nch = P.shape[2]
        has_alpha = nch in (2, 4)
        colour = P[:, :, : nch - 1] if has_alpha else P
        if has_alpha:
            alpha = P[:, :, nch - 1]
        if has_alpha and mode == "trinary":
            # the loaders average alpha in with the colour channels; a grey+alpha pixel is
            # seen as RGBA with R = G = B
            rgb_sum = colour.sum(axis=2) * (3.0 / colour.shape[2])
            x = (rgb_sum + alpha) / 4.0
        else:
            x = colour.mean(axis=2)
    else:
        x = P
    if negate:
        x = 255.0 - x
    if mode == "raw":
        return ~(x < 100.0 * free_thresh)
    occ = (255.0 - x) / 255.0
    del occupied_thresh  # occupied and unknown cells are both obstacles for corral
    blocked = ~(occ < free_thresh)
    if mode == "scale" and alpha is not None:
        blocked |= alpha < 255.0
    return blocked


def _strip_array(im: Any) -> np.ndarray:
    """One strip of an opened image as a uint8 array (L, LA, RGB or RGBA), as map_server
    sees it (palettes expanded, 16-bit grey scaled to 8 bits)."""
    mode = im.mode
    if mode == "P":
        return np.asarray(im.convert("RGBA" if "transparency" in im.info else "RGB"),
                          dtype=np.uint8)
    if mode == "1":
        return np.asarray(im.convert("L"), dtype=np.uint8)
    if mode in ("I;16", "I;16B", "I;16L", "I"):
        a = np.asarray(im, dtype=np.float64)
        return np.clip(np.round(a * (255.0 / 65535.0)), 0, 255).astype(np.uint8)
    if mode not in ("L", "LA", "RGB", "RGBA"):
        return np.asarray(im.convert("RGB"), dtype=np.uint8)
    return np.asarray(im, dtype=np.uint8)


def _image_blocked(path: Path, yaml_src: str, key: str | None, limits: Limits,
                   classify: Any) -> np.ndarray:
    """The blocked mask (rows top first) of the image at ``path``.

    The pixel count is checked from the header (Pillow opens lazily) before any pixel is
    decoded; the pixels are then converted and classified in strips, so the memory is the
    decoded image (at most 4 bytes a pixel) plus one byte a pixel for the mask.
    """
    from PIL import Image, UnidentifiedImageError

    what = f"image {str(path)!r} named by `image`"
    check_file_size(path, what, key=key, limit=limits.max_input_bytes, source=yaml_src)
    try:
        with warnings.catch_warnings():
            # our own bound (max_map_pixels) is checked below; Pillow's warning is redundant
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            im_ctx = Image.open(path)
        with im_ctx as im:
            W, H = im.size
            if W * H > limits.max_map_pixels:
                raise MapError(f"{what} is {W} x {H} = {W * H:,} pixels (from its header), "
                               f"more than Limits.max_map_pixels = {limits.max_map_pixels:,}",
                               key=key, source=yaml_src)
            if W == 0 or H == 0:
                raise MapError(f"{what} is empty ({W} x {H} pixels)", key=key,
                               source=yaml_src)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", Image.DecompressionBombWarning)
                im.load()
            blocked = np.empty((H, W), bool)
            step = max(1, _STRIP_PIXELS // W)
            for r0 in range(0, H, step):
                r1 = min(H, r0 + step)
                strip = im if (r0 == 0 and r1 == H) else im.crop((0, r0, W, r1))
                blocked[r0:r1] = classify(_strip_array(strip))
            return blocked
    except FileNotFoundError:
        raise MapError(f"{what} not found", key=key, source=yaml_src) from None
    except Image.DecompressionBombError as exc:
        # Pillow checks the header size at open, against its own Image.MAX_IMAGE_PIXELS
        pil_limit = 2 * (Image.MAX_IMAGE_PIXELS or 0)
        if limits.max_map_pixels <= pil_limit:
            raise MapError(f"{what} has more than Limits.max_map_pixels = "
                           f"{limits.max_map_pixels:,} pixels (Pillow: {exc})", key=key,
                           source=yaml_src) from None
        raise MapError(f"cannot read {what}: {exc} (Pillow's Image.MAX_IMAGE_PIXELS)",
                       key=key, source=yaml_src) from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise MapError(f"cannot read {what}: {str(exc)[:300]}", key=key,
                       source=yaml_src) from None
    except MemoryError:
        raise MapError(f"out of memory decoding {what}", key=key, source=yaml_src) from None


def _is_finite_number(v: Any) -> bool:
    """A real number (not a bool) whose float is finite (a huge int overflows: not finite)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def _number(meta: Mapping[str, Any], name: str, src: str, key: str | None, *,
            default: Any = ...) -> float:
    if name not in meta:
        if default is ...:
            raise MapError(f"YAML lacks `{name}`", key=key, source=src)
        return float(default)
    v = meta[name]
    if not _is_finite_number(v):
        raise MapError(f"`{name}` must be a finite number, got {short_repr(v)}", key=key,
                       source=src)
    return float(v)


def read_ros_map(path: Path, *, key: str | None = None,
                 limits: Limits = DEFAULT_LIMITS) -> OccupancyGrid:
    """Read a ``map_server`` YAML file and its image.

    Parameters
    ----------
    path : Path
        The YAML file.
    key : str, optional
        Scenario key named in errors.
    limits : Limits
        ``max_yaml_bytes`` and ``max_nesting`` bound the YAML file, ``max_input_bytes`` the
        image file and ``max_map_pixels`` the image's width × height (checked from its header
        before any pixel is decoded).

    Returns
    -------
    OccupancyGrid
        Blocked = not free (occupied, unknown, or in between the thresholds); origin
        ``(x, y, yaw)`` from the YAML.

    Raises
    ------
    MapError
        Unreadable, too large or unsafe YAML (aliases, too deep), missing or invalid keys,
        missing, unreadable, too large or empty image.
    """
    src = str(path)
    text = read_text(path, "map file", key=key, limits=limits, max_bytes=limits.max_yaml_bytes,
                     limit_name="max_yaml_bytes")
    meta = load_map_yaml(text, src=src, key=key, limits=limits)
    if not isinstance(meta, Mapping):
        raise MapError("expected a YAML mapping with `image`, `resolution`, `origin`, "
                       "`occupied_thresh`, `free_thresh`, `negate`", key=key, source=src)
    image = meta.get("image")
    if not isinstance(image, str) or not image:
        raise MapError("YAML lacks `image` (the PGM/PNG file name)", key=key, source=src)
    res = _number(meta, "resolution", src, key)
    if not res > 0:
        raise MapError(f"`resolution` must be > 0, got {res!r}", key=key, source=src)
    occ_t = _number(meta, "occupied_thresh", src, key, default=0.65)
    free_t = _number(meta, "free_thresh", src, key, default=0.196)
    if not (0.0 <= free_t <= occ_t <= 1.0):
        raise MapError(f"thresholds must satisfy 0 <= free_thresh <= occupied_thresh <= 1, got "
                       f"free_thresh={free_t!r}, occupied_thresh={occ_t!r}", key=key, source=src)
    neg = meta.get("negate", 0)
    if not (isinstance(neg, bool) or (isinstance(neg, int) and neg in (0, 1))):
        raise MapError(f"`negate` must be 0 or 1, got {short_repr(neg)}", key=key, source=src)
    mode = meta.get("mode", "trinary")
    if not isinstance(mode, str) or mode not in MODES:
        raise MapError(f"`mode` must be one of {', '.join(MODES)}, got {short_repr(mode)}",
                       key=key, source=src)
    origin = meta.get("origin", [0.0, 0.0, 0.0])
    if (not isinstance(origin, list | tuple) or len(origin) not in (2, 3)
            or not all(_is_finite_number(v) for v in origin)):
        raise MapError(f"`origin` must be [x, y, yaw] (finite numbers), got "
                       f"{short_repr(origin)}", key=key, source=src)
    img_path = Path(image)
    if not img_path.is_absolute():
        img_path = path.parent / img_path

    def classify(pixels: np.ndarray) -> np.ndarray:
        return classify_pixels(pixels, negate=bool(neg), occupied_thresh=occ_t,
                               free_thresh=free_t, mode=mode)

    blocked = _image_blocked(img_path, src, key, limits, classify)
    return OccupancyGrid.from_top_down(blocked, res, [float(v) for v in origin], source=src)
