"""laser HTTP: the latest merged scan."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, FastAPI

from services.laser.node import SETTINGS, LaserNode, LaserSettings, make_node
from shared.errors import NotFound
from shared.service import create_service, get_node, load_settings_or_exit

LaserDep = Annotated[LaserNode, Depends(get_node)]


def routes(app: FastAPI) -> None:
    @app.get("/scan/latest", tags=["laser"])
    async def latest(node: LaserDep) -> dict:
        """The newest 360° scan (ranges in metres, robot frame, beam i at angle_min + i * angle_increment)."""
        if node.latest is None:
            raise NotFound("no scan yet: is the sim (or the robot's lasers) running?")
        return node.latest.model_dump(mode="json")


def create_app(settings: LaserSettings | None = None, **kw) -> FastAPI:
    return create_service("laser", settings or load_settings_or_exit(SETTINGS), make_node, routes,
                          description="laserServer: two 180° lasers merged into one 360° scan", **kw)


app = create_app()
