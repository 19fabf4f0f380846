"""Every message schema of the system, in one module (DESIGN §4).

Topics are Redis streams named `<area>.<what>`; `TOPICS` maps each topic to its schema so that the
bus can validate what it carries. Numeric arrays travel as raw little-endian bytes with dtype and
shape (shared.codec), never as JSON lists; over HTTP (JSON) they become lists. Every message
carries `t` (the clock time its data was produced, s), `seq` (per topic and source) and `source`.
Units: metres, radians, seconds, m/s, rad/s.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, GetCoreSchemaHandler, GetJsonSchemaHandler
from pydantic_core import core_schema


class _NDArray:
    """Pydantic annotation for a numpy array of a fixed dtype (and optionally ndim)."""

    def __init__(self, dtype: Any, ndim: int | None = None) -> None:
        self.dtype = np.dtype(dtype)
        self.ndim = ndim

    def _validate(self, value: Any) -> np.ndarray:
        if isinstance(value, np.ndarray) and value.dtype == self.dtype:
            arr = value
        else:
            try:
                src = np.asarray(value)
            except (ValueError, TypeError) as e:
                raise ValueError(f"expected an array of {self.dtype}: {e}") from e
            if src.dtype.kind not in "biuf" and src.size:
                raise ValueError(f"expected a numeric array of {self.dtype}, got {src.dtype}")
            if src.dtype.kind == "f" and self.dtype.kind in "iub":
                raise ValueError(f"expected integers ({self.dtype}), got floats")
            arr = src.astype(self.dtype)
        if self.ndim is not None and arr.ndim != self.ndim:
            raise ValueError(f"expected a {self.ndim}-d array, got shape {arr.shape}")
        return arr

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler):
        return core_schema.no_info_plain_validator_function(
            self._validate,
            # JSON only: in python mode (the bus codec's model_dump) the array passes through untouched,
            # without a Python call per array field
            serialization=core_schema.plain_serializer_function_ser_schema(lambda a: a.tolist(), when_used="json"),
        )

    def __get_pydantic_json_schema__(self, schema: Any, handler: GetJsonSchemaHandler) -> dict:
        kind = "integer" if self.dtype.kind in "iu" else ("boolean" if self.dtype.kind == "b" else "number")
        out: dict = {"type": "array", "items": {"type": kind}}
        if self.ndim and self.ndim > 1:
            out = {"type": "array", "items": out}
        return out


F32 = Annotated[np.ndarray, _NDArray(np.float32, 1)]
F64 = Annotated[np.ndarray, _NDArray(np.float64, 1)]
F32_2D = Annotated[np.ndarray, _NDArray(np.float32, 2)]
F64_2D = Annotated[np.ndarray, _NDArray(np.float64, 2)]
U8 = Annotated[np.ndarray, _NDArray(np.uint8, 1)]
U16 = Annotated[np.ndarray, _NDArray(np.uint16, 1)]
I64 = Annotated[np.ndarray, _NDArray(np.int64, 1)]
BOOL = Annotated[np.ndarray, _NDArray(np.bool_, 1)]


class Message(BaseModel):
    """Fields every message carries."""

    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True)

    t: float = Field(description="clock time the data was produced, s")
    seq: int = Field(0, ge=0, description="sequence number per topic and source")
    source: str = Field("", description="node that produced the message")


class Pose(BaseModel):
    model_config = ConfigDict(extra="forbid")
    x: float
    y: float
    theta: float


# --- the simulator's hardware interface (the firmware's raw topics on the on-board bus) -------------

class MotorCommand(Message):
    """hw.motor: set-points for the synchro drive's translation and rotation motors."""
    v: float
    w: float


class EncoderTicks(Message):
    """hw.encoders: cumulative encoder counts of the translation and rotation motors."""
    trans_ticks: int
    rot_ticks: int


class RawLaserFrame(Message):
    """hw.laser: one 180° device's frame, ranges in millimetres (beam j at start + (j + 0.5) * step)."""
    device: Literal["front", "rear"]
    ranges_mm: U16
    start_angle: float
    step: float
    max_range_mm: int


class RawRangeFrame(Message):
    """hw.sonar / hw.ir: one reading per transducer, metres."""
    ranges: F32


