"""What the localizer loads from disk: perceptual model files and the cached dist(ξ) tables.

Model files are JSON (`services/localize/models/<sensor>.json`, written by `rhino fit-sensor-model`).
A dist table depends only on the map raster, the state grid's free cells, the directions, the range and
the sensor's geometry; it is kept under `<var_dir>/cache/` keyed by a hash of all of them and rebuilt
(by the numba ray tracer) when missing or unreadable.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services.localize.core import LocalizerConfig, MarkovLocalizer, SensorSetup
from services.localize.errors import ModelError
from services.localize.motion import MotionModel
from services.localize.people import solid_clearance_grid
from services.localize.sensor_model import BeamModel, beam_tables, model_from_dict, spread_level
from services.localize.state_space import (
    MapLayers,
    StateGrid,
    build_state_grid,
    distance_table,
    map_layers,
    spread_table,
    table_bins,
)
from shared.museum import Museum
from shared.robot import DEFAULT_ROBOT

log = logging.getLogger("rhino.localize")

MODELS_DIR = Path(__file__).resolve().parent / "models"
TABLE_VERSION = 2
N_DIRS = 360
FIELD_CAP = 0.5          # m: the laser's distance field is exact up to here (scan_match_cutoff is below)


def default_model_path(sensor: str) -> Path:
    return MODELS_DIR / f"{sensor}.json"


def load_model(path: str | Path, sensor: str | None = None) -> BeamModel:
    """Read a model file; ModelError naming the file and the field when it cannot be used."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise ModelError(f"{p}: expected a readable model file, got {e.strerror or e}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ModelError(f"{p}: expected JSON, got {e}") from None
    model = model_from_dict(data, where=str(p))
    if sensor is not None and model.sensor != sensor:
        raise ModelError(f"{p}: sensor: expected a {sensor} model, got {model.sensor!r}")
    return model


def save_model(model: BeamModel, path: str | Path) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(model.to_dict(), indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, p)


@dataclass(frozen=True)
class GridParams:
    """The state grid's shape: spatial and angular resolution, and how rays are traced."""

    resolution: float = 0.15
    angular_resolution_deg: float = 2.0
    raytrace_resolution: float = 0.025
    min_clearance: float = 0.13

    @property
    def n_theta(self) -> int:
        n = 360.0 / self.angular_resolution_deg
        if abs(n - round(n)) > 1e-6:
            raise ValueError(f"angular resolution: expected a divisor of 360 degrees, got "
                             f"{self.angular_resolution_deg}")
        return int(round(n))


def _table_key(states: StateGrid, solid: np.ndarray, layers: MapLayers, n_dirs: int, max_range: float,
               offset: float, cone: float) -> str:
    h = hashlib.sha1()
    g, f = states.grid, layers.fine.grid
    h.update(repr((TABLE_VERSION, g.origin_x, g.origin_y, g.resolution, g.nx, g.ny, f.origin_x, f.origin_y,
                   f.resolution, f.nx, f.ny, n_dirs, round(max_range, 6), round(offset, 6),
                   round(cone, 9))).encode())
    h.update(np.ascontiguousarray(solid).tobytes())
    h.update(np.ascontiguousarray(states.index).tobytes())
    return h.hexdigest()[:20]


def cached_distance_table(cache_dir: Path | None, states: StateGrid, layers: MapLayers, solid: np.ndarray,
                          n_dirs: int, max_range: float, offset: float = 0.0, cone: float = 0.0) -> np.ndarray:
    """dist(ξ) in cm for every free cell and direction, from the cache or freshly ray-traced."""
    path = None
    if cache_dir is not None:
        key = _table_key(states, solid, layers, n_dirs, max_range, offset, cone)
        path = Path(cache_dir) / f"localize-dist-{key}.npy"
        if path.is_file():
            try:
                table = np.load(path, allow_pickle=False)
                if table.shape == (states.n_free, n_dirs) and table.dtype == np.uint16:
                    return table
                log.warning("cached table %s has shape %s, rebuilding", path, table.shape)
            except (OSError, ValueError) as e:
                log.warning("cached table %s unreadable (%s), rebuilding", path, e)
    table = distance_table(states, solid, layers.fine.grid, n_dirs, max_range, offset, cone)
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
            with open(tmp, "wb") as fh:
                np.save(fh, table, allow_pickle=False)
            os.replace(tmp, path)
        except OSError as e:
            log.warning("could not cache the dist table at %s: %s", path, e)
    return table


def sensor_setup(name: str, model: BeamModel, beam_weight: float, states: StateGrid, layers: MapLayers,
                 cache_dir: Path | None, short_margin: float = 0.15, long_margin: float = 0.3,
                 margin_per_m: float = 0.05, distance_field: bool = False) -> SensorSetup:
    """The tables for one sensor: lasers see walls and exhibits only; sonars also glass (§3.1.2).
    `distance_field`: also the distance to those solids (a laser's, for the scan-matched sub-cell pose)."""
    if name == "laser":
        solid, offset, cone = layers.fine.visible, 0.0, 0.0
    elif name == "sonar":
        solid = layers.fine.visible | layers.fine_glass
        offset, cone = DEFAULT_ROBOT.radius, DEFAULT_ROBOT.sonar.cone
    else:
        raise ModelError(f"sensor: expected laser or sonar, got {name!r}")
    cm = cached_distance_table(cache_dir, states, layers, solid, N_DIRS, model.max_range, offset, cone)
    tables = beam_tables(model, beam_weight, short_margin, long_margin, margin_per_m)
    spread = spread_table(states, cm)
    codes = tables.code(table_bins(cm, model.bin_size, model.max_range), spread_level(spread))
    # the distance to the solids the sensor sees, for the sub-cell estimate (a laser's endpoints; a sonar's
    # wide cone does not end on a point)
    fld = solid_clearance_grid(solid, layers.fine.grid.resolution, FIELD_CAP) \
        if distance_field and name == "laser" else None
    return SensorSetup(name, model, tables, codes, N_DIRS, cm, spread, distance=fld,
                       distance_grid=layers.fine.grid if fld is not None else None)


@dataclass
class Assembly:
    """A localizer with what it was built from (the layers, for maps and tests)."""

    localizer: MarkovLocalizer
    layers: MapLayers
    params: GridParams


def build_localizer(museum: Museum, models: dict[str, BeamModel], params: GridParams, config: LocalizerConfig,
                    motion: MotionModel, rng: np.random.Generator, beam_weight: float,
                    cache_dir: Path | None) -> Assembly:
    """Rasterise the museum, build the state grid and each sensor's tables, and a uniform belief."""
    if not (math.isfinite(params.resolution) and 0.02 <= params.resolution <= 2.0):
        raise ValueError(f"resolution: expected 0.02..2 m, got {params.resolution}")
    layers = map_layers(museum, params.resolution, params.raytrace_resolution)
    states = build_state_grid(layers, params.n_theta, params.min_clearance, museum.home[:2])
    sensors = {name: sensor_setup(name, m, beam_weight, states, layers, cache_dir, config.short_margin,
                                  config.long_margin, config.margin_per_m, config.scan_match_iters > 0)
               for name, m in models.items()}
    return Assembly(MarkovLocalizer(states, sensors, motion, config, rng), layers, params)
