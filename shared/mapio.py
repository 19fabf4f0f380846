"""Occupancy maps on disk as a ROS map_server pair (PGM + YAML), the format the robotics world reads.

The YAML gives `image`, `resolution` (m/cell), `origin` [x, y, yaw] (the lower-left pixel's corner
in the world), `negate`, `occupied_thresh`, `free_thresh`. In the PGM, dark is occupied: a pixel p
means P(occupied) = (255 - p) / 255; unknown cells are written as 205 (map_server's convention).
Image row 0 is the top (largest y) of the map; our arrays are [iy, ix] with iy = 0 at the bottom.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shared.geometry import GridSpec

UNKNOWN_PIXEL = 205


class MapFileError(ValueError):
    """A map file that cannot be read; names the file and what was wrong."""


@dataclass(frozen=True)
class OccupancyMap:
    """P(occupied) per cell (float32, NaN = unknown) on a grid."""

    grid: GridSpec
    occupancy: np.ndarray
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196

    @property
    def occupied(self) -> np.ndarray:
        return np.nan_to_num(self.occupancy, nan=0.0) > self.occupied_thresh

    @property
    def free(self) -> np.ndarray:
        return np.nan_to_num(self.occupancy, nan=1.0) < self.free_thresh

    @property
    def unknown(self) -> np.ndarray:
        return np.isnan(self.occupancy)


def write_map(yaml_path: str | Path, m: OccupancyMap) -> tuple[Path, Path]:
    """Write `<name>.pgm` and `<name>.yaml`; returns both paths."""
    yaml_path = Path(yaml_path)
    if yaml_path.suffix not in (".yaml", ".yml"):
        yaml_path = yaml_path.with_suffix(".yaml")
    pgm_path = yaml_path.with_suffix(".pgm")
    occ = np.asarray(m.occupancy, dtype=np.float64)
    if occ.shape != m.grid.shape:
        raise ValueError(f"occupancy shape {occ.shape} does not match the grid {m.grid.shape}")
    px = np.where(np.isnan(occ), UNKNOWN_PIXEL, np.rint(255.0 * (1.0 - np.clip(occ, 0.0, 1.0))))
    img = px.astype(np.uint8)[::-1]                      # row 0 = top of the map
    h, w = img.shape
    pgm_path.parent.mkdir(parents=True, exist_ok=True)
    with open(pgm_path, "wb") as f:
        f.write(f"P5\n# rhino occupancy map, {m.grid.resolution} m/cell\n{w} {h}\n255\n".encode())
        f.write(img.tobytes())
    yaml_path.write_text(
        f"image: {pgm_path.name}\nresolution: {m.grid.resolution!r}\n"
        f"origin: [{m.grid.origin_x!r}, {m.grid.origin_y!r}, 0.0]\nnegate: 0\n"
        f"occupied_thresh: {m.occupied_thresh!r}\nfree_thresh: {m.free_thresh!r}\n")
    return pgm_path, yaml_path


def _parse_yaml(text: str, path: Path) -> dict:
    """map_server's YAML is flat `key: value`; read it without a YAML dependency."""
    out: dict = {}
    for n, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        key, sep, value = line.partition(":")
        if not sep:
            raise MapFileError(f"{path}:{n}: expected 'key: value', got {line!r}")
        value = value.strip()
        if value.startswith("["):
            try:
                out[key.strip()] = [float(v) for v in value.strip("[]").split(",")]
            except ValueError:
                raise MapFileError(f"{path}:{n}: {key.strip()}: expected a list of numbers, got {value!r}") from None
        else:
            out[key.strip()] = value.strip("'\"")
    return out


def read_pgm(path: str | Path) -> np.ndarray:
    """A binary (P5) or ASCII (P2) PGM as uint8 rows, row 0 at the top."""
    path = Path(path)
    data = path.read_bytes()
    tokens: list[bytes] = []
    i = 0
    while len(tokens) < 4:
        while i < len(data) and data[i:i + 1].isspace():
            i += 1
        if data[i:i + 1] == b"#":
            while i < len(data) and data[i:i + 1] != b"\n":
                i += 1
            continue
        j = i
        while j < len(data) and not data[j:j + 1].isspace():
            j += 1
        if j == i:
            raise MapFileError(f"{path}: truncated PGM header")
        tokens.append(data[i:j])
        i = j
    magic, w, h, maxval = tokens[0], int(tokens[1]), int(tokens[2]), int(tokens[3])
    if magic not in (b"P5", b"P2") or maxval <= 0 or maxval > 255:
        raise MapFileError(f"{path}: expected an 8-bit P5 or P2 PGM, got {magic!r} with maxval {maxval}")
    if magic == b"P5":
        body = np.frombuffer(data, dtype=np.uint8, count=w * h, offset=i + 1) if len(data) >= i + 1 + w * h else None
        if body is None:
            raise MapFileError(f"{path}: expected {w * h} pixels, file is too short")
        img = body.reshape(h, w)
    else:
        vals = np.array(data[i:].split(), dtype=np.int64)
        if vals.size < w * h:
            raise MapFileError(f"{path}: expected {w * h} pixels, got {vals.size}")
        img = vals[: w * h].reshape(h, w).astype(np.uint8)
    if maxval != 255:
        img = np.rint(img.astype(np.float64) * 255.0 / maxval).astype(np.uint8)
    return img


def read_map(yaml_path: str | Path) -> OccupancyMap:
    """Read a map_server pair; pixels between the thresholds and 205 read as unknown (NaN)."""
    yaml_path = Path(yaml_path)
    try:
        meta = _parse_yaml(yaml_path.read_text(), yaml_path)
    except FileNotFoundError:
        raise MapFileError(f"{yaml_path}: no such map file") from None
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise MapFileError(f"{yaml_path}: {key}: expected a value, got nothing")
    try:
        res = float(meta["resolution"])
        occ_t = float(meta.get("occupied_thresh", 0.65))
        free_t = float(meta.get("free_thresh", 0.196))
        negate = int(meta.get("negate", 0))
    except ValueError as e:
        raise MapFileError(f"{yaml_path}: expected numbers for resolution and thresholds: {e}") from None
    origin = meta["origin"]
    if not (res > 0 and math.isfinite(res)) or len(origin) < 2:
        raise MapFileError(f"{yaml_path}: expected resolution > 0 and origin [x, y, yaw], got {res}, {origin}")
    if len(origin) > 2 and abs(origin[2]) > 1e-9:
        raise MapFileError(f"{yaml_path}: origin yaw {origin[2]} is not supported (expected 0)")
    img_path = (yaml_path.parent / meta["image"]).resolve()
    img = read_pgm(img_path)
    p = img.astype(np.float64)
    occ = p / 255.0 if negate else (255.0 - p) / 255.0
    occ = occ[::-1].copy()                                  # row 0 = bottom (iy = 0)
    unknown = ((occ > free_t) & (occ < occ_t)) | (img[::-1] == UNKNOWN_PIXEL)
    occ[unknown] = np.nan
    h, w = img.shape
    return OccupancyMap(GridSpec(float(origin[0]), float(origin[1]), res, w, h), occ.astype(np.float32), occ_t,
                        free_t)