class RawBumpers(Message):
    """hw.bumpers: which bumper segments are pressed."""
    pressed: BOOL


# --- drivers ---------------------------------------------------------------------------------------

class Odometry(Message):
    """odom: the base's dead-reckoned pose in its odometry frame and its measured velocities."""
    x: float
    y: float
    theta: float
    v: float
    w: float


class LaserScan(Message):
    """laser.scan: the merged 360° scan, robot frame, with the odometry pose at the time of the scan."""
    ranges: F32
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    odom: Pose


class RangeScan(Message):
    """sonar / ir: a ring of range readings with their directions in the robot frame."""
    ranges: F32
    angles: F32
    range_min: float
    range_max: float
    cone: float = 0.0
    odom: Pose | None = None


class Tactile(Message):
    """tactile: pressed bumper segments and their directions in the robot frame."""
    pressed: BOOL
    angles: F32


class VelocityCommand(Message):
    """base.cmd: translational and rotational velocity wanted now."""
    v: float = Field(ge=-5.0, le=5.0)
    w: float = Field(ge=-10.0, le=10.0)


class BaseState(Message):
    """base.state: what the base is doing and why."""
    v: float
    w: float
    cmd_v: float
    cmd_w: float
    stopped_by: Literal["", "watchdog", "bumper", "limit"] = ""
    cmd_age: float = 0.0
    bumpers: BOOL


# --- the simulator's ground truth (tests, benchmarks and statistics only) ------------------------

class Contact(BaseModel):
    model_config = ConfigDict(extra="forbid")
    t: float
    what: str              # wall | exhibit | glass | plate | person | stool
    id: str
    speed: float           # relative normal speed at impact, m/s
    x: float
    y: float


class HazardEntry(BaseModel):
    model_config = ConfigDict(extra="forbid")
    t: float
    id: str
    x: float
    y: float


class Truth(Message):
    """sim.truth: where everything really is. No robot module may read it."""
    pose: Pose
    v: float
    w: float
    visitors: F64_2D       # (N, 2) positions
    behaviours: list[str]
    stools: F64_2D         # (S, 2)
    contacts: list[Contact] = []
    hazards: list[HazardEntry] = []
    distance: float = 0.0  # odometer of the real robot, m


# --- localization (§3.1) ---------------------------------------------------------------------------

class Belief(Message):
    """localize.belief: a summary of P(ξ) after every update."""
    pose: Pose                     # most likely pose
    mean: Pose
    cov: F64_2D                    # 3x3, (x, y, theta)
    entropy: float
    updated_cells: int
    hypotheses: F64_2D             # (K, 4): x, y, theta, weight
    scan_seq: int = -1
    reinitialized: bool = False
    filter: str = ""
    status: str = "ok"             # tracking | global | relocalizing | reinitialized | reset
    residual: float = 0.0          # probability mass outside the K hypotheses
    active_cells: int = 0          # states above the selective-update threshold (§3.1.5)
    sensor: str = ""               # laser | sonar: what the update incorporated


class BeamLabels(Message):
    """localize.beams: per-beam classification of one scan (0 used, 1 filtered, 2 unexpected obstacle,
    3 not considered: a beam subset for speed). `angles` are robot-frame; `pose` is the most likely pose."""
    scan_seq: int
    pose: Pose
    ranges: F32
    angles: F32
    labels: U8
    used: BOOL = Field(default_factory=lambda: np.zeros(0, dtype=np.bool_))          # incorporated
    entropy_gain: F32 = Field(default_factory=lambda: np.zeros(0, dtype=np.float32))  # ΔH, nats; NaN: not computed
    p_short: F32 = Field(default_factory=lambda: np.zeros(0, dtype=np.float32))       # shorter than the map allows
    sensor: str = "laser"


# --- mapping (§3.2) ------------------------------------------------------------------------------

class MapUpdate(Message):
    """map.update: the changed region of the integrated map, cells [iy0:iy1, ix0:ix1]."""
    ix0: int
    iy0: int
    ix1: int
    iy1: int
    cells: F32_2D
    resolution: float
    origin_x: float
    origin_y: float
    nx: int
    ny: int
    full: bool = False
    version: int = 0               # counts the integrated map's published changes
    changed_cells: int = 0         # cells in the region whose value changed by more than the threshold


