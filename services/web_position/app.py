"""web_position HTTP (positionServer, tour_select.cgi, frame.cgi; §5.2): the public face of the robot.

Serves frontend/ (the one page, the kiosk, the operator page, the forum), the live WebSocket /ws/live,
the REST API under /api/ and the camera images of pic_server (proxied from loopback). Everything that
commands or reconfigures the robot is under /api/operator/ and needs the operator token. Every response
carries a Content-Security-Policy; user text is only ever shown as text by the pages.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import math
import os
import re
import time
import uuid
from pathlib import Path
from typing import Annotated, Any, Literal

import httpx
import numpy as np
from fastapi import Body, Depends, FastAPI, Header, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field

from services.web_position import speech
from services.web_position.core import (
    ForumPostIn,
    RateLimited,
    TokenBucket,
    Unauthorized,
    clean_name,
    parse_client_frame,
    queue_json,
    tour_request,
)
from services.web_position.fanout import Client, ClientGone
from services.web_position.node import SETTINGS, WebPositionNode, WebPositionSettings, make_node
from shared.errors import Conflict, InvalidInput, NotFound, NotReady, OutOfService
from shared.link import LinkChange
from shared.messages import (
    BUTTON_COLOURS,
    ButtonPress,
    ColliModeRequest,
    ForumPost,
    LinkCommand,
    ObstacleCommand,
    TourRequest,
    VelocityCommand,
)
from shared.museum import museum_to_json
from shared.service import Real, create_service, get_node, load_settings_or_exit

ROOT = Path(__file__).resolve().parents[2]
FRONTEND = ROOT / "frontend"
WebDep = Annotated[WebPositionNode, Depends(get_node)]
IMAGE_PATH = re.compile(r"^[A-Za-z0-9_-]{1,40}(/[A-Za-z0-9_.:-]{1,64}){0,2}$")
CLIP = re.compile(r"^[0-9a-f]{20}$")
VIEWER = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")

CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
       "media-src 'self' blob:; connect-src 'self' ws: wss:; object-src 'none'; base-uri 'none'; "
       "frame-ancestors 'none'; form-action 'self'")
CSP_DOCS = ("default-src 'self'; script-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net; "
            "style-src 'self' 'unsafe-inline' https://cdn.jsdelivr.net; img-src 'self' data: https://fastapi.tiangolo.com;"
            " object-src 'none'; frame-ancestors 'none'")
DRIVE_V_MAX = 0.5        # m/s: tele-operation is slow (the operator sees the robot through its cameras)
DRIVE_W_MAX = 1.0        # rad/s


class SecurityHeaders:
    """ASGI middleware: CSP and friends on every HTTP response; bodies above the limit refused with 413."""

    def __init__(self, app: Any, max_body: int) -> None:
        self.app = app
        self.max_body = max_body

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] == "websocket":          # the server's own send: the live feed finds the socket by it
            return await self.app({**scope, "rhino.server_send": send}, receive, send)
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.max_body):
            resp = JSONResponse({"error": "too_large", "detail": f"request bodies are limited to {self.max_body} "
                                 "bytes"}, status_code=413)
            return await resp(scope, receive, send)
        if length is None and scope["method"] in ("POST", "PUT", "PATCH"):
            # a chunked body: read it here up to the limit, then hand it on as one piece
            body, more = b"", True
            while more:
                msg = await receive()
                if msg["type"] != "http.request":
                    return
                body += msg.get("body", b"")
                more = msg.get("more_body", False)
                if len(body) > self.max_body:
                    resp = JSONResponse({"error": "too_large", "detail": f"request bodies are limited to "
                                         f"{self.max_body} bytes"}, status_code=413)
                    return await resp(scope, receive, send)
            sent = False

            async def replay() -> dict:
                nonlocal sent
                if sent:
                    return await receive()
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}

            receive = replay
        docs = scope["path"].startswith(("/docs", "/redoc"))

        async def send_with_headers(message: dict) -> None:
            if message["type"] == "http.response.start":
                h = list(message.get("headers", []))
                h += [(b"content-security-policy", (CSP_DOCS if docs else CSP).encode()),
                      (b"x-content-type-options", b"nosniff"), (b"referrer-policy", b"no-referrer"),
                      (b"x-frame-options", b"DENY")]
                message = {**message, "headers": h}
            await send(message)

        await self.app(scope, receive, send_with_headers)


class Limits:
    """The per-client rate limits of the public routes (429 beyond them)."""

    def __init__(self, s: WebPositionSettings) -> None:
        self.requests = TokenBucket(s.request_rate, s.request_burst)
        self.forum = TokenBucket(s.forum_rate, s.forum_burst)
        self.kiosk = TokenBucket(s.kiosk_rate, s.kiosk_burst)


def client_key(request: Request) -> str:
    return request.client.host if request.client else "?"


def limit(bucket: TokenBucket, request: Request) -> None:
    wait = bucket.take(client_key(request), time.monotonic())
    if wait > 0:
        raise RateLimited(f"too many requests; try again in {math.ceil(wait)} s", retry_after=math.ceil(wait))


def operator(request: Request) -> None:
    """The operator token, as `Authorization: Bearer <token>` or `X-Operator-Token` (401 without)."""
    token = request.app.state.settings.operator_token
    got = request.headers.get("x-operator-token", "")
    auth = request.headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        got = auth[7:].strip()
    if not token:
        raise Unauthorized("operator routes are off: start with RHINO_OPERATOR_TOKEN set (`rhino up` makes one)")
    if not got or not hmac.compare_digest(got.encode(), token.encode()):
        raise Unauthorized("operator token missing or wrong")


OperatorDep = Depends(operator)


def raw_transport(ws: WebSocket) -> Any:
    """The asyncio transport under an accepted /ws/live connection, when frames may be written to it as bytes:
    uvicorn's sans-I/O WebSocket protocol (it writes every frame whole with transport.write) with no extension
    (no permessage-deflate) negotiated; None otherwise (the frames then go through ASGI)."""
    proto = getattr(ws.scope.get("rhino.server_send"), "__self__", None)
    if type(proto).__name__ != "WebSocketsSansIOProtocol":
        return None
    conn, transport = getattr(proto, "conn", None), getattr(proto, "transport", None)
    if conn is None or transport is None or getattr(conn, "extensions", None):
        return None
    return transport


def service_url(name: str, configured: str, default_port: int) -> str:
    """Where another service answers on loopback: the setting, else what the supervisor says, else its port."""
    return (configured or os.environ.get(f"RHINO_URL_{name.upper()}") or f"http://127.0.0.1:{default_port}").rstrip("/")


class ModeIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    mode: Literal["guide", "web", "stop", "manual"]
    v_max: Real | None = Field(None, gt=0, le=1.5)


class PauseIn(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    reason: str = Field("battery change", min_length=1, max_length=80)


class DriveIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    v: Real = Field(ge=-DRIVE_V_MAX, le=DRIVE_V_MAX, allow_inf_nan=False)
    w: Real = Field(ge=-DRIVE_W_MAX, le=DRIVE_W_MAX, allow_inf_nan=False)


class PolygonIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    polygon: list[tuple[Real, Real]] = Field(min_length=3, max_length=200)
    label: str = Field("", max_length=100)


def _finite(a: np.ndarray) -> list:
    """An array as nested lists with None where it is not finite (JSON has no NaN)."""
    return np.where(np.isfinite(a), np.round(a, 4), None).tolist()


def routes(app: FastAPI) -> None:
    settings: WebPositionSettings = app.state.settings
    limits = Limits(settings)
    app.state.limits = limits
    app.add_middleware(SecurityHeaders, max_body=settings.max_body_bytes)
    http: dict[str, httpx.AsyncClient] = {}

    def client() -> httpx.AsyncClient:
        if "c" not in http:
            http["c"] = httpx.AsyncClient(timeout=3.0)
        return http["c"]

    # --- the live feed ---------------------------------------------------------------------------
    @app.websocket("/ws/live")
    async def live(ws: WebSocket) -> None:
        """Every 0.3 s the live state (pose with its uncertainty, ticker, path, people, queue, current exhibit),
        and an event at once when the robot reaches or leaves an exhibit."""
        node: WebPositionNode | None = ws.app.state.node
        await ws.accept()
        if node is None:
            await ws.close(code=1013)
            return

        async def send(frame: str) -> None:
            try:
                await ws.send_text(frame)
            except (WebSocketDisconnect, RuntimeError, OSError) as e:
                raise ClientGone(str(e)) from e

        transport = raw_transport(ws) if node.fanout.raw and settings.raw_frames else None
        c = Client(send, client_key(ws), transport)  # type: ignore[arg-type]
        if not node.fanout.add(c):
            await ws.close(code=1013)
            return

        async def receiver() -> None:
            """Client frames: only tiny pings are expected; the rest is ignored and counted."""
            try:
                while True:
                    msg = await ws.receive()
                    if msg["type"] == "websocket.disconnect":
                        break
                    data = msg.get("text") if msg.get("text") is not None else msg.get("bytes")
                    status, _ = parse_client_frame(data)
                    if status != "ok":
                        node.counts["ws_oversized" if status == "oversized" else "ws_malformed"] += 1
            except (WebSocketDisconnect, RuntimeError, OSError):
                pass
            finally:
                node.fanout.remove(c)

        rtask = asyncio.create_task(receiver())
        try:
            node.fanout.offer(c, json_state(node))   # the newest state at once, then every period
            await node.fanout.run_client(c)          # returns when the client is gone or dropped
        finally:
            node.fanout.remove(c)
            rtask.cancel()
            try:
                await ws.close()
            except (RuntimeError, OSError):
                pass

    def json_state(node: WebPositionNode) -> str:
        return json.dumps(node.state(), separators=(",", ":"))

    # --- the museum and the requests (tour_select.cgi) ------------------------------------------------
    @app.get("/api/museum", tags=["web"])
    async def museum(node: WebDep) -> dict:
        """The map the page draws: walls, exhibits, glass cases, plates, boundary, home (§5.2)."""
        return museum_to_json(node.museum)

    @app.get("/api/exhibits", tags=["web"])
    async def exhibits(node: WebDep) -> dict:
        """Every exhibit a web visitor may ask for, with its viewpoints (poses [x, y, theta])."""
        return {"exhibits": [{"id": e.id, "name": e.name, "position": list(e.position),
                              "footprint": np.asarray(e.footprint).tolist(), "approach": list(e.approach),
                              "viewpoints": [list(v) for v in e.viewpoints], "short_text": e.short_text,
                              "long_text": e.long_text, "links": list(e.links), "web_only": e.web_only}
                             for e in node.museum.exhibits]}

    @app.post("/api/requests", tags=["web"], status_code=202)
    async def post_request(request: Request, node: WebDep, body: Annotated[Any, Body()] = None,
                           idempotency_key: Annotated[str | None, Header(max_length=128)] = None) -> JSONResponse:
        """Queue exhibits for a visitor: `{"user": "ada", "items": [{"exhibit": "9", "viewpoint": 3},
        {"exhibit": "crew"}]}`, validated exactly as tasks validates (shared/requests.py), then put on the
        durable tasks.request stream (202). 422 names the field and the reason; 429 beyond the client's rate;
        the same `Idempotency-Key` (header, or `idempotency_key` in the body) again queues nothing new; 409
        `out_of_service` with the reason while the operator has paused the robot (a battery change, §6)."""
        rid = uuid.uuid4().hex[:16]
        req = tour_request(body, rid, node.clock.now(), node.museum, idempotency_key or "", origin="web")
        held = node.out_of_service()
        if held:                               # the operator paused tasks (a battery change): tasks would refuse it
            raise OutOfService(held, reason=held)
        limit(limits.requests, request)        # what reaches the bus is limited (invalid ones cost a 422 only)
        rid, new = await node.submit(req)
        return JSONResponse({"request_id": rid, "queued": new, "user": req.user,
                             "items": [it.model_dump() for it in req.items]}, status_code=202)

    @app.get("/api/queue", tags=["web"])
    async def queue(node: WebDep) -> dict:
        """The queue with the visitors' names: the task control's schedule and what it has not listed yet."""
        q = queue_json(node.tasks, node.awaiting, node.exhibits)
        return {"mode": node.tasks.mode if node.tasks else "idle", **q}

    @app.get("/api/state", tags=["web"])
    async def state(node: WebDep) -> dict:
        """The live state as the WebSocket carries it."""
        return node.state()

    # --- images (frame.cgi; from pic_server on loopback) ------------------------------------------------
    @app.get("/api/images/{path:path}", tags=["web"], responses={200: {"content": {"image/jpeg": {}}}})
    async def images(path: str, request: Request) -> Response:
        """The camera images of pic_server (GET /images/{onboard|scene}/latest.jpg?viewer=&period=, the pairs),
        with its caching headers; a viewer's `period` is the refresh rate the visitor chose (frame.cgi)."""
        if not IMAGE_PATH.match(path) or ".." in path:
            raise NotFound(f"no image {path!r}")
        params = {}
        viewer, period = request.query_params.get("viewer"), request.query_params.get("period")
        if viewer is not None:
            if not VIEWER.match(viewer):
                raise InvalidInput("viewer: expected 1-64 letters, digits or _.:-", field="viewer")
            params["viewer"] = viewer
        if period is not None:
            try:
                params["period"] = str(float(period))
            except ValueError:
                raise InvalidInput(f"period: expected seconds, got {period[:20]!r}", field="period") from None
        base = service_url("pic_server", settings.pic_server_url, 8717)
        fwd = {k: v for k, v in request.headers.items() if k in ("if-none-match", "if-modified-since")}
        try:
            r = await client().get(f"{base}/images/{path}", headers=fwd, params=params)
        except httpx.HTTPError:
            raise NotReady("the camera images are not available right now (pic_server does not answer)") from None
        if r.status_code >= 500:
            raise NotReady("the camera images are not available right now")
        keep = {k: v for k, v in r.headers.items()
                if k in ("etag", "cache-control", "last-modified", "content-type", "x-pair-id", "x-taken")}
        return Response(r.content, status_code=r.status_code, headers=keep)

    # --- the kiosk (the on-board screen and buttons, §5.1) -------------------------------------------
    @app.post("/api/kiosk/buttons/{colour}", tags=["kiosk"], status_code=202)
    async def press(colour: str, request: Request, node: WebDep) -> JSONResponse:
        """Press one of the robot's four buttons from the kiosk page (hw.buttons, source "kiosk")."""
        if colour not in BUTTON_COLOURS:
            raise InvalidInput(f"colour: expected one of {list(BUTTON_COLOURS)}, got {colour[:20]!r}",
                               field="colour")
        limit(limits.kiosk, request)
        await node.publish("hw.buttons", ButtonPress(t=node.clock.now(), colour=colour, source="kiosk"))
        node.counts["presses"] += 1
        return JSONResponse({"pressed": colour}, status_code=202)

    @app.get("/api/speech/{clip}.wav", tags=["kiosk"], response_class=FileResponse,
             responses={200: {"content": {"audio/wav": {}}}})
    async def clip(clip: str, node: WebDep) -> FileResponse:
        """A recorded explanation (espeak-ng), named in the live state's onboard.sound.clip."""
        path = node.speech_dir / f"{clip}.wav"
        if not CLIP.match(clip) or not path.exists():
            raise NotFound(f"no clip {clip[:30]!r}")
        return FileResponse(path, media_type="audio/wav", headers={"cache-control": "public, max-age=86400"})

    @app.get("/api/speech", tags=["kiosk"])
    async def speech_info() -> dict:
        return {"espeak_ng": speech.available()}

    # --- the forum (§5.2) ------------------------------------------------------------------------------
    @app.get("/api/forum", tags=["forum"])
    async def forum(node: WebDep) -> dict:
        """The newest threads, each post with its replies (every field is plain text)."""
        return {"threads": node.forum.threads()}

    @app.post("/api/forum", tags=["forum"], status_code=201)
    async def post_forum(body: ForumPostIn, request: Request, node: WebDep) -> JSONResponse:
        """Post (or reply to `parent`); fields are length-limited, stored on the bus (web.forum), rate-limited."""
        if body.parent and body.parent not in node.forum.posts:
            raise InvalidInput(f"parent: no post {body.parent!r}", field="parent")
        text = "\n".join(clean_name(line) for line in body.text.splitlines()).strip()
        if not text:
            raise InvalidInput("text: expected some text, got only spaces", field="text")
        limit(limits.forum, request)
        post = ForumPost(t=node.clock.now(), post_id=uuid.uuid4().hex[:12], parent=body.parent,
                         author=clean_name(body.author) or "anonymous", title=clean_name(body.title), text=text)
        await node.publish("web.forum", post, maxlen=20_000)
        node.on_forum(post)             # shown at once; the bus delivery is the same post again (idempotent)
        node.counts["forum_posts"] += 1
        return JSONResponse({"post_id": post.post_id}, status_code=201)

    # --- the operator (the commander): token required -------------------------------------------------
    @app.get("/api/operator/check", tags=["operator"], dependencies=[OperatorDep])
    async def check() -> dict:
        return {"operator": True}

    @app.get("/api/operator/health", tags=["operator"], dependencies=[OperatorDep])
    async def health_all() -> dict:
        """Every service's /health (on loopback), as the supervisor started them."""
        from compose.deployment import load_deployment

        dep = load_deployment()
        out = {}

        async def one(name: str, port: int) -> None:
            url = service_url(name, "", port)
            try:
                r = await client().get(url + "/health", timeout=0.8)
                out[name] = {"status": r.json().get("status", "?"), "code": r.status_code, "url": url}
            except (httpx.HTTPError, ValueError):
                out[name] = {"status": "down", "code": None, "url": url}

        await asyncio.gather(*(one(s.name, s.port) for s in dep.ordered()))
        return {"services": {s.name: out[s.name] for s in dep.ordered()}}

    @app.get("/api/operator/belief", tags=["operator"], dependencies=[OperatorDep])
    async def belief(node: WebDep) -> dict:
        """The belief's hypotheses (x, y, theta, weight), covariance and entropy (localize.belief)."""
        b = node.belief
        if b is None:
            raise NotReady("no belief yet")
        return {"pose": b.pose.model_dump(), "hypotheses": _finite(b.hypotheses), "cov": _finite(b.cov),
                "entropy": b.entropy, "status": b.status, "t": b.t}

    @app.get("/api/operator/velocity", tags=["operator"], dependencies=[OperatorDep])
    async def velocity(node: WebDep) -> dict:
        """The velocity space colli evaluated last (Fig. 17): score over (v, w), the window and the choice."""
        c = node.colli
        if c is None:
            raise NotReady("no colli.state yet")
        return {"v": c.v, "w": c.w, "mode": c.mode, "reason": c.reason, "window": _finite(c.window),
                "v_grid": _finite(c.v_grid), "w_grid": _finite(c.w_grid), "score": _finite(c.score),
                "v_limit": c.v_limit, "t": c.t}

    @app.post("/api/operator/mode", tags=["operator"], dependencies=[OperatorDep])
    async def mode(body: ModeIn, node: WebDep) -> dict:
        """colli's mode (guide, web, stop, manual for tele-operation), on colli.mode."""
        await node.publish("colli.mode", ColliModeRequest(t=node.clock.now(), mode=body.mode, v_max=body.v_max))
        return {"mode": body.mode, "v_max": body.v_max}

    @app.post("/api/operator/pause", tags=["operator"], status_code=202, dependencies=[OperatorDep])
    async def post_pause(body: PauseIn, node: WebDep) -> JSONResponse:
        """The operator's pause (a battery change, §6) on tasks.request: tasks keeps its queue, starts no item
        and refuses new requests with `reason` (202; tasks.state then names it in `out_of_service`)."""
        rid = uuid.uuid4().hex[:16]
        await node.bus.enqueue("tasks.request", TourRequest(t=node.clock.now(), kind="pause", request_id=rid,
                                                            reason=body.reason, origin="operator"))
        return JSONResponse({"command": rid, "paused": True, "reason": body.reason}, status_code=202)

    @app.delete("/api/operator/pause", tags=["operator"], status_code=202, dependencies=[OperatorDep])
    async def delete_pause(node: WebDep) -> JSONResponse:
        """The pause is over: tasks serves the queue it kept."""
        rid = uuid.uuid4().hex[:16]
        await node.bus.enqueue("tasks.request", TourRequest(t=node.clock.now(), kind="resume", request_id=rid,
                                                            origin="operator"))
        return JSONResponse({"command": rid, "paused": False}, status_code=202)

    @app.post("/api/operator/drive", tags=["operator"], dependencies=[OperatorDep])
    async def drive(body: DriveIn, node: WebDep) -> dict:
        """Tele-operation: a velocity for the base while colli is in manual mode (the base's watchdog stops
        the robot when these stop coming)."""
        if node.colli is None or node.colli.mode != "manual":
            raise Conflict("tele-operation needs colli in manual mode: POST /api/operator/mode {\"mode\": \"manual\"}")
        await node.publish("base.cmd", VelocityCommand(t=node.clock.now(), v=body.v, w=body.w))
        return {"v": body.v, "w": body.w}

    async def to_map(action: str, **fields: Any) -> dict:
        """One obstacle-server command over the bus (map.obstacles.cmd), and the map's answer as the reply."""
        node: WebPositionNode = app.state.node
        cmd = ObstacleCommand(t=node.clock.now(), id=uuid.uuid4().hex[:16], action=action, **fields)
        ans = await node.obstacle_command(cmd)
        if ans is None:
            raise NotReady("the map service does not answer (map.obstacles.cmd)")
        if not ans.ok:
            err = {"not_found": NotFound, "conflict": Conflict}.get(ans.error, InvalidInput)
            raise err(ans.detail, **({"reason": ans.reason} if ans.reason else {}))
        return {"obstacles": [o.model_dump() for o in ans.obstacles], "boundary": [list(p) for p in ans.boundary],
                "museum_default": ans.museum_default, **({"id": ans.added} if ans.added else {})}

    @app.get("/api/operator/boundary", tags=["operator"], dependencies=[OperatorDep])
    async def get_boundary(node: WebDep) -> dict:
        b = node.boundary.polygon if node.boundary is not None else node.museum.boundary
        return {"polygon": np.asarray(b).tolist(),
                "museum_default": node.boundary is None or node.boundary.museum_default}

    @app.put("/api/operator/boundary", tags=["operator"], dependencies=[OperatorDep])
    async def put_boundary(body: PolygonIn) -> dict:
        """Redraw the operational boundary (§4.1.2): a command to the map's obstacle-server over the bus; 422 with
        `reason` for a polygon it refuses, 503 when it does not answer."""
        r = await to_map("set_boundary", polygon=[tuple(p) for p in body.polygon])
        return {"polygon": r["boundary"], "museum_default": False}

    @app.delete("/api/operator/boundary", tags=["operator"], dependencies=[OperatorDep])
    async def delete_boundary() -> dict:
        """Back to the museum file's operational boundary."""
        r = await to_map("reset_boundary")
        return {"polygon": r["boundary"], "museum_default": True}

    @app.get("/api/operator/obstacles", tags=["operator"], dependencies=[OperatorDep])
    async def get_obstacles() -> dict:
        """The virtual obstacles the map's obstacle-server holds (asked over the bus)."""
        return {"obstacles": (await to_map("list"))["obstacles"]}

    @app.post("/api/operator/obstacles", tags=["operator"], dependencies=[OperatorDep])
    async def post_obstacle(body: PolygonIn) -> dict:
        """Add a virtual obstacle (§4.1.2) through the map's obstacle-server (over the bus); 422 with `reason` for
        a polygon it refuses."""
        r = await to_map("add_obstacle", polygon=[tuple(p) for p in body.polygon], label=body.label)
        ob = next(o for o in r["obstacles"] if o["id"] == r["id"])
        return {"id": ob["id"], "label": ob["label"], "cells": ob["cells"], "region": ob["region"]}

    @app.delete("/api/operator/obstacles/{obstacle_id}", tags=["operator"], dependencies=[OperatorDep])
    async def delete_obstacle(obstacle_id: str) -> dict:
        if not re.match(r"^[A-Za-z0-9_-]{1,40}$", obstacle_id):
            raise NotFound(f"no obstacle {obstacle_id[:40]!r}")
        await to_map("remove_obstacle", obstacle_id=obstacle_id)
        return {"deleted": obstacle_id}

    # --- the radio link (§2): the router's figures from router.link, commands on router.cmd --------------
    @app.get("/api/operator/link", tags=["operator"], dependencies=[OperatorDep])
    async def get_link(node: WebDep) -> dict:
        """The radio link as the router last published it (router.link, about once a second): up or down,
        bandwidth, latency, loss, utilisation, and per topic and direction bytes/s, messages/s, queue depth,
        drops and the age of the newest delivered message."""
        if node.link is None:
            raise NotReady("no router.link yet (is the router running on two buses?)")
        msg = node.link
        return {**msg.model_dump(mode="json"), "received_age_s": round(max(0.0, node.clock.now() - msg.t), 3)}

    @app.post("/api/operator/link", tags=["operator"], status_code=202, dependencies=[OperatorDep])
    async def post_link(body: LinkChange, node: WebDep) -> JSONResponse:
        """Change the link's bandwidth, latency, jitter or loss, or start (`outage`: true, optionally for
        `outage_s`) or stop (`outage`: false) an outage: a router.cmd the router obeys (202; router.link then
        names the command in `last_command`)."""
        body.check()
        fields = body.model_dump(exclude_none=True)
        if not fields:
            raise InvalidInput("expected at least one of bandwidth_bps, latency_s, jitter_s, loss, outage")
        cmd = LinkCommand(t=node.clock.now(), id=uuid.uuid4().hex[:16], **fields)
        await node.link_command(cmd)
        return JSONResponse({"command": cmd.id, **fields}, status_code=202)

    # --- the pages ---------------------------------------------------------------------------------------
    @app.get("/", include_in_schema=False)
    async def index() -> FileResponse:
        return FileResponse(FRONTEND / "index.html")

    app.mount("/", StaticFiles(directory=FRONTEND, html=True, check_dir=False), name="frontend")


