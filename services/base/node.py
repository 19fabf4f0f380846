"""base node: base.cmd in, hw.motor out; encoder ticks to odom; raw sonar/infrared/bumpers to scans."""

from __future__ import annotations

from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from services.base.core import Limits, Odometer, bumper_allows, clamp_command, watchdog_expired
from shared.bus import Bus
from shared.clock import Clock
from shared.config import Settings
from shared.messages import (
    BaseState,
    EncoderTicks,
    MotorCommand,
    Odometry,
    Pose,
    RangeScan,
    RawBumpers,
    RawRangeFrame,
    Tactile,
    VelocityCommand,
)
from shared.node import Node, on, periodic
from shared.robot import DEFAULT_ROBOT


class BaseSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_BASE_"
    side: Literal["onboard", "offboard"] = "onboard"
    watchdog_s: float = Field(0.5, gt=0, le=5, description="stop when no command arrived for this long")
    v_max: float = Field(DEFAULT_ROBOT.v_max, gt=0, le=DEFAULT_ROBOT.v_max)
    w_max: float = Field(DEFAULT_ROBOT.w_max, gt=0, le=DEFAULT_ROBOT.w_max)
    bumper_hold_s: float = Field(1.0, ge=0, le=10, description="after a bump, refuse translation this long")
    state_period: float = Field(0.1, gt=0, le=5)


SETTINGS = BaseSettings


