"""plan HTTP: goals (validated against the map), the current path, the value function as a picture
(Fig. 20) and the cost between poses for the task planner."""

from __future__ import annotations

import io
from typing import Annotated, Literal

import numpy as np
from fastapi import Depends, FastAPI, Query
from fastapi.responses import Response
from PIL import Image
from pydantic import BaseModel, ConfigDict, Field

from services.plan.core import PlanError
from services.plan.node import SETTINGS, PlanNode, PlanSettings, make_node
from shared.errors import InvalidInput, NotFound
from shared.imaging import gray_png, npy_bytes, rgb_png
from shared.service import Real, create_service, get_node, load_settings_or_exit

PlanDep = Annotated[PlanNode, Depends(get_node)]
PoseList = Annotated[list[tuple[Real, Real, Real]], Field(min_length=1, max_length=64)]


class GoalRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    goals: PoseList = Field(description="one or more target poses [x, y, theta] (m, m, rad); the nearest wins")
    tolerance: Real = Field(0.3, gt=0, le=10, description="arrived when this close to a goal, m")
    label: str = Field("", max_length=200, description="echoed in plan.path")


class DistanceRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    poses: PoseList = Field(description="poses [x, y, theta]; matrix[i][j] is the cost from pose i to pose j")


def plan_error(e: PlanError) -> InvalidInput:
    """A core error as a 422 with the core's stable code."""
    err = InvalidInput(str(e))
    err.code = e.code
    return err


OCCUPIED_RGB = (30, 30, 30)       # P above the threshold
MARGIN_RGB = (110, 110, 140)      # free, but closer to an obstacle than the robot's radius
UNREACHABLE_RGB = (200, 60, 60)   # free space with no path to a goal
PATH_RGB = (40, 170, 255)
GOAL_RGB = (255, 210, 0)


def value_picture(node: PlanNode, scale: int) -> bytes:
    """V as grey (dark = close to the goal), obstacles, the C-space margin, unreachable space and the path."""
    pl = node.planner
    cm = pl.costmap
    V = pl.vf.V
    png = gray_png(V, invert=False, flip_y=False, nan_rgb=UNREACHABLE_RGB)
    rgb = np.array(Image.open(io.BytesIO(png)).convert("RGB"))
    rgb[~cm.passable] = MARGIN_RGB
    rgb[cm.occupied.astype(bool)] = OCCUPIED_RGB
    if scale > 1:
        rgb = np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)
    g = pl.grid
    marks = []
    if node.latest is not None and len(node.latest.points):
        pts = node.latest.points
        seg = [pts[:1]] + [a + np.linspace(0, 1, 8)[:, None] * (b - a) for a, b in zip(pts[:-1], pts[1:], strict=True)]
        marks.append((np.vstack(seg), PATH_RGB))
    marks.append((np.array([[gl.x, gl.y] for gl in pl.goals]), GOAL_RGB))
    for xy, colour in marks:
        px = ((xy[:, 0] - g.origin_x) / g.resolution * scale).astype(int)
        py = ((xy[:, 1] - g.origin_y) / g.resolution * scale).astype(int)
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                ok = (px + dx >= 0) & (px + dx < rgb.shape[1]) & (py + dy >= 0) & (py + dy < rgb.shape[0])
                rgb[py[ok] + dy, px[ok] + dx] = colour
    return rgb_png(rgb, flip_y=True)


def routes(app: FastAPI) -> None:
    @app.post("/goal", tags=["plan"])
    async def set_goal(req: GoalRequest, node: PlanDep) -> dict:
        """Set one or more target poses; each must lie inside the map and the operational boundary, in free
        space (422 `outside_map`, `outside_boundary`, `goal_occupied` naming the goal otherwise)."""
        try:
            node.set_goals([tuple(p) for p in req.goals], req.tolerance, req.label)
        except PlanError as e:
            raise plan_error(e) from None
        await node.record_goal()
        msg = await node.replan()
        return {"accepted": True, "goals": [list(p) for p in req.goals], "tolerance": req.tolerance,
                "label": req.label, "state": msg.state, "cost": msg.cost if np.isfinite(msg.cost) else None}

    @app.get("/goal", tags=["plan"])
    async def get_goal(node: PlanDep) -> dict:
        pl = node.planner
        return {"goals": [[g.x, g.y, g.theta] for g in pl.goals], "tolerance": pl.tolerance, "label": node.label}

    @app.delete("/goal", tags=["plan"])
    async def clear_goal(node: PlanDep) -> dict:
        """Forget the goals: plan.path says no_goal and the robot stands still."""
        node.clear_goals()
        await node.record_goal()
        msg = await node.replan()
        return {"cleared": True, "state": msg.state}

    @app.get("/path", tags=["plan"])
    async def get_path(node: PlanDep) -> dict:
        """The current plan (as last published on plan.path): state, points (N, 2) from the robot to the goal."""
        msg = node.latest if node.latest is not None else node.compose()
        return msg.model_dump(mode="json")

    @app.get("/value", tags=["plan"], response_class=Response,
             responses={200: {"content": {"image/png": {}, "application/octet-stream": {}}}})
    async def get_value(node: PlanDep, format: Literal["png", "npy"] = "png",
                        scale: Annotated[int, Query(ge=1, le=8)] = 2) -> Response:
        """The value function V (Fig. 20): PNG (dark = cheap, red = unreachable, black = occupied, blue-grey =
        closer than the robot's radius, the path and goals on top), or the float64 array as .npy (inf where
        no path)."""
        if node.planner.vf is None:
            raise NotFound("no goal, hence no value function: POST /goal first")
        if format == "npy":
            return Response(npy_bytes(node.planner.vf.V), media_type="application/octet-stream")
        return Response(value_picture(node, scale), media_type="image/png")

    @app.post("/distances", tags=["plan"])
    async def distances(req: DistanceRequest, node: PlanDep) -> dict:
        """Cost from each pose to every other on the current map (null where unreachable), for tour planning."""
        try:
            m = node.planner.distances([tuple(p) for p in req.poses])
        except PlanError as e:
            raise plan_error(e) from None
        matrix = [[float(v) if np.isfinite(v) else None for v in row] for row in m]
        return {"matrix": matrix, "unit": "cost (metres on free floor)", "map_version": node.planner.costmap.version,
                "map_source": node.map_source}


def create_app(settings: PlanSettings | None = None, **kw) -> FastAPI:
    return create_service("plan", settings or load_settings_or_exit(SETTINGS), make_node, routes,
                          description="plan: value-iteration motion planner (§4.2)", **kw)


app = create_app()
