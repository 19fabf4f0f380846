"""Clocks: the wall clock (optionally scaled) for services, the simulated clock for `rhino simulate` (DESIGN §7)."""

from __future__ import annotations

import asyncio
import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    def now(self) -> float:
        """Current time, s."""

    async def sleep_until(self, t: float) -> None:
        """Return once now() >= t."""

    async def sleep(self, dt: float) -> None:
        """Return after dt of this clock's time."""


class WallClock:
    """Real time, optionally scaled: with scale 2, one wall second is two clock seconds.

    Time starts at the Unix time of creation so that stamps read as dates; it is monotonic after that.
    With an `epoch` (a Unix time, the deployment's: RHINO_CLOCK_EPOCH, handed to every process by the
    supervisor) the clock reads epoch + (Unix time - epoch) * scale, so that scaled clocks of processes
    started at different moments agree (and a restarted process rejoins the same time line).
    """

    def __init__(self, scale: float = 1.0, start: float | None = None, epoch: float | None = None) -> None:
        if not scale > 0:
            raise ValueError(f"clock scale must be > 0, got {scale}")
        if start is not None and epoch is not None:
            raise ValueError("give a clock either a start or an epoch, not both")
        self.scale = float(scale)
        self._m0 = time.monotonic()
        if epoch is None:
            self._t0 = time.time() if start is None else float(start)
        else:
            # the monotonic instant of the epoch: now - (wall time since the epoch)
            self._t0 = float(epoch)
            self._m0 -= time.time() - self._t0

    def now(self) -> float:
        return self._t0 + (time.monotonic() - self._m0) * self.scale

    async def sleep_until(self, t: float) -> None:
        dt = t - self.now()
        if dt > 0:
            await asyncio.sleep(dt / self.scale)

    async def sleep(self, dt: float) -> None:
        if dt > 0:
            await asyncio.sleep(dt / self.scale)


class SimClock:
    """Simulated time that only moves when the lockstep runner advances it."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._changed: asyncio.Event | None = None

    def now(self) -> float:
        return self._t

    def advance_to(self, t: float) -> None:
        if t < self._t:
            raise ValueError(f"simulated time cannot go back from {self._t} to {t}")
        self._t = float(t)
        if self._changed is not None:
            self._changed.set()
            self._changed = None

    def advance(self, dt: float) -> None:
        self.advance_to(self._t + dt)

    async def sleep_until(self, t: float) -> None:
        while self._t < t:
            if self._changed is None:
                self._changed = asyncio.Event()
            await self._changed.wait()

    async def sleep(self, dt: float) -> None:
        await self.sleep_until(self._t + dt)
