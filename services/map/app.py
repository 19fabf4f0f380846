"""map HTTP: the maps as pictures or arrays, and the obstacle-server's virtual obstacles (§3.2, §4.1.2)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import Depends, FastAPI, Query, Response
from pydantic import BaseModel, ConfigDict, Field

from services.map.core import UnknownLayer
from services.map.node import LAYERS, SETTINGS, MapNode, MapSettings, make_node
from services.map.obstacles import InvalidPolygon, TooManyObstacles, UnknownObstacle
from shared.errors import Conflict, InvalidInput, NotFound
from shared.imaging import gray_png, npy_bytes
from shared.service import Real, create_service, get_node, load_settings_or_exit

MapDep = Annotated[MapNode, Depends(get_node)]


class VirtualObstacleIn(BaseModel):
    """A virtual obstacle: a polygon in world coordinates (m), closed implicitly."""

    model_config = ConfigDict(extra="forbid")
    polygon: list[tuple[Real, Real]] = Field(description="vertices [[x, y], ...], at least 3", max_length=500)
    label: str = Field("", max_length=200)


class BoundaryIn(BaseModel):
    """The operational boundary: a polygon in world coordinates (m), closed implicitly; the robot must be inside."""

    model_config = ConfigDict(extra="forbid")
    polygon: list[tuple[Real, Real]] = Field(description="vertices [[x, y], ...], at least 3", max_length=500)


def routes(app: FastAPI) -> None:
    @app.get("/map/{layer}", tags=["map"], responses={200: {"content": {"image/png": {},
                                                                         "application/octet-stream": {}}}})
    async def get_map(layer: str, node: MapDep, format: Literal["png", "npy"] = Query("png")) -> Response:
        """A map layer (cad, laser, sonar, virtual, integrated) as PNG (occupied = dark, north up) or .npy
        (float32 P(occupied), indexed [iy, ix] on the CAD map's grid)."""
        try:
            a = node.layer(layer)
        except UnknownLayer as e:
            raise NotFound(str(e), layers=list(LAYERS)) from None
        if format == "npy":
            return Response(npy_bytes(a), media_type="application/octet-stream",
                            headers={"content-disposition": f'attachment; filename="{layer}.npy"'})
        return Response(gray_png(a, 0.0, 1.0), media_type="image/png")

    @app.get("/virtual-obstacles", tags=["obstacle-server"])
    async def list_obstacles(node: MapDep) -> dict:
        return {"obstacles": [ob.as_dict() for ob in node.obstacles.obstacles.values()]}

    @app.post("/virtual-obstacles", tags=["obstacle-server"])
    async def add_obstacle(body: VirtualObstacleIn, node: MapDep) -> dict:
        """Add a virtual obstacle (§4.1.2): 422 with `reason` for a degenerate, self-intersecting or
        outside polygon. It appears in the integrated map at the next map.update."""
        try:
            ob = node.add_virtual_obstacle(body.polygon, body.label)
        except InvalidPolygon as e:
            raise InvalidInput(str(e), reason=e.reason) from None
        except TooManyObstacles as e:
            raise Conflict(str(e)) from None
        await node.record_obstacles()
        return {"id": ob.id, "label": ob.label, "cells": int(ob.cells.sum()), "region": list(ob.region)}

    @app.get("/boundary", tags=["obstacle-server"])
    async def get_boundary(node: MapDep) -> dict:
        b = node.obstacles.boundary
        return {"polygon": b.tolist(), "museum_default": b is node.obstacles.museum_boundary}

    @app.put("/boundary", tags=["obstacle-server"])
    async def put_boundary(body: BoundaryIn, node: MapDep) -> dict:
        """Redraw the operational boundary (§4.1.2): beyond it every cell is a virtual obstacle in the integrated
        map, and colli's virtual boundary sensor follows (map.boundary). 422 with `reason` for a polygon that is
        degenerate, self-intersecting, outside the map, or would leave the robot outside."""
        try:
            b = await node.set_boundary(body.polygon)
        except InvalidPolygon as e:
            raise InvalidInput(str(e), reason=e.reason) from None
        return {"polygon": b.tolist(), "museum_default": False}

    @app.delete("/boundary", tags=["obstacle-server"])
    async def reset_boundary(node: MapDep) -> dict:
        """Back to the museum file's operational boundary."""
        try:
            b = await node.set_boundary(None)
        except InvalidPolygon as e:
            raise InvalidInput(str(e), reason=e.reason) from None
        return {"polygon": b.tolist(), "museum_default": True}

    @app.delete("/virtual-obstacles/{obstacle_id}", tags=["obstacle-server"])
    async def delete_obstacle(obstacle_id: str, node: MapDep) -> dict:
        try:
            ob = node.remove_virtual_obstacle(obstacle_id)
        except UnknownObstacle as e:
            raise NotFound(str(e)) from None
        await node.record_obstacles()
        return {"deleted": ob.id}


def create_app(settings: MapSettings | None = None, **kw) -> FastAPI:
    return create_service("map", settings or load_settings_or_exit(SETTINGS), make_node, routes,
                          description="map: occupancy grids with learned sensor interpretation, integrated "
                                      "map, obstacle-server (§3.2, §4.1.2)", **kw)


app = create_app()