class BoundaryUpdate(Message):
    """map.boundary: the operational boundary the operator drew (§4.1.2), or the museum file's again."""
    polygon: F64_2D                # (N, 2) world m, counter-clockwise
    museum_default: bool = False   # True: the museum file's boundary (the drawn one was cleared)


class VirtualObstacleSpec(BaseModel):
    """One operator-drawn virtual obstacle, as map.obstacles carries it."""
    id: str = Field(min_length=1, max_length=64)
    label: str = Field("", max_length=200)
    polygon: list[tuple[float, float]]


class VirtualObstacles(Message):
    """map.obstacles: every virtual obstacle the operator drew (§4.1.2), after each change; a restarted map
    service takes them up from the newest one."""
    obstacles: list[VirtualObstacleSpec] = []
    next_id: int = Field(1, ge=1)


# --- planning (§4.2) ------------------------------------------------------------------------------

class PlanPath(Message):
    """plan.path: the current path to the nearest goal."""
    state: Literal["ok", "unreachable", "no_goal", "no_map", "no_pose", "stale_map", "arrived", "planning",
                   "invalid_goal"]
    points: F64_2D                 # (N, 2) world coordinates, from the robot to the goal
    goal: Pose | None = None
    cost: float = float("inf")
    converged: bool = False
    direction: float | None = None  # world angle of the first step, rad
    goals: list[Pose] = []         # every goal of the request; `goal` is the one the path leads to
    label: str = ""                # the request's label (PlanGoal.label or POST /goal), echoed
    start: Pose | None = None      # the pose the path was planned from (localize.belief)
    reason: str = ""               # why the state is not "ok", in words
    map_source: Literal["cad", "map"] = "cad"   # CAD map until the first map.update, then the integrated map
    map_t: float | None = None     # t of the last map.update applied
    sweeps: int = 0                # value iteration sweeps since the goals were set
    detour: bool = False           # the last path ahead of the robot now crosses impassable cells: a global detour
    goal_blocked: bool = False     # the goal's cell is occupied on the map (people?): the path ends beside it


class PlanGoal(Message):
    """plan.goal: where the planner should lead (one or more poses; the nearest wins); no goals = stop."""
    goals: list[Pose] = []
    tolerance: float = Field(0.3, gt=0, le=10, description="arrived when this close to a goal, m")
    label: str = ""


class PlanValue(Message):
    """plan.value: the value function V (Fig. 20: cost to the nearest goal, m; NaN where no path), on the
    planner's grid, at most every few seconds while a goal is set: for pictures and recordings only."""
    values: F32_2D                 # (ny, nx), rows = y
    resolution: float
    origin_x: float
    origin_y: float
    label: str = ""


# --- collision avoidance (§4.1) ------------------------------------------------------------------

class ColliState(Message):
    """colli.state: the chosen velocity, the dynamic window and the evaluated velocity space."""
    v: float
    w: float
    mode: str
    window: F64                    # v_min, v_max, w_min, w_max
    v_grid: F64
    w_grid: F64
    score: F32_2D                  # (len(v_grid), len(w_grid)); NaN where a hard constraint rules it out
    reason: str = ""
    target: Pose | None = None     # the target point in the robot frame (theta: its bearing)
    window_v: F64 = Field(default_factory=lambda: np.zeros(0))     # the grid evaluated inside the window
    window_w: F64 = Field(default_factory=lambda: np.zeros(0))
    window_score: F32_2D = Field(default_factory=lambda: np.zeros((0, 0), np.float32))
    obstacles: F32_2D = Field(default_factory=lambda: np.zeros((0, 2), np.float32))  # (N, 2) robot frame
    # laser sonar ir tactile virtual boundary predicted (colli.core's kinds)
    obstacle_kind: U8 = Field(default_factory=lambda: np.zeros(0, np.uint8))
    virtual_angles: F32 = Field(default_factory=lambda: np.zeros(0, np.float32))   # robot frame, rad
    virtual_ranges: F32 = Field(default_factory=lambda: np.zeros(0, np.float32))   # o* to unseen solids (eq. 24)
    virtual_boundary: F32 = Field(default_factory=lambda: np.zeros(0, np.float32))  # o* to the boundary
    virtual_sensors: bool = True   # False: the purely sensor-based DWA
    v_limit: float = 0.0           # the speed limit this cycle (mode, people, goal)
    clearance: float = 0.0         # free arc length of the chosen velocity, m
    people_dist: float | None = None  # from the rim to the nearest person ahead, m


