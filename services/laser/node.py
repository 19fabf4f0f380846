"""laser node: pairs the front and rear raw frames of one instant into laser.scan, stamped with odometry."""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import Field

from services.laser.core import (
    FrameError,
    frame_to_ranges,
    merge_frames,
    scan_angles,
)
from shared.bus import Bus
from shared.clock import Clock
from shared.config import Settings
from shared.history import PoseEstimate, PoseHistory
from shared.messages import LaserScan, Odometry, Pose, RawLaserFrame
from shared.node import Node, on
from shared.robot import DEFAULT_ROBOT


class LaserSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_LASER_"
    side: Literal["onboard", "offboard"] = "onboard"
    pair_tolerance_s: float = Field(0.02, gt=0, le=0.5, description="front and rear frames this close pair up")


SETTINGS = LaserSettings


class LaserNode(Node):
    name = "laser"

    def __init__(self, bus: Bus, clock: Clock, settings: LaserSettings | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = settings or LaserSettings()
        self.spec = DEFAULT_ROBOT.laser
        self.angle_min, self.angle_inc = scan_angles(self.spec.beams_per_device)
        self.odom = PoseHistory(horizon=2.0, max_len=2000)
        self.pending: dict[str, RawLaserFrame] = {}
        self.latest: LaserScan | None = None
        self.rejected = 0
        self.unpaired = 0

    @on("odom")
    def on_odom(self, msg: Odometry) -> None:
        self.odom.add(PoseEstimate(msg.t, msg.x, msg.y, msg.theta))

    @on("hw.laser")
    async def on_frame(self, msg: RawLaserFrame) -> None:
        try:
            frame_to_ranges(msg.ranges_mm, msg.max_range_mm, self.spec.beams_per_device)
        except FrameError as e:
            self.rejected += 1
            self.log.warning("%s laser frame rejected: %s", msg.device, e)
            return
        other = self.pending.pop("rear" if msg.device == "front" else "front", None)
        if other is None or abs(other.t - msg.t) > self.settings.pair_tolerance_s:
            if other is not None:
                self.unpaired += 1
            self.pending[msg.device] = msg
            return
        front, rear = (msg, other) if msg.device == "front" else (other, msg)
        ranges = merge_frames(frame_to_ranges(front.ranges_mm, front.max_range_mm, self.spec.beams_per_device),
                              frame_to_ranges(rear.ranges_mm, rear.max_range_mm, self.spec.beams_per_device))
        t = max(front.t, rear.t)
        o = self.odom.interpolate(t)
        pose = Pose(x=o.x, y=o.y, theta=o.theta) if o is not None else Pose(x=0.0, y=0.0, theta=0.0)
        scan = LaserScan(t=t, ranges=ranges, angle_min=self.angle_min, angle_increment=self.angle_inc,
                         range_min=self.spec.min_range, range_max=front.max_range_mm / 1000.0, odom=pose)
        self.latest = scan
        await self.publish("laser.scan", scan)

    def figures(self) -> dict:
        return {"rejected_frames": self.rejected, "unpaired_frames": self.unpaired,
                "last_scan_t": self.latest.t if self.latest else None}


def make_node(bus: Bus, clock: Clock, settings: LaserSettings | None = None) -> LaserNode:
    return LaserNode(bus, clock, settings)
