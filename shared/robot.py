"""The robot profile: one B21-like body, its limits and its sensors, shared by every module (DESIGN §6).

Units: metres, radians, seconds. Sensor angles are in the robot frame (0 = straight ahead,
counter-clockwise positive).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class LaserSpec:
    """Two back-to-back 180° range finders merged into one 360-reading scan at 1° (§2, Table 1)."""

    beams_per_device: int = 180
    max_range: float = 10.0          # m; a beam with no return reads exactly max_range
    min_range: float = 0.05          # m
    rate_hz: float = 8.0             # scans per second
    sigma_fixed: float = 0.01        # m, range noise independent of distance
    sigma_rel: float = 0.003         # range noise per metre of distance
    dropout_prob: float = 0.002      # a return that comes back as max range
    short_prob: float = 0.001        # a spurious short reading (dust, reflections)

    @property
    def n_beams(self) -> int:
        return 2 * self.beams_per_device

    def angles(self) -> np.ndarray:
        """Beam directions of the merged scan: beam i points at -90° + (i + 0.5)°, front device first."""
        step = math.pi / self.beams_per_device
        return (-math.pi / 2 + (np.arange(self.n_beams) + 0.5) * step).astype(np.float64)


@dataclass(frozen=True)
class SonarSpec:
    """A ring of 24 ultrasonic transducers with wide cones and specular misses."""

    count: int = 24
    cone: float = math.radians(25.0)        # full opening angle
    min_range: float = 0.15
    max_range: float = 6.5
    rate_hz: float = 8.0
    sigma_fixed: float = 0.02
    sigma_rel: float = 0.01
    specular_max_incidence: float = math.radians(35.0)   # beyond this a smooth surface reflects away
    glass_max_incidence: float = math.radians(8.0)       # glass echoes only near normal incidence

    def angles(self) -> np.ndarray:
        return (np.arange(self.count) * (2 * math.pi / self.count)).astype(np.float64)


@dataclass(frozen=True)
class InfraredSpec:
    """Short-range infrared proximity sensors in a ring."""

    count: int = 24
    max_range: float = 0.5
    sigma: float = 0.01
    rate_hz: float = 8.0

    def angles(self) -> np.ndarray:
        return ((np.arange(self.count) + 0.5) * (2 * math.pi / self.count)).astype(np.float64)


@dataclass(frozen=True)
class BumperSpec:
    """Tactile bumper ring split into equal segments; segment k is centred at k * 360° / count."""

    count: int = 8

    def angles(self) -> np.ndarray:
        return (np.arange(self.count) * (2 * math.pi / self.count)).astype(np.float64)


@dataclass(frozen=True)
class EncoderSpec:
    """Nominal calibration of the drive's encoders: what the robot's software believes a tick is."""

    ticks_per_m: float = 10000.0      # translation motor: 1 tick = 0.1 mm
    ticks_per_rad: float = 10000.0    # rotation motor: 1 tick = 0.1 mrad
    rate_hz: float = 20.0             # how often the firmware reports the counts


@dataclass(frozen=True)
class RobotProfile:
    """A B21-like synchro-drive robot: the body, its torque limits and its sensors (DESIGN §6)."""

    radius: float = 0.26              # m
    mass: float = 150.0               # kg
    v_max: float = 0.9                # m/s
    w_max: float = math.radians(90.0)  # rad/s
    acc_trans: float = 0.7            # m/s^2, the motor torque limit in translation (accelerate and brake)
    acc_rot: float = math.radians(120.0)  # rad/s^2
    laser: LaserSpec = field(default_factory=LaserSpec)
    sonar: SonarSpec = field(default_factory=SonarSpec)
    infrared: InfraredSpec = field(default_factory=InfraredSpec)
    bumpers: BumperSpec = field(default_factory=BumperSpec)
    encoders: EncoderSpec = field(default_factory=EncoderSpec)

    def braking_distance(self, v: float) -> float:
        """Distance needed to stop from speed v at the torque limit."""
        return v * v / (2.0 * self.acc_trans)


DEFAULT_ROBOT = RobotProfile()
