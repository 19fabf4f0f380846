"""The service template (DESIGN §2–3): a FastAPI app whose lifespan runs one node on the Redis bus.

Every service answers `GET /health` (200 once its node runs, 503 before) and `GET /status` (the
node's figures). Nothing connects at import time; an invalid setting stops the process at start
with one clear line. Unknown routes, malformed bodies and typed errors answer 4xx with a JSON body.
"""

from __future__ import annotations

import asyncio
import logging
import os
import sys
import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Annotated, Any, TypeVar

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Strict
from starlette.exceptions import HTTPException as StarletteHTTPException

from shared.bus import Bus, BusError, RedisBus
from shared.clock import Clock, WallClock
from shared.config import ConfigError, Settings
from shared.errors import RhinoError
from shared.node import Node

S = TypeVar("S", bound=Settings)
NodeFactory = Callable[[Bus, Clock, Any], Node]

LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"

# Numbers in request bodies: JSON numbers only. Pydantic's lax mode would take true for 1.0 and "0.5" for
# 0.5; a body that breaks the schema must be refused, not reinterpreted.
Real = Annotated[float, Strict()]
Whole = Annotated[int, Strict()]
Flag = Annotated[bool, Strict()]


class ErrorBody(BaseModel):
    """Every 4xx and 503 answer: a stable code, what is wrong, and sometimes more fields."""

    error: str
    detail: Any = None


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorBody, "description": text} for code, text in (
        (400, "bad request"), (401, "operator token missing or wrong"), (404, "no such thing"),
        (405, "method not allowed"), (409, "conflict with the current state"), (413, "body too large"),
        (422, "invalid input: the field and the reason"), (429, "too many requests"),
        (503, "not ready yet (the node is starting, or what is asked for does not exist yet)"))}


def configure_logging(level: str = "INFO") -> None:
    root = logging.getLogger()
    if not any(getattr(h, "_rhino", False) for h in root.handlers):
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter(LOG_FORMAT))
        h._rhino = True
        root.addHandler(h)
    root.setLevel(level)


def load_settings_or_exit(cls: type[S]) -> S:
    """Settings from the environment; on a bad value print one line and exit with status 2."""
    try:
        return cls.from_env()
    except ConfigError as e:
        print(f"rhino: invalid setting: {e}", file=sys.stderr)
        raise SystemExit(2) from None


async def connect_bus(settings: Settings, timeout: float = 15.0) -> RedisBus:
    """A RedisBus on this process's side, once Redis answers (it may still be starting)."""
    bus = RedisBus(settings.redis_url, maxlen=settings.stream_maxlen)
    deadline = time.monotonic() + timeout
    delay = 0.05
    while True:
        try:
            await bus.ping()
            return bus
        except Exception as e:  # redis-py raises several types while the server is coming up
            if time.monotonic() > deadline:
                await bus.close()
                raise RuntimeError(f"no Redis at {settings.redis_url} after {timeout} s: {e}") from e
            await asyncio.sleep(delay)
            delay = min(delay * 2, 1.0)


def get_node(request: Request) -> Node:
    node = getattr(request.app.state, "node", None)
    if node is None:
        from shared.errors import NotReady

        raise NotReady("the service is starting; try again in a moment")
    return node


NodeDep = Annotated[Node, Depends(get_node)]


def create_service(name: str, settings: Settings, make_node: NodeFactory,
                   routes: Callable[[FastAPI], None] | None = None, description: str = "",
                   bus: Bus | None = None, clock: Clock | None = None) -> FastAPI:
    """Assemble a service: lifespan (bus, clock, node), health, status, error mapping, its routes."""
    configure_logging(settings.log_level)
    log = logging.getLogger(f"rhino.{name}")

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        the_bus = bus if bus is not None else await connect_bus(settings)
        the_clock = clock if clock is not None else WallClock(settings.clock_scale, epoch=settings.clock_epoch)
        node = make_node(the_bus, the_clock, settings)
        app.state.bus = the_bus
        app.state.clock = the_clock
        await node.start()
        app.state.node = node
        app.state.started = time.time()
        log.info("%s ready (pid %d, bus %s)", name, os.getpid(), getattr(the_bus, "url", "in-memory"))
        try:
            yield
        finally:
            log.info("%s stopping", name)
            await node.stop()
            if bus is None:
                try:
                    await asyncio.wait_for(the_bus.close(), timeout=3.0)
                except TimeoutError:
                    log.error("%s: closing the bus connection timed out", name)
            app.state.node = None

    app = FastAPI(title=f"rhino {name}", description=description, lifespan=lifespan, version="0.1.0",
                  responses=ERROR_RESPONSES)
    app.state.node = None
    app.state.settings = settings
    app.state.service = name

    @app.exception_handler(RhinoError)
    async def _rhino_error(request: Request, exc: RhinoError) -> JSONResponse:
        return JSONResponse(exc.as_dict(), status_code=exc.status)

    @app.exception_handler(BusError)
    async def _bus_down(request: Request, exc: BusError) -> JSONResponse:
        # Redis restarting: nothing was taken, the client may try again (never a 500)
        log.warning("%s %s: the bus is unavailable: %s", request.method, request.url.path, exc)
        return JSONResponse({"error": "bus_unavailable", "detail": "the message bus is unavailable; try again"},
                            status_code=503, headers={"retry-after": "1"})

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
                  for e in exc.errors()]
        return JSONResponse({"error": "invalid_input", "detail": errors}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
        return JSONResponse({"error": code, "detail": exc.detail}, status_code=exc.status_code,
                            headers=getattr(exc, "headers", None))

    @app.get("/health", tags=["service"])
    async def health(request: Request) -> JSONResponse:
        node: Node | None = request.app.state.node
        if node is None or not node.healthy:
            return JSONResponse({"status": "starting" if node is None else "unhealthy", "service": name},
                                status_code=503)
        return JSONResponse({"status": "ok", "service": name, "pid": os.getpid(), "t": node.clock.now()})

    @app.get("/status", tags=["service"])
    async def status(node: NodeDep) -> dict:
        return {"service": name, "pid": os.getpid(), "side": settings.side,
                "uptime_s": time.time() - app.state.started, **node.status()}

    if routes is not None:
        routes(app)
    return app
