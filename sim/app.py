"""sim HTTP: the museum, the crowd, kidnapping, stools, the ground truth, and a live view of the world."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

from fastapi import Depends, FastAPI
from fastapi.responses import FileResponse
from pydantic import BaseModel, ConfigDict, Field, field_validator

from shared.errors import InvalidInput, NotFound
from shared.museum import museum_to_json
from shared.service import Real, Whole, create_service, get_node, load_settings_or_exit
from sim.node import SETTINGS, SimNode, SimSettings, make_node, validate_mix

STATIC = Path(__file__).resolve().parent / "static"
SimDep = Annotated[SimNode, Depends(get_node)]


class VisitorsRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    count: Whole = Field(ge=0, le=300)
    mix: dict[str, Real] = Field(default_factory=lambda: {"wander": 1.0},
                                  description="behaviour -> fraction: wander, follow, crowd, block, wall, herd")

    @field_validator("mix")
    @classmethod
    def _mix(cls, v: dict[str, float]) -> dict[str, float]:
        return validate_mix(v)


class PoseRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    x: Real = Field(allow_inf_nan=False)
    y: Real = Field(allow_inf_nan=False)
    theta: Real = Field(0.0, allow_inf_nan=False)


class StoolMove(BaseModel):
    model_config = ConfigDict(extra="forbid")
    id: str
    x: Real = Field(allow_inf_nan=False)
    y: Real = Field(allow_inf_nan=False)


def routes(app: FastAPI) -> None:
    @app.get("/", include_in_schema=False)
    async def index() -> FileResponse:
        return FileResponse(STATIC / "index.html")

    @app.get("/world", tags=["sim"])
    async def world(node: SimDep) -> dict:
        """The museum: walls, exhibits with texts, tours, glass cases, plates, boundary, hazards, home."""
        return museum_to_json(node.museum)

    @app.get("/truth", tags=["sim"])
    async def truth(node: SimDep) -> dict:
        """Ground truth for tests and statistics: pose, visitors, stools, every contact and hazard entry."""
        return node.truth_now()

    @app.post("/visitors", tags=["sim"])
    async def visitors(req: VisitorsRequest, node: SimDep) -> dict:
        node.world.set_visitors(req.count, req.mix)
        return {"count": req.count, "mix": req.mix}

    @app.post("/kidnap", tags=["sim"])
    async def kidnap(req: PoseRequest, node: SimDep) -> dict:
        """Teleport the robot (the kidnapped robot problem, §3.1.1)."""
        try:
            node.world.kidnap(req.x, req.y, math.remainder(req.theta, 2 * math.pi))
        except ValueError as e:
            raise InvalidInput(str(e)) from None
        return {"x": req.x, "y": req.y, "theta": req.theta}

    @app.post("/buttons/{colour}", tags=["sim"])
    async def press(colour: str, node: SimDep) -> dict:
        """A visitor presses one of the robot's four buttons (red, yellow, green, blue): hw.buttons."""
        try:
            msg = await node.press_button(colour)
        except ValueError as e:
            raise InvalidInput(str(e), field="colour") from None
        return {"pressed": msg.colour, "t": msg.t}

    @app.post("/stools/move", tags=["sim"])
    async def move_stool(req: StoolMove, node: SimDep) -> dict:
        if req.id not in node.world.stool_ids:
            raise NotFound(f"no stool {req.id!r}; stools are {list(node.world.stool_ids)}")
        try:
            node.world.move_stool(req.id, req.x, req.y)
        except ValueError as e:
            raise InvalidInput(str(e)) from None
        return {"id": req.id, "x": req.x, "y": req.y}


def create_app(settings: SimSettings | None = None, **kw) -> FastAPI:
    return create_service("sim", settings or load_settings_or_exit(SETTINGS), make_node, routes,
                          description="the simulated museum, robot and sensors (hardware interface)", **kw)


app = create_app()
