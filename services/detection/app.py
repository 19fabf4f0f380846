"""detection HTTP: the people being tracked and the detector's figures (detections per second, horns, tracks)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, FastAPI

from services.detection.node import SETTINGS, DetectionNode, DetectionSettings, make_node
from shared.service import create_service, get_node, load_settings_or_exit

DetectionDep = Annotated[DetectionNode, Depends(get_node)]


def routes(app: FastAPI) -> None:
    @app.get("/people", tags=["detection"])
    async def people(node: DetectionDep) -> dict:
        """The people of the last scan (world frame): position, velocity, how long each has stood still."""
        return node.people_view()

    @app.get("/horns", tags=["detection"])
    async def horns(node: DetectionDep) -> dict:
        """The last horns: when, for which people, and the progress that had failed."""
        return {"horns": list(node.horns)[::-1], "interval_s": node.settings.horn_interval_s}


def create_app(settings: DetectionSettings | None = None, **kw) -> FastAPI:
    return create_service("detection", settings or load_settings_or_exit(SETTINGS), make_node, routes,
                          description="people from unexpected laser readings (§3.1.7) and the horn (§5.3)", **kw)


app = create_app()