class ColliModeRequest(Message):
    """colli.mode: the speed mode wanted (guide 0.8 m/s for on-board tours, web 0.3-0.5 m/s), from tasks."""
    mode: Literal["guide", "web", "stop", "manual"]
    v_max: float | None = Field(None, gt=0, le=1.5)


class TurnRequest(Message):
    """colli.turn: once arrived, turn on the spot to face `theta` (world, rad) within `tolerance` (GOLEX)."""
    theta: float
    tolerance: float = Field(0.17, gt=0, le=3.2)
    id: str = ""


# --- task control (§4.3) ---------------------------------------------------------------------------

class RequestItem(BaseModel):
    """One thing a visitor asked to see: an exhibit, optionally from one of its viewpoints (§5.2)."""
    model_config = ConfigDict(extra="forbid")
    exhibit: str = Field(min_length=1, max_length=40)
    viewpoint: int | None = Field(None, ge=0, le=63, description="index into the exhibit's viewpoints")


class TourRequest(Message):
    """tasks.request (work topic, consumer group): add a visitor's request, cancel one, start a tour, or the
    operator's pause and resume.

    `kind` "add": `items` are queued for `user`; "cancel": the request `request_id` is withdrawn;
    "tour": the museum-file tour `tour` is started for visitors on board (§5.1); "pause": the queue is kept
    and new requests are refused with `reason` (a battery change, §6); "resume": the kept queue is served."""
    kind: Literal["add", "cancel", "tour", "pause", "resume"] = "add"
    request_id: str = Field(min_length=1, max_length=64)
    user: str = Field("", max_length=40)
    items: list[RequestItem] = Field(default_factory=list, max_length=49)
    tour: str = Field("", max_length=40)
    origin: Literal["web", "onboard", "operator", "demo"] = "web"
    idempotency_key: str = Field("", max_length=128)
    reason: str = Field("", max_length=80)          # "pause": why (shown to the visitors refused)


class ScheduledItem(BaseModel):
    """One visit of the current schedule: where, for whom, and when it is expected."""
    model_config = ConfigDict(extra="forbid")
    exhibit: str
    viewpoint: int | None = None
    users: list[str] = []
    request_ids: list[str] = []
    eta: float | None = None        # clock time the robot is expected there, s
    cost: float = 0.0               # travel cost from the previous item, m


class TasksState(Message):
    """tasks.state: what the task control is doing, the ticker text and the schedule (§4.3, §5.2)."""
    mode: Literal["idle", "driving", "explaining", "waiting", "returning", "paused"] = "idle"
    text: str = ""                  # the explanation ticker: "approaching exhibit 5: Wankel engine"
    current: ScheduledItem | None = None
    schedule: list[ScheduledItem] = []
    schedule_cost: float = 0.0      # total travel of the schedule, m
    schedule_bound: float = 0.0     # lower bound of the optimal cost (= cost when exact)
    pending_items: int = 0
    pending_requests: int = 0
    tour: str = ""                  # tour1 / tour2 / "" (web requests)
    speed_mode: str = ""            # guide | web
    event: Literal["", "arrived", "left", "skipped", "done"] = ""   # set once, on the change it names
    reason: str = ""                # why paused / skipped, in words
    out_of_service: str = ""        # the operator's pause (a battery change, §6): why new requests are refused


class DistanceQuery(Message):
    """plan.distances.request: the travel cost between every pair of poses on the current map (§4.3)."""
    query_id: str = Field(min_length=1, max_length=64)
    poses: F64_2D                   # (N, 3) x, y, theta


class DistanceReply(Message):
    """plan.distances.reply: matrix[i, j] is the cost from pose i to pose j (inf: unreachable)."""
    query_id: str
    matrix: F64_2D
    error: str = ""                 # non-empty: the query failed, matrix is empty
    blocked: list[bool] = []        # per pose: occupied on the map (not the static map), costs via the cells beside it


