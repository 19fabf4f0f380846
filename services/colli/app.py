"""colli HTTP: the latest decision, the velocity space as a picture (Fig. 17), and the mode."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import Depends, FastAPI, Query
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field

from services.colli import collgraph
from services.colli.node import SETTINGS, ColliNode, ColliSettings, ModeError, make_node
from shared.errors import InvalidInput, NotReady
from shared.imaging import rgb_png
from shared.service import Flag, Real, create_service, get_node, load_settings_or_exit

ColliDep = Annotated[ColliNode, Depends(get_node)]


class ModeRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    mode: Literal["guide", "web", "stop", "manual"] = Field(
        description="guide: tours at up to 0.8 m/s; web: web control at 0.3-0.5 m/s; stop: controlled "
                    "stop and stay; manual: colli sends no commands (tele-operation through the base)")
    v_max: Real | None = Field(None, description="speed limit of the guide or web mode, m/s")
    virtual_sensors: Flag | None = Field(None, description="µDWA (true) or the purely sensor-based DWA")


def routes(app: FastAPI) -> None:
    @app.get("/state", tags=["colli"])
    async def state(node: ColliDep) -> dict:
        """The latest colli.state: chosen (v, w), window, evaluated velocity space, obstacle points, reason."""
        if node.state is None:
            raise NotReady("no decision yet: the first cycle runs within 0.25 s of the start")
        return node.state.model_dump(mode="json")

    @app.get("/velocity-space", tags=["colli"], response_class=Response,
             responses={200: {"content": {"image/png": {}}}})
    async def velocity_space(node: ColliDep, n_v: Annotated[int, Query(ge=2, le=181)] = 46,
                             n_w: Annotated[int, Query(ge=2, le=361)] = 91,
                             scale: Annotated[int, Query(ge=1, le=16)] = 6) -> Response:
        """The whole velocity space of the latest decision as a PNG (Fig. 17): white = ruled out by a hard
        constraint, darker grey = higher value; the dynamic window outlined, the choice crossed."""
        ev = node.velocity_space(n_v, n_w)
        if ev is None:
            raise NotReady("no decision yet: the first cycle runs within 0.25 s of the start")
        d = node.decision
        img = collgraph.render(ev, d.window, (d.v, d.w), scale)
        return Response(rgb_png(img), media_type="image/png")

    @app.get("/mode", tags=["colli"])
    async def get_mode(node: ColliDep) -> dict:
        return node.mode_info()

    @app.post("/mode", tags=["colli"])
    async def set_mode(req: ModeRequest, node: ColliDep) -> dict:
        """Switch between guiding, web control, stop and manual; set the mode's speed limit."""
        try:
            info = node.set_mode(req.mode, req.v_max, req.virtual_sensors)
        except ModeError as e:
            raise InvalidInput(str(e)) from None
        await node.record_mode()
        return info


def create_app(settings: ColliSettings | None = None, **kw) -> FastAPI:
    return create_service("colli", settings or load_settings_or_exit(SETTINGS), make_node, routes,
                          description="colliServer: µDWA collision avoidance with virtual sensors (§4.1)", **kw)


app = create_app()
