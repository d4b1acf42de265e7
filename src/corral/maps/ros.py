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
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import MapError
from .files import read_text
from .grid import OccupancyGrid

__all__ = ["MODES", "read_ros_map", "classify_pixels"]

MODES = ("trinary", "scale", "raw")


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


def _image_array(path: Path, yaml_src: str, key: str | None) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            if mode == "P":
                im = im.convert("RGBA" if "transparency" in im.info else "RGB")
            elif mode == "1":
                im = im.convert("L")
            elif mode in ("I;16", "I;16B", "I;16L", "I"):
                a = np.asarray(im, dtype=np.float64)
                return np.clip(np.round(a * (255.0 / 65535.0)), 0, 255).astype(np.uint8)
            elif mode not in ("L", "LA", "RGB", "RGBA"):
                im = im.convert("RGB")
            return np.asarray(im, dtype=np.uint8)
    except FileNotFoundError:
        raise MapError(f"image {str(path)!r} named by `image` not found", key=key,
                       source=yaml_src) from None
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise MapError(f"cannot read image {str(path)!r}: {exc}", key=key,
                       source=yaml_src) from None


def _number(meta: Mapping[str, Any], name: str, src: str, key: str | None, *,
            default: Any = ...) -> float:
    if name not in meta:
        if default is ...:
            raise MapError(f"YAML lacks `{name}`", key=key, source=src)
        return float(default)
    v = meta[name]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise MapError(f"`{name}` must be a finite number, got {v!r}", key=key, source=src)
    return float(v)


def read_ros_map(path: Path, *, key: str | None = None) -> OccupancyGrid:
    """Read a ``map_server`` YAML file and its image.

    Parameters
    ----------
    path : Path
        The YAML file.
    key : str, optional
        Scenario key named in errors.

    Returns
    -------
    OccupancyGrid
        Blocked = not free (occupied, unknown, or in between the thresholds); origin
        ``(x, y, yaw)`` from the YAML.

    Raises
    ------
    MapError
        Unreadable YAML, missing or invalid keys, missing or unreadable image, empty image.
    """
    src = str(path)
    text = read_text(path, "map file", key=key)
    try:
        meta = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise MapError(f"not valid YAML: {exc}", key=key, source=src) from None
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
    if neg not in (0, 1, True, False):
        raise MapError(f"`negate` must be 0 or 1, got {neg!r}", key=key, source=src)
    mode = meta.get("mode", "trinary")
    if mode not in MODES:
        raise MapError(f"`mode` must be one of {', '.join(MODES)}, got {mode!r}",
                       key=key, source=src)
    origin = meta.get("origin", [0.0, 0.0, 0.0])
    if (not isinstance(origin, list | tuple) or len(origin) not in (2, 3)
            or any(isinstance(v, bool) or not isinstance(v, int | float)
                   or not math.isfinite(float(v)) for v in origin)):
        raise MapError(f"`origin` must be [x, y, yaw] (finite numbers), got {origin!r}",
                       key=key, source=src)
    img_path = Path(image)
    if not img_path.is_absolute():
        img_path = path.parent / img_path
    pixels = _image_array(img_path, src, key)
    if pixels.ndim < 2 or pixels.shape[0] == 0 or pixels.shape[1] == 0:
        raise MapError(f"image {str(img_path)!r} is empty", key=key, source=src)
    blocked = classify_pixels(pixels, negate=bool(neg), occupied_thresh=occ_t,
                              free_thresh=free_t, mode=str(mode))
    return OccupancyGrid.from_top_down(blocked, res, [float(v) for v in origin], source=src)