# --- on-board interaction (§5.1; buttons, sound, showpic, pantilt) ----------------------------------

BUTTON_COLOURS = ("red", "yellow", "green", "blue")
ButtonColour = Literal["red", "yellow", "green", "blue"]


class ButtonPress(Message):
    """hw.buttons (the hardware) and interaction.buttons (work topic): a visitor pressed a button."""
    colour: ButtonColour


class ButtonLamps(Message):
    """hw.lamps: which of the four buttons are lit."""
    lit: list[ButtonColour] = []


class SayRequest(Message):
    """interaction.say: speak a text (the explanations); `id` lets the asker see when it is done."""
    text: str = Field(max_length=20000)
    id: str = ""
    lang: str = "en"


class SoundRequest(Message):
    """interaction.sound: play a sound by name (horn, music) or stop what plays (`name` "stop")."""
    name: str = Field(min_length=1, max_length=40)
    priority: int | None = None     # None: the sound's own (horn over speech over music)
    id: str = ""


class ScreenRequest(Message):
    """interaction.screen and hw.screen: what the on-board screen shows, and which buttons are lit."""
    text: str = Field("", max_length=4000)
    title: str = Field("", max_length=200)
    image: str = Field("", max_length=200)   # an exhibit id or image name; "" none
    lit: list[ButtonColour] = []


class PanTiltRequest(Message):
    """interaction.pantilt: track a world point or hold a direction relative to the robot (rad)."""
    mode: Literal["track", "hold", "travel"] = "hold"   # travel: along plan.path's desired direction (§5.3)
    x: float | None = None
    y: float | None = None
    pan: float | None = None
    tilt: float = 0.0
    for_s: float | None = Field(None, gt=0, le=600)   # a passing directive: the previous one returns after it


class PanTiltState(Message):
    """hw.pantilt: the camera head's current and commanded angles (robot frame, rad)."""
    pan: float
    tilt: float
    target_pan: float
    target_tilt: float


class SpeakerState(Message):
    """hw.speaker: what the speaker plays now ("" nothing), and until when."""
    playing: str = ""
    kind: Literal["", "horn", "speech", "music", "sound"] = ""
    text: str = ""
    started: float = 0.0
    until: float = 0.0
    id: str = ""


class PanTiltCommand(Message):
    """hw.pantilt.cmd: the angles the camera head should move to (robot frame, rad; the head clips them)."""
    pan: float = Field(allow_inf_nan=False)
    tilt: float = Field(0.0, allow_inf_nan=False)


class SpeakerCommand(Message):
    """hw.speaker.cmd: play a clip (speech of `text`, or the sound `name`) for `seconds`, or stop."""
    action: Literal["play", "stop"] = "play"
    kind: Literal["horn", "speech", "music", "sound"] = "sound"
    name: str = ""
    text: str = Field("", max_length=20000)
    seconds: float = Field(0.0, ge=0, le=3600, allow_inf_nan=False)
    priority: int = Field(1, ge=0, le=9)
    loops: bool = False
    id: str = ""


class InteractionState(Message):
    """interaction.state: screen, lit buttons, sound and camera head, on every change and every second."""
    screen: ScreenRequest | None = None
    speaker: SpeakerState | None = None
    pantilt: PanTiltState | None = None
    last_button: str = ""


# --- people detection (§3.1.7, §5.3) ---------------------------------------------------------------

class DetectedPeople(Message):
    """detection.people: people tracked from the unexpected readings; `tracks` (N, 6) world frame:
    x, y, vx, vy, still_s (how long it has stood still), confidence; `ids` one per row."""
    tracks: F64_2D
    ids: I64
    scan_seq: int = -1
    pose: Pose | None = None
    blocking: bool = False          # an unexpected obstacle in the way while progress fails


# --- the web (§5.2: the forum) ---------------------------------------------------------------------

