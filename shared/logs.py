"""Robot logs: CARMEN log files read and written as one stream of records (scans and odometry).

A CARMEN log is text, one message per line, fields separated by whitespace; lines starting with '#'
are comments. Every message ends with `ipc_timestamp ipc_hostname logger_timestamp`; the record's
stamp is the ipc_timestamp (when the data was produced). Files ending in `.gz` are gzip-compressed.
Messages read and written here:

    PARAM name value [ipc_timestamp ipc_hostname logger_timestamp]
    ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp
    FLASER n r_1 ... r_n x y theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp
    RLASER (the rear laser; same fields as FLASER)
    TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta ipc_timestamp ipc_hostname logger_timestamp

and one extension of this project for the sonar ring (CARMEN's own sonar lines vary between versions):

    SONAR cone range_max n r_1 ... r_n a_1 ... a_n odom_x odom_y odom_theta ipc_timestamp ipc_hostname
          logger_timestamp

with the beam directions a_i in radians in the robot frame and cone the full opening angle. Read only
(real robots' logs, ../shared/data/real/SOURCES.md):

    ROBOTLASER1 laser_type start_angle fov angular_res max_range accuracy remission_mode n r_1..r_n
          n_rem rem_1..rem_m laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv fwd_safety
          side_safety turn_axis ipc_timestamp ipc_hostname logger_timestamp
    LASER_READING n r_1 ... r_n x y theta timestamp          (GMapping's .gfs files; pose = raw odometry)
    ODOM x y theta timestamp                                  (the same files' 4-field odometry)

ROBOTLASER1 carries its own geometry (radians): beam i at start_angle + i * angular_res, turned by the
laser's heading on the robot (laser_theta - robot_theta); the laser's position on the robot is kept in
`ScanRecord.laser`.

Beam geometry of FLASER/RLASER, taken from the PARAM lines read before the scan (degrees, metres):
`laser_front_laser_start_angle` (this project's extension: the first beam's angle; default -fov/2),
`laser_front_laser_fov` and `laser_front_laser_resolution` (CARMEN's; a fov up to 2π is taken to be in
radians, as some logs write it), `robot_front_laser_max` (max range; default 81.83 m, a SICK LMS's), and the
laser's mounting, `robot_frontlaser_offset`, `_side_offset` (m) and `_angular_offset` (rad), kept in
`ScanRecord.laser` (the angular offset also turns the beams). A PARAM whose name is close to one of these
but not one of them (a misspelling) is reported as a problem and ignored.
Without them the beams cover 180° from -90° by one of the two conventions found in the literature
(`beam_angles`): "spread", n beams evenly from -90° to +90° inclusive (step π/(n-1): the RICO bag
converter's, and the default), or "step", fixed steps from -90° (1° for n = 180/181, 0.5° for 360/361;
in general 180°/(n - n mod 2)). `laser_rear_laser_*` and `robot_rear_laser_max` do the same for RLASER,
whose angles are further turned by 180°. The x y theta fields of FLASER hold the robot's pose estimate
when the log was written; this project writes the odometry pose there. In SLAM-corrected logs both pose
fields hold the corrected pose.

Readers get `ScanRecord` (sensor "laser", "rear_laser" or "sonar": ranges, beam angles in the robot
frame, max range, stamp, odometry pose at the scan), `OdomRecord`, `TruthRecord` and `ParamRecord`.
A malformed line (wrong field count, unparsable numbers, NaN or negative ranges) is reported with the
file name and line number (logged, and kept in `LogReader.problems`) and skipped; unknown message
types are counted in `LogReader.unknown` and skipped. `read_records` also reads ROS 1 bags
(shared.bags), which yield the same records.
"""

from __future__ import annotations

import difflib
import gzip
import io
import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from shared.geometry import normalize_angle

log = logging.getLogger("rhino.logs")

