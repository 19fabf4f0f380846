"""localize HTTP: the belief (summary and the x-y marginal as an image) and resetting it (§3.1.1)."""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from fastapi import Depends, FastAPI, Query
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field, model_validator

from services.localize.errors import OutsideMap
from services.localize.node import SETTINGS, LocalizeNode, LocalizeSettings, make_node
from shared.errors import InvalidInput, NotFound
from shared.imaging import gray_png, npy_bytes
from shared.service import Real, create_service, get_node, load_settings_or_exit


class ResetRequest(BaseModel):
    """{"mode": "global"} (the robot does not know where it is) or {"mode": "pose", "pose": [x, y, theta]}."""

    model_config = ConfigDict(extra="forbid")
    mode: Literal["global", "pose"]
    pose: list[Real] | None = Field(None, min_length=3, max_length=3, description="[x, y, theta], m and rad")

    @model_validator(mode="after")
    def _pose_for_pose_mode(self) -> ResetRequest:
        if self.mode == "pose" and self.pose is None:
            raise ValueError("mode 'pose' needs a pose [x, y, theta]")
        if self.mode == "global" and self.pose is not None:
            raise ValueError("mode 'global' takes no pose")
        return self


LocalizeDep = Annotated[LocalizeNode, Depends(get_node)]


def routes(app: FastAPI) -> None:
    @app.get("/belief", tags=["localize"])
    async def belief(node: LocalizeDep) -> dict:
        """The latest localize.belief: most likely pose, mean, covariance, entropy, K hypotheses."""
        if node.latest is None:
            raise NotFound("no belief yet: no scan has been processed since the service started")
        return node.latest.model_dump(mode="json")

    @app.get("/belief/grid", tags=["localize"], response_class=Response,
             responses={200: {"content": {"image/png": {}, "application/octet-stream": {}}}})
    async def belief_grid(node: LocalizeDep, format: Literal["png", "npy"] = "png",
                          scale: Literal["linear", "log"] = Query("log", description="grey levels")) -> Response:
        """P(x, y), the belief marginalised over θ: a PNG (north up; dark = likely; red = no free space)
        or the float64 array as .npy (rows y, columns x, NaN outside free space)."""
        m = node.loc.marginal_xy()
        if format == "npy":
            return Response(npy_bytes(m), media_type="application/octet-stream")
        if scale == "log":
            with np.errstate(divide="ignore", invalid="ignore"):
                img = np.log10(np.where(np.isnan(m), np.nan, np.maximum(m, 1e-300)))
            top = float(np.nanmax(img))
            return Response(gray_png(img, vmin=top - 8.0, vmax=top), media_type="image/png")
        return Response(gray_png(m, vmin=0.0, vmax=float(np.nanmax(m)) or 1.0), media_type="image/png")

    @app.post("/reset", tags=["localize"])
    async def reset(req: ResetRequest, node: LocalizeDep) -> dict:
        """Re-initialise the belief: uniformly (global localization) or at a known pose (a Dirac)."""
        try:
            msg = await node.reset_and_publish(req.mode, tuple(req.pose) if req.pose else None)
        except OutsideMap as e:
            raise InvalidInput(str(e), field="pose") from None
        return msg.model_dump(mode="json")


def create_app(settings: LocalizeSettings | None = None, **kw) -> FastAPI:
    return create_service("localize", settings or load_settings_or_exit(SETTINGS), make_node, routes,
                          description="localize: grid Markov localization with entropy gain and distance filters",
                          **kw)


app = create_app()
