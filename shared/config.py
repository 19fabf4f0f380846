"""Settings from RHINO_* environment variables, validated before anything starts (STYLE lesson 4).

Common settings use the prefix RHINO_ (RHINO_ONBOARD_REDIS, RHINO_MUSEUM, ...); a service's own
settings use RHINO_<SERVICE>_ (RHINO_LOCALIZE_FILTER, ...). A bad value raises ConfigError with one
line naming the variable, what it expected and what it got.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import Any, ClassVar, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

S = TypeVar("S", bound="Settings")

DEFAULT_REDIS = "redis://127.0.0.1:6379/0"


class ConfigError(ValueError):
    """A setting that cannot be used; the message is one line naming the variable."""


class Settings(BaseModel):
    """Settings every process shares."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    env_prefix: ClassVar[str] = "RHINO_"

    onboard_redis: str = Field(DEFAULT_REDIS, description="Redis URL of the on-board bus")
    offboard_redis: str = Field(DEFAULT_REDIS, description="Redis URL of the off-board bus")
    side: Literal["onboard", "offboard"] = "offboard"
    museum: str = Field("bonn", description="museum name in sim/museums or a path to a museum file")
    clock_scale: float = Field(1.0, gt=0, le=1000, description="simulated seconds per wall second")
    clock_epoch: float | None = Field(None, gt=0, description="Unix time the deployment's clocks count from "
                                      "(set by the supervisor for every process, so scaled clocks agree)")
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = "INFO"
    var_dir: str = "var"
    seed: int = Field(0, ge=0)
    stream_maxlen: int = Field(2000, ge=10, description="approximate length each topic is trimmed to")

    @field_validator("onboard_redis", "offboard_redis")
    @classmethod
    def _redis_url(cls, v: str) -> str:
        if not v.startswith(("redis://", "rediss://", "unix://")):
            raise ValueError("a URL like redis://127.0.0.1:6379/0")
        return v

    @property
    def redis_url(self) -> str:
        """The URL of this process's own side of the link (DESIGN §5)."""
        return self.onboard_redis if self.side == "onboard" else self.offboard_redis

    @classmethod
    def env_name(cls, field: str) -> str:
        prefix = "RHINO_" if field in Settings.model_fields else cls.env_prefix
        return prefix + field.upper()

    @classmethod
    def from_env(cls: type[S], env: Mapping[str, str] | None = None, **overrides: Any) -> S:
        """Read every field from the environment; explicit overrides win. Raises ConfigError."""
        env = os.environ if env is None else env
        raw: dict[str, Any] = {}
        for name, info in cls.model_fields.items():
            key = cls.env_name(name)
            if key in env:
                value: Any = env[key]
                ann = str(info.annotation)
                if value.strip()[:1] in "[{" and ("list" in ann or "dict" in ann or "tuple" in ann):
                    try:
                        value = json.loads(value)
                    except json.JSONDecodeError as e:
                        raise ConfigError(f"{key}: expected JSON, got {env[key]!r} ({e.msg})") from None
                raw[name] = value
        raw.update(overrides)
        try:
            return cls(**raw)
        except ValidationError as e:
            err = e.errors()[0]
            field = str(err["loc"][0]) if err["loc"] else "?"
            key = cls.env_name(field) if field in cls.model_fields else field
            got = raw.get(field, "<unset>")
            msg = err["msg"].removeprefix("Value error, ").replace("Input should be ", "")
            raise ConfigError(f"{key}: expected {msg}, got {got!r}") from None