DEFAULT_FOV_DEG = 180.0
DEFAULT_MAX_RANGE = 81.83
HOSTNAME = "rhino"
BEAM_CONVENTIONS = ("spread", "step")
# CARMEN parameters about lasers that this reader does not need (seen in real logs): not misspellings
CARMEN_LASER_PARAMS = frozenset({
    "laser_front_laser_baud", "laser_front_laser_dev", "laser_front_laser_flipped", "laser_front_laser_type",
    "laser_front_laser_use_remission", "laser_rear_laser_dev", "laser_rear_laser_baud", "laser_rear_laser_flipped",
    "laser_rear_laser_type", "laser_rear_laser_use_remission", "robot_use_laser", "robot_rearlaser_offset",
    "robot_frontlaser_offset"})
FOV_RADIANS_BELOW = 2.0 * math.pi + 1e-3   # a laser fov PARAM up to this is in radians (no laser sees < 6.3°)


@dataclass(frozen=True)
class ScanRecord:
    """One range scan: ranges (m), beam angles (rad, robot frame), the odometry pose when it was taken."""

    sensor: str                          # "laser" | "rear_laser" | "sonar"
    t: float
    ranges: np.ndarray
    angles: np.ndarray
    range_max: float
    odom: tuple[float, float, float]
    cone: float = 0.0
    line: int = 0
    laser: tuple[float, float, float] = (0.0, 0.0, 0.0)   # the laser's pose on the robot (ROBOTLASER1)


@dataclass(frozen=True)
class OdomRecord:
    t: float
    x: float
    y: float
    theta: float
    v: float = 0.0
    w: float = 0.0
    line: int = 0


@dataclass(frozen=True)
class TruthRecord:
    """A true pose (simulator logs only; CARMEN TRUEPOS)."""

    t: float
    pose: tuple[float, float, float]
    odom: tuple[float, float, float] = (0.0, 0.0, 0.0)
    line: int = 0


@dataclass(frozen=True)
class ParamRecord:
    name: str
    value: str
    line: int = 0


Record = ScanRecord | OdomRecord | TruthRecord | ParamRecord


@dataclass(frozen=True)
class LogProblem:
    file: str
    line: int
    message: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.message}"


def scan_problem(ranges: np.ndarray, start: float, step: float, range_max: float) -> str:
    """What makes a scan unusable ("" if nothing): no readings, NaN/infinite or negative ones, bad geometry."""
    if ranges.size == 0:
        return "no readings"
    if not np.isfinite(ranges).all():
        return f"{int((~np.isfinite(ranges)).sum())} readings are NaN or infinite"
    if (ranges < 0).any():
        return f"{int((ranges < 0).sum())} readings are negative"
    if not (math.isfinite(start) and math.isfinite(step) and range_max > 0):
        return "the scan's angles and range_max must be finite, range_max > 0"
    return ""


class LogFormatError(ValueError):
    """A line that is not a well-formed message (the reader reports it and skips the line)."""


def open_text(path: str | Path, mode: str = "r") -> IO[str]:
    """A text stream on a plain or gzip file (by the `.gz` suffix)."""
    p = Path(path)
    if p.suffix == ".gz":
        return io.TextIOWrapper(gzip.open(p, mode + "b"), encoding="utf-8", newline="\n")
    return open(p, mode, encoding="utf-8", newline="\n")


# --------------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------------

def _floats(tokens: list[str], what: str) -> np.ndarray:
    try:
        return np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise LogFormatError(f"{what}: expected numbers, got {bad!r}") from None


def _is_float(t: str) -> bool:
    try:
        float(t)
    except ValueError:
        return False
    return True


def _check_ranges(r: np.ndarray) -> None:
    if not np.isfinite(r).all():
        raise LogFormatError(f"ranges: {int((~np.isfinite(r)).sum())} readings are NaN or infinite")
    if (r < 0).any():
        raise LogFormatError(f"ranges: {int((r < 0).sum())} readings are negative")


