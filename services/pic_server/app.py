"""pic_server HTTP (§5.2's picServer and frame.cgi): the latest and the recent pairs of camera images,
with ETags, and each viewer's own refresh period (default 15 s, 1-120 s)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import Depends, FastAPI, Header, Path, Query
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field

from services.pic_server.core import DEFAULT_PERIOD, MAX_PERIOD, MIN_PERIOD, Pair, PicError, etag_matches
from services.pic_server.node import SETTINGS, PicServerNode, PicServerSettings, make_node
from shared.errors import InvalidInput, NotFound
from shared.service import create_service, get_node, load_settings_or_exit

PicDep = Annotated[PicServerNode, Depends(get_node)]
Camera = Literal["onboard", "scene"]
ViewerId = Annotated[str, Path(pattern=r"^[A-Za-z0-9_.:-]{1,64}$", description="the viewer's own id")]
PairId = Annotated[str, Path(max_length=64, description="a pair's id, from GET /images/pairs")]
LATEST_CACHE = "no-cache"                                  # revalidate every time (ETag -> 304)
PAIR_CACHE = "public, max-age=31536000, immutable"         # a pair's images never change


class ViewerRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    period: float = Field(DEFAULT_PERIOD, ge=MIN_PERIOD, le=MAX_PERIOD, allow_inf_nan=False,
                          description="seconds between images this viewer wants")


def _pic_error(e: PicError) -> InvalidInput:
    err = InvalidInput(str(e))
    err.code = e.code
    return err


def _jpeg(pair: Pair, camera: str, if_none_match: str | None, cache: str) -> Response:
    etag = pair.etag(camera)
    headers = {"ETag": etag, "Cache-Control": cache, "X-Pair-Id": pair.id, "X-Taken": repr(pair.t)}
    if etag_matches(if_none_match, etag):
        return Response(status_code=304, headers=headers)
    return Response(pair.frame(camera).jpeg, media_type="image/jpeg", headers=headers)


def routes(app: FastAPI) -> None:
    @app.get("/images/{camera}/latest.jpg", tags=["pic_server"], response_class=Response,
             responses={200: {"content": {"image/jpeg": {}}}, 304: {"description": "not modified"},
                        404: {"description": "no picture yet"}})
    async def latest(camera: Camera, node: PicDep,
                     viewer: Annotated[str | None, Query(pattern=r"^[A-Za-z0-9_.:-]{1,64}$")] = None,
                     period: Annotated[float | None, Query(ge=MIN_PERIOD, le=MAX_PERIOD)] = None,
                     if_none_match: Annotated[str | None, Header()] = None) -> Response:
        """The newest image of a camera. A `viewer` id (with its `period`, default 15 s) says someone watches:
        pictures are taken at the fastest period of the viewers seen recently."""
        if viewer is not None:
            try:
                node.watch(viewer, period)
            except PicError as e:
                raise _pic_error(e) from None
        pair = node.store.latest()
        if pair is None:
            raise NotFound("no picture yet: pictures are taken while a viewer watches (POST /viewers/{id})")
        return _jpeg(pair, camera, if_none_match, LATEST_CACHE)

    @app.get("/images/pairs", tags=["pic_server"])
    async def pairs(node: PicDep, limit: Annotated[int, Query(ge=1, le=1000)] = 20) -> dict:
        """The recent pairs, newest first: id, instant taken, sizes, ETags and image URLs."""
        return {"pairs": [p.meta() for p in node.store.recent(limit)], "kept": len(node.store)}

    @app.get("/images/pairs/{pair_id}", tags=["pic_server"])
    async def pair(pair_id: PairId, node: PicDep) -> dict:
        """One pair: the on-board and the scene image taken at one instant (meteorServer)."""
        p = node.store.get(pair_id)
        if p is None:
            raise NotFound(f"no pair {pair_id!r} (kept: the {len(node.store)} most recent)")
        return p.meta()

    @app.get("/images/pairs/{pair_id}/{camera}.jpg", tags=["pic_server"], response_class=Response,
             responses={200: {"content": {"image/jpeg": {}}}, 304: {"description": "not modified"}})
    async def pair_image(pair_id: PairId, camera: Camera, node: PicDep,
                         if_none_match: Annotated[str | None, Header()] = None) -> Response:
        p = node.store.get(pair_id)
        if p is None:
            raise NotFound(f"no pair {pair_id!r} (kept: the {len(node.store)} most recent)")
        return _jpeg(p, camera, if_none_match, PAIR_CACHE)

    @app.post("/viewers/{viewer_id}", tags=["pic_server"])
    async def set_viewer(viewer_id: ViewerId, req: ViewerRequest, node: PicDep) -> dict:
        """A viewer's refresh period (frame.cgi): 1-120 s, default 15 s; it lapses after two periods unseen."""
        try:
            period = node.watch(viewer_id, req.period)
        except PicError as e:
            raise _pic_error(e) from None
        return {"viewer": viewer_id, "period": period, "rate_period": node.period()}

    @app.get("/viewers/{viewer_id}", tags=["pic_server"])
    async def get_viewer(viewer_id: ViewerId, node: PicDep) -> dict:
        node.period()                       # forgets lapsed viewers
        got = node.viewers.get(viewer_id)
        if got is None:
            raise NotFound(f"no active viewer {viewer_id!r}")
        return {"viewer": viewer_id, "period": got[0], "last_seen": got[1]}

    @app.delete("/viewers/{viewer_id}", tags=["pic_server"])
    async def leave(viewer_id: ViewerId, node: PicDep) -> dict:
        if not node.viewers.leave(viewer_id):
            raise NotFound(f"no active viewer {viewer_id!r}")
        return {"viewer": viewer_id, "left": True, "rate_period": node.period()}

    @app.get("/viewers", tags=["pic_server"])
    async def viewers(node: PicDep) -> dict:
        """How many viewers watch and the period pictures are taken at (null: idle)."""
        active = node.viewers.active(node.clock.now())
        return {"viewers": len(active), "rate_period": min(active.values()) if active else None}


def create_app(settings: PicServerSettings | None = None, **kw) -> FastAPI:
    return create_service("pic_server", settings or load_settings_or_exit(SETTINGS), make_node, routes,
                          description="pic_server: paired on-board and scene camera images (§5.2)", **kw)


app = create_app()