class ForumPost(Message):
    """web.forum: a post or a reply (`parent` the post it answers) in the web visitors' forum, shown as text."""
    post_id: str = Field(min_length=1, max_length=32)
    parent: str = Field("", max_length=32)
    author: str = Field("", max_length=40)
    title: str = Field("", max_length=120)
    text: str = Field(min_length=1, max_length=2000)


# --- cameras (§5.2: meteor, scenecam, meteorServer, picServer) -------------------------------------

CAMERA_NAME = r"^(onboard|scene|scene:[A-Za-z0-9_.-]{1,60})$"
CameraName = Annotated[str, Field(pattern=CAMERA_NAME)]


class CameraRequest(Message):
    """hw.camera.request: take one picture with each listed camera, all at the same simulated instant.

    `cameras`: "onboard" (the pan-tilt head's camera), "scene:<id>" (a museum-file scene camera) or
    "scene" (the scene camera that sees the robot best). ["onboard", "scene"] asks for a pair."""
    id: str = Field(min_length=1, max_length=64)
    cameras: list[CameraName] = Field(min_length=1, max_length=4)
    quality: int = Field(80, ge=20, le=95, description="JPEG quality")


class CameraFrame(Message):
    """hw.camera.frame: one camera's picture as JPEG; the frames of one request share `id` and `t`."""
    id: str
    camera: str                     # as requested: onboard | scene | scene:<id>
    camera_id: str = ""             # which camera took it: "onboard" or the scene camera's id
    jpeg: U8                        # the JPEG file's bytes; empty when `error` is set
    width: int = 0
    height: int = 0
    pose: Pose | None = None        # the camera's position and viewing direction (world frame)
    z: float = 0.0                  # its height, m
    tilt: float = 0.0               # up from the horizontal, rad
    fov: float = 0.0                # horizontal field of view, rad
    error: str = ""                 # non-empty: no picture (an unknown camera)


class PicPair(Message):
    """pic.pair: pic_server holds a new pair of on-board and scene images taken at instant `t`."""
    id: str
    onboard_bytes: int
    scene_bytes: int
    onboard_etag: str
    scene_etag: str
    scene_camera: str               # the scene camera's id
    width: int
    height: int
    onboard_url: str                # pic_server's routes for the two JPEGs
    scene_url: str


class PicImages(Message):
    """pic.images: the JPEGs of pair `id` (as on pic.pair), for web_position to serve without HTTP calls."""
    id: str
    onboard_jpeg: U8
    scene_jpeg: U8
    onboard_etag: str
    scene_etag: str


class PicViewer(Message):
    """pic.viewer: a web viewer wants images every `period` s (5.2's frame.cgi); `period` 0: it left."""
    viewer: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")
    period: float = Field(ge=0, le=120)


# --- the radio link (§2: router) and the operator's commands for it and the obstacle-server -------------

class LinkTopic(BaseModel):
    """One topic's figures in one direction of the radio link (over the last few seconds)."""
    model_config = ConfigDict(extra="forbid")
    direction: Literal["to_offboard", "to_onboard"]
    topic: str
    kind: str                       # state, scan, diagnostic, reliable, work (services/router/core.py)
    priority: int                   # 0 first
    bytes_per_s: float
    msgs_per_s: float
    queue: int                      # messages waiting to cross
    drops: int                      # superseded + decimated + lost + overflow, since the router started
    delivered: int
    age_s: float | None = None      # age of the newest delivered message when it arrived, s


class LinkState(Message):
    """router.link (off board, about once a second): the link's state and its figures per topic and direction."""
    up: bool
    down_until: float | None = None            # during an outage: when it ends (None: until stopped)
    bandwidth_bps: float
    latency_s: float
    jitter_s: float
    loss: float
    utilisation: float
    outages: int
    queue_to_offboard: int
    queue_to_onboard: int
    sides: dict[str, bool] = Field(default_factory=dict)   # each bus reachable
    topics: list[LinkTopic] = Field(default_factory=list)
    last_command: str = ""          # id of the newest router.cmd obeyed
    last_error: str = ""            # why the newest router.cmd was refused ("" none)


