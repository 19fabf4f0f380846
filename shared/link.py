"""The operator's change to the radio link (§2, DESIGN §5): one request body for the router's own
`POST /link` and web_position's `POST /api/operator/link`, which forwards it as a router.cmd."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from shared.errors import InvalidInput
from shared.service import Flag, Real


class LinkChange(BaseModel):
    """What the operator may change on the radio link; fields left out stay as they are."""

    model_config = ConfigDict(extra="forbid")
    bandwidth_bps: Real | None = Field(None, ge=1e3, le=1e10, description="bit/s")
    latency_s: Real | None = Field(None, ge=0, le=60, description="one-way latency, s")
    jitter_s: Real | None = Field(None, ge=0, le=60, description="extra random latency up to this, s")
    loss: Real | None = Field(None, ge=0, le=0.99, description="probability a packet is lost")
    outage: Flag | None = Field(None, description="true: the link goes down now; false: it comes back")
    outage_s: Real | None = Field(None, gt=0, le=86_400, description="with outage=true: how long, s (else until "
                                                                       "outage=false)")

    def check(self) -> None:
        """The rule the schema cannot say: a duration belongs to an outage being started."""
        if self.outage_s is not None and self.outage is not True:
            raise InvalidInput("outage_s: expected only with outage=true", field="outage_s")