def _finite(v: np.ndarray, what: str) -> None:
    if not np.isfinite(v).all():
        raise LogFormatError(f"{what}: expected finite numbers")


@dataclass
class _LaserGeometry:
    start_deg: float | None = None
    fov_deg: float | None = None
    res_deg: float | None = None
    max_range: float = DEFAULT_MAX_RANGE
    offset: float = 0.0                  # the laser's position on the robot: forward, left (m), and heading
    side_offset: float = 0.0
    angular_offset: float = 0.0

    @property
    def mount(self) -> tuple[float, float, float]:
        return (self.offset, self.side_offset, self.angular_offset)

    def angles(self, n: int, rear: bool, convention: str = "spread") -> np.ndarray:
        if self.res_deg is None and self.fov_deg is None and convention == "step":
            a = np.radians(-90.0 + np.arange(n) * (DEFAULT_FOV_DEG / max(1, n - n % 2)))
        elif self.res_deg is not None:
            fov = self.fov_deg if self.fov_deg is not None else self.res_deg * (n - 1)
            start = self.start_deg if self.start_deg is not None else -0.5 * fov
            a = np.radians(start + np.arange(n) * self.res_deg)
        else:
            fov = self.fov_deg if self.fov_deg is not None else DEFAULT_FOV_DEG
            start = self.start_deg if self.start_deg is not None else -0.5 * fov
            step = fov / (n - 1) if n > 1 else 0.0
            a = np.radians(start + np.arange(n) * step)
        return a + math.pi if rear else a