class LinkCommand(Message):
    """router.cmd (off board, read by the router itself): change the link or start/stop an outage (operator)."""
    id: str = Field(min_length=1, max_length=40)
    bandwidth_bps: float | None = Field(None, ge=1e3, le=1e10)
    latency_s: float | None = Field(None, ge=0, le=60)
    jitter_s: float | None = Field(None, ge=0, le=60)
    loss: float | None = Field(None, ge=0, le=0.99)
    outage: bool | None = None      # True: down now; False: back now
    outage_s: float | None = Field(None, gt=0, le=86_400)   # with outage=True: how long (else until stopped)


class ObstacleCommand(Message):
    """map.obstacles.cmd: the operator's change to the obstacle-server (§4.1.2); answered on map.obstacles.reply."""
    id: str = Field(min_length=1, max_length=40)
    action: Literal["list", "add_obstacle", "remove_obstacle", "set_boundary", "reset_boundary"]
    polygon: list[tuple[float, float]] = Field(default_factory=list, max_length=500)   # world m
    label: str = Field("", max_length=200)
    obstacle_id: str = Field("", max_length=40)


class VirtualObstacleInfo(BaseModel):
    """A virtual obstacle as the obstacle-server holds it."""
    model_config = ConfigDict(extra="forbid")
    id: str
    label: str
    polygon: list[tuple[float, float]]
    region: list[int]               # cells [ix0, iy0, ix1, iy1]
    cells: int


class ObstacleState(Message):
    """map.obstacles.reply: the virtual obstacles and the boundary after command `command_id`, and its outcome."""
    command_id: str
    ok: bool
    error: str = ""                 # invalid_input, not_found, conflict ("" when ok)
    reason: str = ""                # e.g. self_intersecting, robot_outside
    detail: str = ""
    obstacles: list[VirtualObstacleInfo] = Field(default_factory=list)
    boundary: list[tuple[float, float]] = Field(default_factory=list)
    museum_default: bool = True
    added: str = ""                 # id of the obstacle this command added


TOPICS: dict[str, type[Message]] = {
    "hw.motor": MotorCommand,
    "hw.encoders": EncoderTicks,
    "hw.laser": RawLaserFrame,
    "hw.sonar": RawRangeFrame,
    "hw.ir": RawRangeFrame,
    "hw.bumpers": RawBumpers,
    "odom": Odometry,
    "laser.scan": LaserScan,
    "sonar": RangeScan,
    "ir": RangeScan,
    "tactile": Tactile,
    "base.cmd": VelocityCommand,
    "base.state": BaseState,
    "sim.truth": Truth,
    "localize.belief": Belief,
    "localize.beams": BeamLabels,
    "map.update": MapUpdate,
    "map.boundary": BoundaryUpdate,
    "map.obstacles": VirtualObstacles,
    "plan.path": PlanPath,
    "plan.goal": PlanGoal,
    "plan.value": PlanValue,
    "colli.state": ColliState,
    "colli.mode": ColliModeRequest,
    "colli.turn": TurnRequest,
    "tasks.request": TourRequest,
    "tasks.state": TasksState,
    "plan.distances.request": DistanceQuery,
    "plan.distances.reply": DistanceReply,
    "hw.buttons": ButtonPress,
    "hw.lamps": ButtonLamps,
    "hw.screen": ScreenRequest,
    "hw.pantilt": PanTiltState,
    "hw.speaker": SpeakerState,
    "hw.pantilt.cmd": PanTiltCommand,
    "hw.speaker.cmd": SpeakerCommand,
    "interaction.buttons": ButtonPress,
    "interaction.say": SayRequest,
    "interaction.sound": SoundRequest,
    "interaction.screen": ScreenRequest,
    "interaction.pantilt": PanTiltRequest,
    "interaction.state": InteractionState,
    "detection.people": DetectedPeople,
    "web.forum": ForumPost,
    "hw.camera.request": CameraRequest,
    "hw.camera.frame": CameraFrame,
    "pic.pair": PicPair,
    "pic.images": PicImages,
    "pic.viewer": PicViewer,
    "router.link": LinkState,
    "router.cmd": LinkCommand,
    "map.obstacles.cmd": ObstacleCommand,
    "map.obstacles.reply": ObstacleState,
}


def schema_for(topic: str) -> type[Message] | None:
    """The schema of a topic, or None for topics without one (they carry plain dicts)."""
    return TOPICS.get(topic)
