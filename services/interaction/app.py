"""interaction HTTP: press a button, what the screen shows, what the speaker plays, where the head points;
operator directives for sound, speech and the head, validated like the bus's."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import Depends, FastAPI
from pydantic import BaseModel, ConfigDict, Field

from services.interaction.node import SETTINGS, InteractionNode, InteractionSettings, make_node
from shared.messages import PanTiltRequest, SayRequest, SoundRequest
from shared.service import Real, Whole, create_service, get_node, load_settings_or_exit

InteractionDep = Annotated[InteractionNode, Depends(get_node)]


class SoundBody(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=40, description="horn, music, chime or stop")
    priority: Whole | None = Field(None, ge=0, le=9)


class SayBody(BaseModel):
    model_config = ConfigDict(extra="forbid")
    text: str = Field(min_length=1, max_length=20000)
    id: str = Field("", max_length=64)


class PanTiltBody(BaseModel):
    model_config = ConfigDict(extra="forbid")
    mode: Literal["track", "hold", "travel"] = "hold"
    x: Real | None = Field(None, description="world point to track, m")
    y: Real | None = None
    pan: Real | None = Field(None, description="hold: pan relative to the robot, rad")
    tilt: Real = 0.0
    for_s: Real | None = Field(None, gt=0, le=600)


def routes(app: FastAPI) -> None:
    @app.post("/buttons/{colour}", tags=["interaction"])
    async def press(colour: str, node: InteractionDep) -> dict:
        """Press one of the four buttons (red, yellow, green, blue) through the hardware path."""
        msg = await node.press(colour)
        return {"pressed": msg.colour, "t": msg.t}

    @app.get("/screen", tags=["interaction"])
    async def screen(node: InteractionDep) -> dict:
        """What the on-board screen shows and which buttons are lit."""
        s = node.screen
        return {"title": s.title, "text": s.text, "image": s.image, "lit": list(s.lit), "t": s.t} if s else {
            "title": "", "text": "", "image": "", "lit": [], "t": None}

    @app.get("/sound", tags=["interaction"])
    async def sound(node: InteractionDep) -> dict:
        """What the speaker plays now, the last sounds it played and what it was asked, with times."""
        return node.sound_view()

    @app.post("/sound", tags=["interaction"])
    async def play(body: SoundBody, node: InteractionDep) -> dict:
        return await node.sound(SoundRequest(t=node.clock.now(), name=body.name, priority=body.priority,
                                             source="http"))

    @app.post("/say", tags=["interaction"])
    async def say(body: SayBody, node: InteractionDep) -> dict:
        return await node.say(SayRequest(t=node.clock.now(), text=body.text, id=body.id, source="http"))

    @app.get("/pantilt", tags=["interaction"])
    async def pantilt(node: InteractionDep) -> dict:
        """The head's directive, the angles it asks for and where the head is."""
        return node.pantilt_view()

    @app.post("/pantilt", tags=["interaction"])
    async def point(body: PanTiltBody, node: InteractionDep) -> dict:
        await node.point(PanTiltRequest(t=node.clock.now(), source="http", **body.model_dump()))
        return node.pantilt_view()


def create_app(settings: InteractionSettings | None = None, **kw) -> FastAPI:
    return create_service("interaction", settings or load_settings_or_exit(SETTINGS), make_node, routes,
                          description="on-board interface: buttons, sound, screen, pan-tilt head (§5.1)", **kw)


app = create_app()