DESCRIPTION = """web_position: the live web interface, REST API, kiosk, operator page and forum (§5.2).

**GET /ws/live** (WebSocket) pushes JSON text frames:

* every 0.3 s `{"type": "state", "seq", "t", "pose": {x, y, theta, t, status, a, b, angle, sd_theta} | null,
  "mode", "ticker", "tour", "path": [[x, y], ...], "path_state", "people": [[id, x, y, vx, vy], ...],
  "current": {exhibit, name, text, long_text, links, ...} | null, "queue": {schedule, waiting, ...},
  "onboard": {title, text, image, lit, sound}}` (pose from localize.belief; a, b, angle: its 1-sigma ellipse);
* at once when the robot reaches or leaves an exhibit `{"type": "event", "seq", "t", "event", "bus_t",
  "current", "ticker", "mode"}`.

Clients may send `{"type": "ping"}`; anything else is ignored and counted. Routes under /api/operator/ need
the operator token (`Authorization: Bearer <token>` or `X-Operator-Token`)."""


def create_app(settings: WebPositionSettings | None = None, **kw) -> FastAPI:
    settings = settings or load_settings_or_exit(SETTINGS)
    app = create_service("web_position", settings, make_node, routes,
                         description=DESCRIPTION, **kw)
    app.state.settings = settings
    return app


app = create_app()