class LogReader:
    """Iterate over the records of a CARMEN log; malformed lines are reported and skipped."""

    def __init__(self, path: str | Path, beam_angles: str = "spread") -> None:
        if beam_angles not in BEAM_CONVENTIONS:
            raise ValueError(f"beam_angles: expected one of {', '.join(BEAM_CONVENTIONS)}, got {beam_angles!r}")
        self.path = Path(path)
        self.beam_angles = beam_angles
        self.problems: list[LogProblem] = []
        self.unknown: dict[str, int] = {}
        self.lines = 0
        self._laser = {"front": _LaserGeometry(), "rear": _LaserGeometry()}

    def __iter__(self) -> Iterator[Record]:
        with open_text(self.path) as fh:
            for no, raw in enumerate(fh, start=1):
                self.lines = no
                line = raw.strip()
                if not line or line.startswith("#"):
                    continue
                try:
                    rec = self._parse(line.split(), no)
                except LogFormatError as e:
                    problem = LogProblem(self.path.name, no, str(e))
                    self.problems.append(problem)
                    log.warning("%s (line skipped)", problem)
                    continue
                if rec is not None:
                    yield rec

    def _parse(self, tok: list[str], no: int) -> Record | None:
        kind = tok[0]
        if kind == "PARAM":
            return self._param(tok, no)
        if kind == "ODOM":
            return self._odom(tok, no)
        if kind in ("FLASER", "RLASER"):
            return self._laser_line(tok, no, rear=kind == "RLASER")
        if kind == "TRUEPOS":
            return self._truth(tok, no)
        if kind == "SONAR":
            return self._sonar(tok, no)
        if kind == "ROBOTLASER1":
            return self._robotlaser(tok, no)
        if kind == "LASER_READING":
            return self._gfs_laser(tok, no)
        self.unknown[kind] = self.unknown.get(kind, 0) + 1
        return None

    def _param(self, tok: list[str], no: int) -> ParamRecord:
        if len(tok) < 3:
            raise LogFormatError(f"PARAM: expected a name and a value, got {len(tok) - 1} fields")
        name, value = tok[1], tok[2]
        geometry = {"laser_front_laser_start_angle": ("front", "start_deg"),
                    "laser_front_laser_fov": ("front", "fov_deg"),
                    "laser_front_laser_resolution": ("front", "res_deg"),
                    "robot_front_laser_max": ("front", "max_range"),
                    "laser_rear_laser_start_angle": ("rear", "start_deg"),
                    "laser_rear_laser_fov": ("rear", "fov_deg"),
                    "laser_rear_laser_resolution": ("rear", "res_deg"),
                    "robot_rear_laser_max": ("rear", "max_range"),
                    "robot_frontlaser_offset": ("front", "offset"),
                    "robot_frontlaser_side_offset": ("front", "side_offset"),
                    "robot_frontlaser_angular_offset": ("front", "angular_offset"),
                    "robot_rearlaser_offset": ("rear", "offset"),
                    "robot_rearlaser_side_offset": ("rear", "side_offset"),
                    "robot_rearlaser_angular_offset": ("rear", "angular_offset")}
        if name not in geometry and name not in CARMEN_LASER_PARAMS:
            near = difflib.get_close_matches(name, list(geometry), n=1, cutoff=0.85)
            if near:
                problem = LogProblem(self.path.name, no, f"PARAM {name}: not a parameter this reader knows; "
                                     f"did you mean {near[0]}? (ignored)")
                self.problems.append(problem)
                log.warning("%s", problem)
        if name in geometry:
            which, attr = geometry[name]
            v = _floats([value], f"PARAM {name}")[0]
            if not math.isfinite(v) or (attr in ("max_range", "res_deg", "fov_deg") and v <= 0):
                raise LogFormatError(f"PARAM {name}: expected a positive finite number, got {value!r}")
            if attr == "fov_deg" and v <= FOV_RADIANS_BELOW:
                v = math.degrees(v)       # some CARMEN setups write the fov in radians (MIT CSAIL: 3.14159)
            setattr(self._laser[which], attr, float(v))
        return ParamRecord(name, value, no)

    @staticmethod
    def _stamp(tok: list[str], what: str) -> float:
        t = _floats([tok[-3]], f"{what} ipc_timestamp")[0]
        _floats([tok[-1]], f"{what} logger_timestamp")
        if not math.isfinite(t):
            raise LogFormatError(f"{what}: expected a finite ipc_timestamp")
        return float(t)

    def _odom(self, tok: list[str], no: int) -> OdomRecord:
        if len(tok) == 5:                    # GMapping's `ODOM x y theta timestamp`
            v = _floats(tok[1:5], "ODOM")
            _finite(v, "ODOM")
            return OdomRecord(float(v[3]), float(v[0]), float(v[1]), float(v[2]), line=no)
        if len(tok) != 10:
            raise LogFormatError(f"ODOM: expected 9 fields (x y theta tv rv accel and 3 stamps), got {len(tok) - 1}")
        v = _floats(tok[1:7], "ODOM")
        _finite(v, "ODOM")
        return OdomRecord(self._stamp(tok, "ODOM"), *(float(a) for a in v[:5]), line=no)

    def _laser_line(self, tok: list[str], no: int, rear: bool) -> ScanRecord:
        what = "RLASER" if rear else "FLASER"
        if len(tok) < 2:
            raise LogFormatError(f"{what}: expected the number of readings")
        n = _floats([tok[1]], f"{what} num_readings")[0]
        if not (n >= 1 and n == int(n)):
            raise LogFormatError(f"{what}: expected a positive number of readings, got {tok[1]!r}")
        n = int(n)
        if len(tok) != 2 + n + 6 + 3:
            raise LogFormatError(f"{what}: expected {n} readings, 6 pose fields and 3 stamps "
                                 f"({n + 10} fields), got {len(tok) - 1} fields")
        r = _floats(tok[2:2 + n], f"{what} ranges")
        _check_ranges(r)
        poses = _floats(tok[2 + n:8 + n], f"{what} poses")
        _finite(poses, f"{what} poses")
        geo = self._laser["rear" if rear else "front"]
        return ScanRecord("rear_laser" if rear else "laser", self._stamp(tok, what), r.astype(np.float32),
                          geo.angles(n, rear, self.beam_angles) + geo.angular_offset, geo.max_range,
                          tuple(float(v) for v in poses[3:6]), line=no, laser=geo.mount)

    def _count(self, tok: list[str], at: int, what: str) -> int:
        if len(tok) <= at:
            raise LogFormatError(f"{what}: expected the number of readings as field {at}, the line ends before")
        n = _floats([tok[at]], f"{what} num_readings")[0]
        if not (n >= 0 and n == int(n)):
            raise LogFormatError(f"{what}: expected a number of readings >= 0, got {tok[at]!r}")
        return int(n)

    def _robotlaser(self, tok: list[str], no: int) -> ScanRecord:
        what = "ROBOTLASER1"
        if len(tok) < 9:
            raise LogFormatError(f"{what}: expected 7 geometry fields and the number of readings, "
                                 f"got {len(tok) - 1} fields")
        geo = _floats(tok[2:7], f"{what} geometry")
        _finite(geo, f"{what} geometry")
        start, _fov, res, rmax, _acc = (float(v) for v in geo)
        if not rmax > 0:
            raise LogFormatError(f"{what}: max_range: expected a positive number, got {tok[5]!r}")
        n = self._count(tok, 8, what)
        if n < 1:
            raise LogFormatError(f"{what}: expected at least one reading")
        m = self._count(tok, 9 + n, what + " remissions")
        rest = 10 + n + m
        if len(tok) != rest + 14:
            raise LogFormatError(f"{what}: expected {n} readings, {m} remissions, 11 pose and velocity fields and "
                                 f"3 stamps ({rest + 13} fields), got {len(tok) - 1} fields")
        r = _floats(tok[9:9 + n], f"{what} ranges")
        _check_ranges(r)
        poses = _floats(tok[rest:rest + 11], f"{what} poses")
        _finite(poses, f"{what} poses")
        laser, robot = poses[0:3], poses[3:6]
        c, s = math.cos(robot[2]), math.sin(robot[2])
        dx, dy = laser[0] - robot[0], laser[1] - robot[1]
        offset = (c * dx + s * dy, -s * dx + c * dy, float(normalize_angle(laser[2] - robot[2])))
        angles = start + np.arange(n) * res + offset[2]
        return ScanRecord("laser", self._stamp(tok, what), r.astype(np.float32), angles, rmax,
                          tuple(float(v) for v in robot), line=no, laser=offset)

    def _gfs_laser(self, tok: list[str], no: int) -> ScanRecord:
        what = "LASER_READING"
        n = self._count(tok, 1, what)
        if n < 1 or len(tok) != 2 + n + 4:
            raise LogFormatError(f"{what}: expected {n} readings, a pose and a stamp ({n + 5} fields), "
                                 f"got {len(tok) - 1} fields")
        r = _floats(tok[2:2 + n], f"{what} ranges")
        _check_ranges(r)
        v = _floats(tok[2 + n:], f"{what} pose and stamp")
        _finite(v, f"{what} pose and stamp")
        geo = self._laser["front"]
        return ScanRecord("laser", float(v[3]), r.astype(np.float32), geo.angles(n, False, self.beam_angles),
                          geo.max_range, (float(v[0]), float(v[1]), float(v[2])), line=no)

    def _truth(self, tok: list[str], no: int) -> TruthRecord:
        if len(tok) != 10:
            raise LogFormatError(f"TRUEPOS: expected 9 fields, got {len(tok) - 1}")
        v = _floats(tok[1:7], "TRUEPOS")
        _finite(v, "TRUEPOS")
        return TruthRecord(self._stamp(tok, "TRUEPOS"), tuple(float(a) for a in v[:3]),
                           tuple(float(a) for a in v[3:6]), line=no)

    def _sonar(self, tok: list[str], no: int) -> ScanRecord:
        if len(tok) < 4:
            raise LogFormatError("SONAR: expected cone, range_max and the number of readings")
        head = _floats(tok[1:4], "SONAR header")
        cone, rmax, n = head
        if not (math.isfinite(cone) and cone >= 0 and math.isfinite(rmax) and rmax > 0 and n >= 1 and n == int(n)):
            raise LogFormatError(f"SONAR: expected cone >= 0, range_max > 0 and a count >= 1, got {tok[1:4]}")
        n = int(n)
        if len(tok) != 4 + 2 * n + 3 + 3:
            raise LogFormatError(f"SONAR: expected {n} readings, {n} angles, 3 pose fields and 3 stamps, "
                                 f"got {len(tok) - 4} fields after the header")
        r = _floats(tok[4:4 + n], "SONAR ranges")
        _check_ranges(r)
        a = _floats(tok[4 + n:4 + 2 * n], "SONAR angles")
        pose = _floats(tok[4 + 2 * n:7 + 2 * n], "SONAR pose")
        _finite(a, "SONAR angles")
        _finite(pose, "SONAR pose")
        return ScanRecord("sonar", self._stamp(tok, "SONAR"), r.astype(np.float32), a, float(rmax),
                          tuple(float(v) for v in pose), cone=float(cone), line=no)


