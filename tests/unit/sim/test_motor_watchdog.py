"""The base firmware's watchdog in the simulator (§2): set-points expire when the driver process stops sending
them (the base service killed with SIGKILL mid-drive must not leave the robot driving into a wall), and never
while it keeps sending."""

from __future__ import annotations

import numpy as np

from compose.lockstep import Lockstep
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import MotorCommand, Truth
from shared.node import Node, on, periodic
from sim.node import MOTOR_TIMEOUT_S, SimNode, SimSettings


class Driver(Node):
    """Stands in for the base service: sends set-points every `every` s until `until` (then it is 'killed')."""

    name = "driver"

    def __init__(self, bus, clock, until: float, every: float = 0.25) -> None:
        super().__init__(bus, clock)
        self.until, self.every = until, every
        self.truths: list[Truth] = []

    @periodic(0.25)
    async def drive(self) -> None:
        if self.clock.now() < self.until:
            await self.publish("hw.motor", MotorCommand(t=self.clock.now(), v=0.3, w=0.0, source="base"))

    @on("sim.truth")
    def truth(self, msg: Truth) -> None:
        self.truths.append(msg)


async def _drive(until: float, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    driver = Driver(bus, clock, until)
    ls = Lockstep([SimNode(bus, clock, SimSettings(seed=3, visitors=0)), driver], bus, clock)
    await ls.start()
    await ls.run_for(seconds)
    await ls.stop()
    return np.array([tr.t for tr in driver.truths]), np.array([tr.v for tr in driver.truths])


async def test_set_points_expire_when_the_driver_stops_sending():
    t, v = await _drive(until=1.6, seconds=5.0)
    assert v[(t > 1.0) & (t < 1.5 + MOTOR_TIMEOUT_S)].min() > 0.25   # the last set-point holds for its timeout
    assert np.all(np.abs(v[t > 1.5 + MOTOR_TIMEOUT_S + 1.0]) < 0.01)   # then the motors stop by themselves


async def test_set_points_sent_on_time_keep_the_robot_driving():
    t, v = await _drive(until=10.0, seconds=4.0)
    assert v[t > 1.0].min() > 0.25