class BaseNode(Node):
    name = "base"

    def __init__(self, bus: Bus, clock: Clock, settings: BaseSettings | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = settings or BaseSettings()
        robot = DEFAULT_ROBOT
        self.limits = Limits(self.settings.v_max, self.settings.w_max)
        self.state_period = self.settings.state_period
        self.odometer = Odometer(robot.encoders.ticks_per_m, robot.encoders.ticks_per_rad)
        self.sonar_angles = robot.sonar.angles().astype(np.float32)
        self.ir_angles = robot.infrared.angles().astype(np.float32)
        self.bumper_angles = robot.bumpers.angles()
        self.sonar_spec, self.ir_spec = robot.sonar, robot.infrared
        self.cmd = (0.0, 0.0)
        self.cmd_t: float | None = None
        self.motor = (0.0, 0.0)
        self.stopped_by = ""
        self.pressed = np.zeros(robot.bumpers.count, dtype=bool)
        self.bump_t = -1e9
        self.clamped = 0
        self.refused = 0

    async def setup(self) -> None:
        """Resume after a restart (kill -9): the odometry pose goes on from this service's newest odom, at the
        encoder counts it came from, so that readers see no jump back to the origin."""
        env = await self.bus.latest("odom")
        if env is None:
            return
        o = env.msg
        self.odometer.x, self.odometer.y, self.odometer.theta = o.x, o.y, o.theta
        for rid, fields in await self.bus.tail_raw("hw.encoders", 400):
            enc = self.bus._decode("hw.encoders", rid, fields)
            if enc is not None and enc.msg.t == o.t:
                self.odometer._last, self.odometer._last_t = (enc.msg.trans_ticks, enc.msg.rot_ticks), enc.msg.t
                break
        self.log.info("odometry resumed at (%.3f, %.3f, %.3f)%s", o.x, o.y, o.theta,
                      "" if self.odometer._last is not None else " without its encoder counts")

    # --- commands ------------------------------------------------------------------------------
    @on("base.cmd")
    async def on_cmd(self, msg: VelocityCommand) -> None:
        now = self.clock.now()
        if now - msg.t > self.settings.watchdog_s:
            self.refused += 1       # a command that is already stale must not move the robot
            return
        v, w, clamped = clamp_command(msg.v, msg.w, self.limits)
        self.clamped += clamped
        if now - self.bump_t < self.settings.bumper_hold_s or not bumper_allows(v, self.pressed,
                                                                                 self.bumper_angles):
            self.refused += 1
            v = 0.0                 # translation stops; turning on the spot stays allowed
            self.stopped_by = "bumper"
        else:
            self.stopped_by = "limit" if clamped else ""
        self.cmd, self.cmd_t = (v, w), now
        await self._drive(v, w)

    async def _drive(self, v: float, w: float) -> None:
        self.motor = (v, w)
        await self.publish("hw.motor", MotorCommand(t=self.clock.now(), v=v, w=w))

    @periodic(0.05)
    async def watchdog(self) -> None:
        """Stop the robot by itself when commands stop coming (safety never depends on the link, §2)."""
        if watchdog_expired(self.cmd_t, self.clock.now(), self.settings.watchdog_s):
            if self.motor != (0.0, 0.0) or self.stopped_by != "watchdog":
                self.stopped_by = "watchdog"
                self.cmd = (0.0, 0.0)
                await self._drive(0.0, 0.0)

    # --- sensors -------------------------------------------------------------------------------
    @on("hw.encoders")
    async def on_encoders(self, msg: EncoderTicks) -> None:
        if not self.odometer.update(msg.trans_ticks, msg.rot_ticks, msg.t):
            self.log.warning("encoder jump beyond physical limits rejected at t=%.3f", msg.t)
            return
        o = self.odometer
        await self.publish("odom", Odometry(t=msg.t, x=o.x, y=o.y, theta=o.theta, v=o.v, w=o.w))

    def _odom_pose(self) -> Pose:
        o = self.odometer
        return Pose(x=o.x, y=o.y, theta=o.theta)

    @on("hw.sonar")
    async def on_sonar(self, msg: RawRangeFrame) -> None:
        if msg.ranges.shape != self.sonar_angles.shape or not np.all(np.isfinite(msg.ranges)):
            self.log.warning("sonar frame with %s readings rejected", msg.ranges.shape)
            return
        await self.publish("sonar", RangeScan(t=msg.t, ranges=msg.ranges, angles=self.sonar_angles,
                                              range_min=self.sonar_spec.min_range,
                                              range_max=self.sonar_spec.max_range, cone=self.sonar_spec.cone,
                                              odom=self._odom_pose()))

    @on("hw.ir")
    async def on_ir(self, msg: RawRangeFrame) -> None:
        if msg.ranges.shape != self.ir_angles.shape or not np.all(np.isfinite(msg.ranges)):
            self.log.warning("infrared frame with %s readings rejected", msg.ranges.shape)
            return
        await self.publish("ir", RangeScan(t=msg.t, ranges=msg.ranges, angles=self.ir_angles, range_min=0.0,
                                           range_max=self.ir_spec.max_range, odom=self._odom_pose()))

    @on("hw.bumpers")
    async def on_bumpers(self, msg: RawBumpers) -> None:
        if msg.pressed.shape != self.pressed.shape:
            self.log.warning("bumper frame with %s segments rejected", msg.pressed.shape)
            return
        newly = msg.pressed & ~self.pressed
        self.pressed = msg.pressed.copy()
        if newly.any():
            self.bump_t = self.clock.now()
            self.stopped_by = "bumper"
            self.cmd = (0.0, 0.0)
            await self._drive(0.0, 0.0)
        await self.publish("tactile", Tactile(t=msg.t, pressed=msg.pressed,
                                              angles=self.bumper_angles.astype(np.float32)))

    @periodic("state_period")
    async def publish_state(self) -> None:
        await self.publish("base.state", self.state())

    def state(self) -> BaseState:
        now = self.clock.now()
        return BaseState(t=now, v=self.odometer.v, w=self.odometer.w, cmd_v=self.motor[0], cmd_w=self.motor[1],
                         stopped_by=self.stopped_by, cmd_age=(now - self.cmd_t) if self.cmd_t is not None else -1.0,
                         bumpers=self.pressed)

    def figures(self) -> dict:
        return {"stopped_by": self.stopped_by, "clamped_commands": self.clamped, "refused_commands": self.refused,
                "odometry_rejected": self.odometer.rejected}


def make_node(bus: Bus, clock: Clock, settings: BaseSettings | None = None) -> BaseNode:
    return BaseNode(bus, clock, settings)
