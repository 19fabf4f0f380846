"""sim node: steps the world and serves the robot's hardware interface on the on-board bus (DESIGN §6).

In: `hw.motor` (set-points for the synchro drive). Out, as the robot's firmware would send them:
`hw.encoders` (cumulative ticks), `hw.laser` (two raw 180° frames per scan), `hw.sonar`, `hw.ir`,
`hw.bumpers`; the on-board interface (buttons, lamps, screen, speaker, pan-tilt head: sim.hmi).
Ground truth goes to `sim.truth` only, for tests, benchmarks and statistics.
Cameras (§5.2): each `hw.camera.request` is answered with one `hw.camera.frame` per camera, every
one rendered at the same instant (sim/cameras.py); the on-board camera looks where the pan-tilt head
(sim.hmi, commanded on `hw.pantilt.cmd`, reported on `hw.pantilt`) points.
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field, field_validator

from shared.bus import Bus
from shared.clock import Clock
from shared.config import Settings
from shared.messages import (
    CameraRequest,
    Contact,
    EncoderTicks,
    HazardEntry,
    MotorCommand,
    Pose,
    RawBumpers,
    RawLaserFrame,
    RawRangeFrame,
    Truth,
)
from shared.museum import load_museum, museum_path, static_segments
from shared.node import Node, on, periodic
from shared.robot import DEFAULT_ROBOT
from sim.cameras import Cameras
from sim.hmi import HmiHardware
from sim.sensors import Infrared, Laser, Sonar
from sim.visitors import BEHAVIOURS, VisitorParams
from sim.world import World


class SimSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_SIM_"
    side: Literal["onboard", "offboard"] = "onboard"
    visitors: int = Field(12, ge=0, le=300, description="number of visitors in the museum")
    mix: dict[str, float] = Field(default_factory=lambda: {"wander": 0.85, "follow": 0.1, "crowd": 0.05},
                                  description="behaviour -> fraction of the visitors")
    step_hz: float = Field(50.0, ge=20, le=500, description="physics steps per simulated second")
    truth_hz: float = Field(10.0, gt=0, le=100)
    start: list[float] | None = Field(None, description="robot start pose [x, y, theta]; default: home")
    camera_width: int = Field(320, ge=64, le=1280, description="camera images' width, pixels")
    camera_height: int = Field(240, ge=48, le=960, description="camera images' height, pixels")
    horn_heed: float = Field(0.0, ge=0, le=1, description="chance a visitor in the robot's way makes room when "
                             "its horn sounds (§5.3); 0: nobody reacts")

    @field_validator("mix")
    @classmethod
    def _mix(cls, v: dict[str, float]) -> dict[str, float]:
        return validate_mix(v)


SETTINGS = SimSettings
CAMERA_STREAM_LEN = 40          # frames kept on the bus (each some 10 kB)
MOTOR_TIMEOUT_S = 0.5           # the firmware stops the motors without a set-point for this long (as base: 0.5 s)


def validate_mix(mix: dict[str, float]) -> dict[str, float]:
    unknown = sorted(set(mix) - set(BEHAVIOURS))
    if unknown:
        raise ValueError(f"behaviours among {sorted(BEHAVIOURS)} (unknown: {unknown})")
    if any(not (math.isfinite(f) and f >= 0) for f in mix.values()) or sum(mix.values()) <= 0:
        raise ValueError("non-negative fractions with a positive sum")
    return dict(mix)


class SimNode(HmiHardware, Node):
    name = "sim"

    def __init__(self, bus: Bus, clock: Clock, settings: SimSettings | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = s = settings or SimSettings()
        self.robot = DEFAULT_ROBOT
        self.museum = load_museum(museum_path(s.museum))
        self.world = World(self.museum, self.robot, seed=s.seed, visitors=s.visitors, mix=s.mix,
                           dt=1.0 / s.step_hz, visitor_params=VisitorParams(horn_heed=s.horn_heed))
        if s.start is not None:
            self.world.kidnap(*s.start)
        self.segs, self.seg_cls = static_segments(self.museum)
        self.segs.setflags(write=False)          # fixed: the sensors check them once (sim.sensors._StaticCheck)
        self.seg_cls.setflags(write=False)
        self.laser = Laser(self.robot.laser)
        self.sonar = Sonar(self.robot.sonar, self.robot.radius)
        self.ir = Infrared(self.robot.infrared, self.robot.radius)
        root = np.random.SeedSequence([s.seed, 0x5E45])
        self.rng_laser, self.rng_sonar, self.rng_ir = (np.random.default_rng(c) for c in root.spawn(3))
        self.step_period = 1.0 / s.step_hz
        self.t0: float | None = None
        self._next = {"encoders": 0.0, "laser": 0.0, "sonar": 0.0, "ir": 0.0, "truth": 0.0, "bumpers": 0.0}
        self._periods = {"encoders": 1.0 / self.robot.encoders.rate_hz, "laser": 1.0 / self.robot.laser.rate_hz,
                         "sonar": 1.0 / self.robot.sonar.rate_hz, "ir": 1.0 / self.robot.infrared.rate_hz,
                         "truth": 1.0 / s.truth_hz, "bumpers": 0.2}
        self._contacts: list[dict] = []
        self._hazards: list[dict] = []
        self._bumpers = np.zeros(self.robot.bumpers.count, dtype=bool)
        self.last_truth: Truth | None = None
        self._motor_t: float | None = None      # when the last hw.motor set-point came (the firmware's watchdog)
        self.steps = 0
        self.hmi_init()        # buttons, lamps, screen, speaker, pan-tilt head (sim.hmi)
        self._cameras: Cameras | None = None      # built at the first request (numba, plaque textures)
        self.camera_counts = {"requests": 0, "frames": 0, "refused": 0}

    async def setup(self) -> None:
        self.t0 = self.clock.now()

    @on("hw.motor")
    def on_motor(self, msg: MotorCommand) -> None:
        self.world.set_motor(msg.v, msg.w)
        self._motor_t = self.clock.now()

    def _motor_watchdog(self, now: float) -> None:
        """The base firmware's own watchdog: set-points expire when the driver stops sending them (a killed
        base process must not leave the robot driving on, §2)."""
        if self._motor_t is not None and now - self._motor_t > MOTOR_TIMEOUT_S:
            self._motor_t = None
            self.world.set_motor(0.0, 0.0)

    @property
    def cameras(self) -> Cameras:
        if self._cameras is None:
            self._cameras = Cameras(self.world, self.settings.camera_width, self.settings.camera_height)
        return self._cameras

    @on("hw.camera.request")
    async def on_camera_request(self, msg: CameraRequest) -> None:
        """Render every camera asked for before publishing any, so all show one instant (a pair)."""
        self.camera_counts["requests"] += 1
        self.hmi.advance(self.clock.now())
        self.cameras.head = (self.hmi.head.pan, self.hmi.head.tilt)      # where the head points now
        frames = self.cameras.take(msg.cameras, self.clock.now(), msg.id, msg.quality)
        for f in frames:
            self.camera_counts["frames" if not f.error else "refused"] += 1
            await self.publish("hw.camera.frame", f, maxlen=CAMERA_STREAM_LEN)

    def world_time(self) -> float:
        return self.clock.now() - (self.t0 or 0.0)

    @periodic("step_period")
    async def tick(self) -> None:
        """Advance the world to the clock (at most a few steps when behind) and emit what is due."""
        target = self.world_time()
        n = 0
        while self.world.t < target - 0.5 * self.world.dt and n < 5:
            self.world.step()
            n += 1
            self.steps += 1
        self._contacts += self.world.pop_contacts()
        self._hazards += self.world.pop_hazards()
        now = self.clock.now()
        self._motor_watchdog(now)
        due = [k for k, t in self._next.items() if now >= t - 1e-9]
        for k in due:
            self._next[k] = max(self._next[k] + self._periods[k], now)
        if "encoders" in due:
            trans, rot = self.world.encoder_ticks()
            await self.publish("hw.encoders", EncoderTicks(t=now, trans_ticks=int(trans), rot_ticks=int(rot)))
        pressed = np.asarray(self.world.bumpers(), dtype=bool)
        if "bumpers" in due or pressed.tobytes() != self._bumpers.tobytes():
            self._bumpers = pressed.copy()
            await self.publish("hw.bumpers", RawBumpers(t=now, pressed=pressed))
        if {"laser", "sonar", "ir"} & set(due):
            pose = self.world.pose()
            circles, circ_cls = (a.copy() for a in self.world.geometry()[:2])
            circles.setflags(write=False)        # this instant's, read by every sensor: checked once (sim.sensors)
            circ_cls.setflags(write=False)
            if "laser" in due:
                front, rear = self.laser.scan(pose, self.segs, self.seg_cls, circles, circ_cls, self.rng_laser)
                step = math.pi / self.robot.laser.beams_per_device
                for dev, frame, start in (("front", front, -math.pi / 2), ("rear", rear, math.pi / 2)):
                    await self.publish("hw.laser", RawLaserFrame(t=now, device=dev, ranges_mm=frame,
                                                                 start_angle=start, step=step,
                                                                 max_range_mm=self.laser.max_mm))
            if "sonar" in due:
                r = self.sonar.scan(pose, self.segs, self.seg_cls, circles, circ_cls, self.rng_sonar)
                await self.publish("hw.sonar", RawRangeFrame(t=now, ranges=r))
            if "ir" in due:
                r = self.ir.scan(pose, self.segs, self.seg_cls, circles, circ_cls, self.rng_ir)
                await self.publish("hw.ir", RawRangeFrame(t=now, ranges=r))
        if "truth" in due:
            await self.publish("sim.truth", self.truth_message())
        await self.hmi_tick(now)

    def truth_message(self) -> Truth:
        tr = self.world.truth()
        t0 = self.t0 or 0.0
        contacts = [Contact(t=c["t"] + t0, what=c["what"], id=str(c["id"]), speed=c["speed"], x=c["x"], y=c["y"])
                    for c in self._contacts]
        hazards = [HazardEntry(t=h["t"] + t0, id=str(h["id"]), x=h["x"], y=h["y"]) for h in self._hazards]
        self._contacts, self._hazards = [], []
        msg = Truth(t=self.clock.now(), pose=Pose(x=tr["x"], y=tr["y"], theta=tr["theta"]), v=tr["v"], w=tr["w"],
                    visitors=np.asarray(tr["visitors"], dtype=np.float64).reshape(-1, 2),
                    behaviours=list(tr["behaviours"]),
                    stools=np.asarray(tr["stools"], dtype=np.float64).reshape(-1, 2),
                    contacts=contacts, hazards=hazards, distance=tr["odometer"])
        self.last_truth = msg
        return msg

    def truth_now(self) -> dict:
        """The world as it is this instant (for GET /truth), with every contact and hazard entry so far."""
        tr = self.world.truth()
        t0 = self.t0 or 0.0
        return {"t": self.clock.now(), "pose": {"x": tr["x"], "y": tr["y"], "theta": tr["theta"]},
                "v": tr["v"], "w": tr["w"], "distance": tr["odometer"],
                "visitors": np.asarray(tr["visitors"]).reshape(-1, 2).tolist(), "behaviours": list(tr["behaviours"]),
                "stools": np.asarray(tr["stools"]).reshape(-1, 2).tolist(),
                "contacts": [{**c, "t": c["t"] + t0} for c in self.world.all_contacts],
                "hazards": [{**h, "t": h["t"] + t0} for h in self.world.all_hazards], "hmi": self.hmi_truth()}

    def figures(self) -> dict:
        return {"world_t": self.world.t, "steps": self.steps, "visitors": len(self.world.truth()["behaviours"]),
                "contacts": len(self.world.all_contacts), "hazard_entries": len(self.world.all_hazards),
                "cameras": dict(self.camera_counts)}

    def report(self) -> dict:
        r = super().report()
        tr = self.world.truth()
        by_what: dict[str, int] = {}
        for c in self.world.all_contacts:
            by_what[c["what"]] = by_what.get(c["what"], 0) + 1
        r.update({"steps": self.steps, "distance_m": round(float(tr["odometer"]), 6),
                  "final_pose": [round(float(tr[k]), 6) for k in ("x", "y", "theta")],
                  "contacts": dict(sorted(by_what.items())), "hazard_entries": len(self.world.all_hazards)})
        return r


def make_node(bus: Bus, clock: Clock, settings: SimSettings | None = None) -> SimNode:
    return SimNode(bus, clock, settings)
