"""The real navigation nodes in lockstep on a real Redis, paced to the wall clock, for the web tests:
sim (the robot's body, cameras, buttons and speaker included), base, laser, localize (from the home pose),
plan, colli (web speed, §5.2), interaction (the on-board buttons, screen and speech, §5.1) and tasks (the
web visitors' requests and the on-board tours, scheduled and driven to).

    python -m tests.browser.stack redis://127.0.0.1:port/db [speed]

Simulated time advances only when every node has handled its messages (compose/lockstep.py), so a
busy machine slows the robot down instead of starving one node; it never runs ahead of `speed` times
the wall clock, so the page sees the robot move as it would. Runs until terminated.
"""

from __future__ import annotations

import asyncio
import signal
import sys
import time

from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.colli.node import ColliNode, ColliSettings
from services.interaction.node import InteractionNode, InteractionSettings
from services.laser.node import LaserNode, LaserSettings
from services.localize.node import LocalizeNode, LocalizeSettings
from services.plan.node import PlanNode, PlanSettings
from services.tasks.node import TasksNode, TasksSettings
from shared.bus import RedisBus
from shared.clock import SimClock
from shared.museum import load_default_museum
from sim.node import SimNode, SimSettings


async def main(url: str, speed: float) -> None:
    home = list(load_default_museum().home)
    common = {"onboard_redis": url, "offboard_redis": url}
    bus = RedisBus(url)
    clock = SimClock(start=time.time())     # stamps read as dates, as from the wall clock of `rhino up`
    nodes = [SimNode(bus, clock, SimSettings(visitors=0, seed=5, **common)),
             BaseNode(bus, clock, BaseSettings(**common)),
             LaserNode(bus, clock, LaserSettings(**common)),
             # a coarser state grid than the default (0.15 m, 2°): it starts and tracks faster, and the page shows it
             LocalizeNode(bus, clock, LocalizeSettings(initial_pose=home, resolution=0.25, angular_resolution_deg=4.0,
                                                       **common)),
             PlanNode(bus, clock, PlanSettings(**common)),
             ColliNode(bus, clock, ColliSettings(mode="web", **common)),
             InteractionNode(bus, clock, InteractionSettings(**common)),
             TasksNode(bus, clock, TasksSettings(camera_stop_s=3.0, **common))]
    ls = Lockstep(nodes, bus, clock)
    await ls.start()
    print("stack ready", flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    loop.add_signal_handler(signal.SIGTERM, stop.set)
    loop.add_signal_handler(signal.SIGINT, stop.set)
    w0, s0 = time.monotonic(), clock.now()
    while not stop.is_set():
        await ls.run_for(0.05)
        ahead = (clock.now() - s0) / speed - (time.monotonic() - w0)
        await asyncio.sleep(max(0.0, ahead))
    await ls.stop()
    await bus.close()


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], float(sys.argv[2]) if len(sys.argv) > 2 else 1.0))