def read_log(path: str | Path, beam_angles: str = "spread") -> tuple[list[Record], list[LogProblem]]:
    """Every record of a log and the problems found in it."""
    reader = LogReader(path, beam_angles)
    records = list(reader)
    return records, reader.problems


def _rosbag2_dir(p: Path) -> Path | None:
    """The rosbag2 folder a path names: the folder itself, or the folder of one of its .db3/.mcap files."""
    if p.is_dir() and (p / "metadata.yaml").is_file():
        return p
    if p.is_file() and p.suffix in (".db3", ".mcap") and (p.parent / "metadata.yaml").is_file():
        return p.parent
    return None


def read_records(path: str | Path, **kw) -> tuple[list[Record], list[LogProblem]]:
    """Every record of a robot log by its kind: a ROS 1 bag (.bag) or a ROS 2 bag (its folder with
    metadata.yaml, or one of its .db3/.mcap files; sqlite3 and MCAP storage) through `shared.bags`, a bare MCAP
    file (Foxglove schemas as `rhino record` writes them, or ROS 2 messages) through `shared.mcaplog`, or a
    CARMEN log (.log, .clf, .gfs, any of them .gz). Keywords go to the reader (`beam_angles` for CARMEN; topics,
    `no_return_at` for bags and MCAP); OSError or ValueError (LogFormatError, BagError) when the file cannot be
    read at all."""
    p = Path(path)
    bag2 = _rosbag2_dir(p)
    if bag2 is not None or p.suffix in (".bag", ".mcap"):
        kw.pop("beam_angles", None)        # CARMEN's convention; bags and MCAP carry their beam angles
    if bag2 is not None or p.suffix == ".bag":
        from shared.bags import read_bag

        if bag2 is None and not p.is_file():
            raise FileNotFoundError(f"{p}: no such log file")
        return read_bag(bag2 or p, **kw)
    if p.is_dir():
        raise FileNotFoundError(f"{p}: a folder, but not a ROS 2 bag (no metadata.yaml in it)")
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such log file")
    if p.suffix == ".db3":
        raise LogFormatError(f"{p}: a ROS 2 sqlite3 bag needs its metadata.yaml beside it")
    if p.suffix == ".mcap":
        from shared.mcaplog import read_mcap

        return read_mcap(p, **kw)
    try:
        return read_log(p, **kw)
    except (UnicodeDecodeError, EOFError, gzip.BadGzipFile) as e:
        raise LogFormatError(f"{p}: not a readable text log ({type(e).__name__}: {e})") from None


