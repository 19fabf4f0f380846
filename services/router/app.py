"""router HTTP: the radio link's figures per topic and direction, and the operator's controls (§2)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, FastAPI

from services.router.core import LinkError
from services.router.node import SETTINGS, RouterNode, RouterSettings, make_node
from shared.errors import InvalidInput
from shared.link import LinkChange
from shared.service import create_service, get_node, load_settings_or_exit

RouterDep = Annotated[RouterNode, Depends(get_node)]


def routes(app: FastAPI) -> None:
    @app.get("/link", tags=["router"])
    async def get_link(node: RouterDep) -> dict:
        """The link now: up or down, bandwidth, latency, utilisation, and per direction and topic bytes/s,
        messages/s, queue depth, drops and the age of the newest delivered message."""
        return {"single_bus": node.single, "sides": {k: v.as_dict() for k, v in node.sides.items()},
                **node.link_figures()}

    @app.post("/link", tags=["router"])
    async def set_link(change: LinkChange, node: RouterDep) -> dict:
        """Change bandwidth, latency, jitter or loss; start (`outage`: true, optionally for `outage_s`) or
        stop (`outage`: false) an outage. 422 on negative or absurd values."""
        change.check()
        params = {k: v for k, v in change.model_dump().items()
                  if k in ("bandwidth_bps", "latency_s", "jitter_s", "loss") and v is not None}
        try:
            if params:
                node.configure(**params)
        except LinkError as e:
            raise InvalidInput(str(e), field=str(e).split(":")[0]) from None
        if change.outage is True:
            node.start_outage(change.outage_s)
        elif change.outage is False:
            node.stop_outage()
        return node.link_figures()


def create_app(settings: RouterSettings | None = None, **kw) -> FastAPI:
    return create_service("router", settings or load_settings_or_exit(SETTINGS), make_node, routes,
                          description="router: the on-board and the off-board bus joined by the emulated "
                                      "radio link (§2)", **kw)


app = create_app()
