"""Typed errors of the localization module, each with a stable code (mapped to 4xx at the HTTP boundary)."""

from __future__ import annotations


class LocalizeError(ValueError):
    """Base of localize's errors; `code` is stable and appears in logs, messages and HTTP bodies."""

    code = "localize_error"


class InvalidScan(LocalizeError):
    """A scan that cannot be used: NaN or negative ranges, a wrong number of readings, bad geometry."""

    code = "invalid_scan"


class OdometryJump(LocalizeError):
    """Consecutive odometry poses further apart than the robot can move in the time between them."""

    code = "odometry_jump"


class OutsideMap(LocalizeError):
    """A pose outside the state grid or inside a solid, where the robot cannot be (§3.1.1)."""

    code = "outside_map"


class ModelError(LocalizeError):
    """A perceptual model (file or parameters) that cannot be used."""

    code = "invalid_model"


class LogError(LocalizeError):
    """A log that holds nothing a fit can use (no scans of the sensor, no odometry)."""

    code = "invalid_log"