# --------------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------------

def _num(v: float, digits: int = 6) -> str:
    s = f"{v:.{digits}f}".rstrip("0").rstrip(".")
    return s if s not in ("-0", "") else "0"


@dataclass
class LogWriter:
    """Write records as CARMEN lines (gzip when the name ends in .gz); use as a context manager."""

    path: str | Path
    hostname: str = HOSTNAME
    _fh: IO[str] | None = field(default=None, init=False, repr=False)
    lines: int = field(default=0, init=False)

    def __enter__(self) -> LogWriter:
        Path(self.path).parent.mkdir(parents=True, exist_ok=True)
        self._fh = open_text(self.path, "w")
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def _line(self, text: str) -> None:
        if self._fh is None:
            raise RuntimeError("LogWriter is not open (use it as a context manager)")
        self._fh.write(text + "\n")
        self.lines += 1

    def _stamps(self, t: float) -> str:
        return f"{t:.6f} {self.hostname} {t:.6f}"

    def header(self, comment: str) -> None:
        self._line("# CARMEN log written by RHINO (shared.logs)")
        self._line("# message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp")
        for part in comment.splitlines():
            self._line(f"# {part}")

    def param(self, name: str, value: object, t: float = 0.0) -> None:
        self._line(f"PARAM {name} {value} {self._stamps(t)}")

    def laser_params(self, angles: np.ndarray, max_range: float, rear: bool = False) -> None:
        """PARAM lines that fix the beam geometry of the following FLASER (or RLASER) lines."""
        a = np.degrees(np.asarray(angles, dtype=np.float64) - (math.pi if rear else 0.0))
        res = float(np.mean(np.diff(a))) if len(a) > 1 else 1.0
        which = "rear" if rear else "front"
        self.param(f"laser_{which}_laser_start_angle", _num(float(a[0]), 9))
        self.param(f"laser_{which}_laser_resolution", _num(res, 9))
        self.param(f"laser_{which}_laser_fov", _num(res * len(a), 9))
        self.param(f"robot_{which}_laser_max", _num(max_range))

    def write(self, rec: Record) -> None:
        if isinstance(rec, ScanRecord):
            self.scan(rec)
        elif isinstance(rec, OdomRecord):
            self._line(f"ODOM {_num(rec.x)} {_num(rec.y)} {_num(rec.theta)} {_num(rec.v)} {_num(rec.w)} 0 "
                       f"{self._stamps(rec.t)}")
        elif isinstance(rec, TruthRecord):
            p, o = rec.pose, rec.odom
            self._line(f"TRUEPOS {_num(p[0])} {_num(p[1])} {_num(p[2])} {_num(o[0])} {_num(o[1])} {_num(o[2])} "
                       f"{self._stamps(rec.t)}")
        elif isinstance(rec, ParamRecord):
            self.param(rec.name, rec.value)
        else:
            raise TypeError(f"cannot write a {type(rec).__name__}")

    def scan(self, rec: ScanRecord) -> None:
        r = np.asarray(rec.ranges, dtype=np.float64)
        if r.ndim != 1 or not np.isfinite(r).all() or (r < 0).any():
            raise ValueError(f"scan at t={rec.t}: ranges must be finite and >= 0")
        rs = " ".join(_num(v, 3) for v in r)
        o = " ".join(_num(v) for v in rec.odom)
        if rec.sensor in ("laser", "rear_laser"):
            kind = "FLASER" if rec.sensor == "laser" else "RLASER"
            self._line(f"{kind} {len(r)} {rs} {o} {o} {self._stamps(rec.t)}")
        elif rec.sensor == "sonar":
            a = " ".join(_num(v, 6) for v in np.asarray(rec.angles, dtype=np.float64))
            self._line(f"SONAR {_num(rec.cone, 6)} {_num(rec.range_max)} {len(r)} {rs} {a} {o} {self._stamps(rec.t)}")
        else:
            raise ValueError(f"unknown sensor {rec.sensor!r}")
