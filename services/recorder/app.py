"""recorder HTTP (loopback: the operator's side): start and stop an MCAP recording of the bus, list the
recordings, download one, and where the live Foxglove bridge listens."""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Annotated
from urllib.parse import urlsplit

from fastapi import Depends, FastAPI
from fastapi.responses import FileResponse
from pydantic import BaseModel, ConfigDict, Field

from services.recorder.node import SETTINGS, RecorderNode, RecorderSettings, make_node
from shared.errors import InvalidInput, NotFound
from shared.service import create_service, get_node, load_settings_or_exit

RecorderDep = Annotated[RecorderNode, Depends(get_node)]
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,80}$")


class StartRecording(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field("", max_length=80, description="file name (letters, digits, _ . -); default: a timestamp")


def _recording_dir(node: RecorderNode) -> Path:
    s = node.settings
    return Path(s.out_dir or Path(s.var_dir) / "recordings")


def routes(app: FastAPI) -> None:
    @app.post("/recordings", status_code=201, tags=["recorder"])
    async def start(node: RecorderDep, body: StartRecording | None = None) -> dict:
        """Start recording every channel to an MCAP file under the recordings folder (409-free: 422 if one runs)."""
        path = None
        if body is not None and body.name:
            name = body.name if body.name.endswith(".mcap") else body.name + ".mcap"
            if not _NAME.match(name) or ".." in name:
                raise InvalidInput("name: letters, digits, '_', '.', '-' only, no path")
            d = _recording_dir(node)
            d.mkdir(parents=True, exist_ok=True)
            path = d / name
        return node.start_recording(path)

    @app.delete("/recordings/current", tags=["recorder"])
    async def stop(node: RecorderDep) -> dict:
        """Stop the recording in progress and close its file."""
        info = node.stop_recording()
        if info is None:
            raise NotFound("nothing is being recorded")
        return info

    @app.get("/recordings", tags=["recorder"])
    async def listing(node: RecorderDep) -> dict:
        d = _recording_dir(node)
        files = sorted(d.glob("*.mcap")) if d.is_dir() else []
        return {"current": node.recording_info(),
                "files": [{"name": f.name, "bytes": f.stat().st_size} for f in files]}

    @app.get("/recordings/{name}", tags=["recorder"])
    async def download(name: str, node: RecorderDep) -> FileResponse:
        f = _recording_dir(node) / name
        if not _NAME.match(name) or not name.endswith(".mcap") or not f.is_file():
            raise NotFound(f"no recording {name!r}")
        if node.recording is not None and node.path == f:
            raise InvalidInput(f"{name} is still being written; stop the recording first")
        return FileResponse(f, media_type="application/octet-stream", filename=name)

    @app.get("/bridge", tags=["recorder"])
    async def bridge(node: RecorderDep) -> dict:
        """Where Foxglove (or Lichtblick) connects: ws://host:port, protocol foxglove.sdk.v1."""
        if node.server is None:
            raise NotFound("the live bridge is off (RHINO_RECORDER_LIVE=false)")
        host = node.settings.live_host
        return {"url": f"ws://{host}:{node.server.port}", "channels": sorted(node.live.channels)}


def _with_live_port(settings: RecorderSettings) -> RecorderSettings:
    """-1: the HTTP port the supervisor gave this service (RHINO_URL_RECORDER) + 25, so offsets move both."""
    if settings.live_port != -1:
        return settings
    url = os.environ.get("RHINO_URL_RECORDER", "")
    port = urlsplit(url).port if url else None
    return settings.model_copy(update={"live_port": port + 25 if port else 0})


def create_app(settings: RecorderSettings | None = None, **kw) -> FastAPI:
    settings = _with_live_port(settings or load_settings_or_exit(SETTINGS))
    return create_service("recorder", settings, make_node, routes,
                          description="the bus as MCAP recordings and a live Foxglove WebSocket bridge", **kw)


app = create_app()
