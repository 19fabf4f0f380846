"""Museum files (sim/museums/*.toml): one loader for both the robot's side and the simulator (DESIGN §6).

The robot's modules take from a museum what the staff would hand the robot: the CAD map, exhibits,
tours and operational boundary (§4.1.2, Fig. 18). The simulator also takes what only the world knows
(stools' start positions). Every error names the file, the field and what was expected.

The file format is described field by field in sim/museums/README.md. A museum in a real building may
give its floor plan as an occupancy map instead of (or besides) walls: `floor_plan = "map.yaml"` (a ROS
map_server pair, e.g. from `rhino map-log`, path relative to the museum file). Its occupied cells are then
solids the laser sees, its unknown cells solids no sensor sees (the robot must not go where nobody has
looked), and exhibits, tours, the operational boundary and the home are drawn on it as usual.

The package, each file readable on its own:
  schema.py    the dataclasses a museum is made of (and its JSON view for GET /world)
  reader.py    field-by-field reading of TOML values, errors as `file: field: expected X, got Y`
  loader.py    TOML -> Museum: parsing every table, then the load-time checks
  walls.py     walls as drawn (shapes, openings, boxes) derived to plain polylines
  validate.py  the checks across fields a museum must pass to load at all
  solids.py    the static solids derived from it (walls thickened, footprints, cases, plates)
  cadmap.py    the CAD map: those solids rasterised onto the robot's grid
  checks.py    everything that cannot work, as a list of Problems (`rhino check-museum`)
"""

from shared.museum.cadmap import (
    CadMap,
    _fill_even_odd,
    _supercover,
    cad_map,
    outside_boundary,
)
from shared.museum.checks import check_file, check_museum
from shared.museum.loader import load_default_museum, load_museum, museum_path, parse_museum
from shared.museum.schema import (
    DEFAULT_MUSEUM,
    EXHIBIT,
    GLASS,
    MAX_VIEWPOINTS,
    MUSEUMS_DIR,
    PLATE,
    POSE_CLEARANCE,
    REPO_ROOT,
    WALL,
    CameraMount,
    Exhibit,
    Museum,
    MuseumError,
    Problem,
    Region,
    Stool,
    museum_to_json,
)
from shared.museum.solids import solid_clearance, static_segments

# Re-exported: the loader's users import the polygon helpers from here.
from shared.polygons import (
    distance_to_segments,
    even_odd,
    orient,
    points_in_polygon,
    polygon_edges,
    polyline_segments,
    segment_distance,
    self_intersection,
    signed_area,
)

__all__ = [
    "DEFAULT_MUSEUM", "EXHIBIT", "GLASS", "MAX_VIEWPOINTS", "MUSEUMS_DIR", "PLATE", "POSE_CLEARANCE", "REPO_ROOT",
    "WALL", "CadMap", "CameraMount", "Exhibit", "Museum", "MuseumError", "Problem", "Region", "Stool",
    "_fill_even_odd", "_supercover", "cad_map", "check_file", "check_museum", "distance_to_segments", "even_odd",
    "load_default_museum", "load_museum", "museum_path", "museum_to_json", "orient", "parse_museum",
    "outside_boundary", "points_in_polygon", "polygon_edges", "polyline_segments", "segment_distance",
    "self_intersection", "signed_area", "solid_clearance", "static_segments",
]
