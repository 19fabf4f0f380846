"""base HTTP: tele-operation (POST /cmd, validated) and the base's state."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, FastAPI
from pydantic import BaseModel, ConfigDict, Field

from services.base.node import SETTINGS, BaseNode, BaseSettings, make_node
from shared.errors import InvalidInput
from shared.messages import VelocityCommand
from shared.service import Real, create_service, get_node, load_settings_or_exit


class TeleopCommand(BaseModel):
    model_config = ConfigDict(extra="forbid")
    v: Real = Field(description="translational velocity, m/s")
    w: Real = Field(0.0, description="rotational velocity, rad/s")


BaseDep = Annotated[BaseNode, Depends(get_node)]


def routes(app: FastAPI) -> None:
    @app.post("/cmd", tags=["base"])
    async def command(cmd: TeleopCommand, node: BaseDep) -> dict:
        """Tele-operation: one velocity command (the watchdog stops the robot 0.5 s after the last one)."""
        lim = node.limits
        if abs(cmd.v) > lim.v_max or abs(cmd.w) > lim.w_max:
            raise InvalidInput(f"|v| must be <= {lim.v_max} m/s and |w| <= {lim.w_max:.3f} rad/s, "
                               f"got v={cmd.v}, w={cmd.w}")
        msg = VelocityCommand(t=node.clock.now(), v=cmd.v, w=cmd.w, source="teleop")
        await node.publish("base.cmd", msg)
        return {"accepted": True, "v": cmd.v, "w": cmd.w, "t": msg.t}

    @app.get("/state", tags=["base"])
    async def state(node: BaseDep) -> dict:
        return node.state().model_dump(mode="json")


def create_app(settings: BaseSettings | None = None, **kw) -> FastAPI:
    return create_service("base", settings or load_settings_or_exit(SETTINGS), make_node, routes,
                          description="baseServer: motors, odometry, sonar, infrared, tactile", **kw)


app = create_app()
