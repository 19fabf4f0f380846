"""The museum at work when a newcomer looks (issue 14): simulated visitors press the robot's buttons now
and then, simulated web users queue exhibits through the same REST API every web user uses.

`DemoPolicy` decides (seeded, pure: time steps and the robot's state in, actions out); the node's demo
handler carries the actions out: a press is a ButtonPress on hw.buttons (source "demo", as the simulated
hardware would publish it), a web request is a POST to this service's own /api/requests over loopback.
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass
from typing import Any

import httpx
import numpy as np

from shared.messages import ButtonPress

log = logging.getLogger("rhino.web_position.demo")

NAMES = ("Ada", "Grace", "Konrad", "Lise", "Alan", "Emmy", "Hedy", "Kurt", "Marie", "Niklaus", "Barbara",
         "Edsger", "Frances", "Claude", "Sophie", "Wolfgang", "Tim", "Karen", "Dieter", "Margaret")


@dataclass(frozen=True)
class Press:
    colour: str


@dataclass(frozen=True)
class WebRequest:
    user: str
    items: list[dict]


class DemoPolicy:
    """Poisson arrivals of visitors at the robot and of web users, at the rates given (mean seconds)."""

    def __init__(self, rng: np.random.Generator, exhibits: list[tuple[str, int]], request_every_s: float,
                 button_every_s: float) -> None:
        self.rng = rng
        self.exhibits = exhibits                  # (id, number of viewpoints)
        self.request_every_s = request_every_s
        self.button_every_s = button_every_s

    def _happens(self, dt: float, mean_s: float) -> bool:
        return bool(self.rng.random() < 1.0 - math.exp(-dt / mean_s))

    def step(self, dt: float, mode: str, lit: list[str], queued: int, first: bool = False) -> list[Press | WebRequest]:
        """What the simulated people do during the next `dt` seconds, given the robot's mode and lit buttons."""
        out: list[Press | WebRequest] = []
        if first or (queued < 8 and self._happens(dt, self.request_every_s)):
            n = int(self.rng.integers(1, 4))
            picks = self.rng.choice(len(self.exhibits), size=min(n, len(self.exhibits)), replace=False)
            items = []
            for k in picks:
                eid, nv = self.exhibits[int(k)]
                vp = int(self.rng.integers(0, nv)) if nv and self.rng.random() < 0.5 else None
                items.append({"exhibit": eid, "viewpoint": vp})
            out.append(WebRequest(str(self.rng.choice(NAMES)), items))
        # a visitor at the robot: starts a tour when idle, asks for more or moves on at an exhibit
        rate = self.button_every_s if mode == "idle" else self.button_every_s / 3
        if self._happens(dt, rate):
            choices = [c for c in (lit or ["red", "yellow", "green", "blue"])]
            if mode == "idle":
                choices = [c for c in choices if c in ("red", "yellow", "green")] or ["red"]
            out.append(Press(str(self.rng.choice(choices))))
        return out


async def run_demo(node: Any, base_url: str) -> None:
    """The demo driver (RHINO_DEMO): simulated visitors and web users, until cancelled."""
    s = node.settings
    policy = DemoPolicy(np.random.default_rng(s.seed + 1999),
                        [(e.id, len(e.viewpoints)) for e in node.museum.exhibits],
                        s.demo_request_every_s, s.demo_button_every_s)
    await asyncio.sleep(s.demo_start_s)
    first = True
    async with httpx.AsyncClient(base_url=base_url, timeout=5.0) as http:
        while True:
            mode = node.tasks.mode if node.tasks else "idle"
            lit = node.interaction.screen.lit if node.interaction and node.interaction.screen else []
            queued = len(node.tasks.schedule) if node.tasks else len(node.awaiting.requests)
            for act in policy.step(1.0, mode, list(lit), queued, first=first):
                if isinstance(act, WebRequest):
                    try:
                        await http.post("/api/requests", json={"user": act.user, "items": act.items})
                    except httpx.HTTPError as e:
                        log.warning("demo request failed: %s", e)
                elif isinstance(act, Press):
                    await node.publish("hw.buttons", ButtonPress(t=node.clock.now(), colour=act.colour,
                                                                 source="demo"))
            first = False
            await asyncio.sleep(1.0)
