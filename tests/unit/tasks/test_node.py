"""The tasks node on the in-memory bus: requests acknowledged only once journalled, the journal read back by
a new node (a restart), malformed monitoring input skipped, tasks.state on change and every second."""

from __future__ import annotations

import numpy as np
import pytest

from services.tasks.node import BUTTONS, GROUP, JOURNAL, REQUESTS, TasksNode, TasksSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import Belief, Pose, TourRequest


def make(bus, clock) -> TasksNode:
    return TasksNode(bus, clock, TasksSettings(distance_wait_s=0.5, camera_stop_s=0.0))


async def step_for(node: TasksNode, clock: SimClock, seconds: float, dt: float = 0.25) -> None:
    t_end = clock.now() + seconds
    while clock.now() < t_end:
        clock.advance_to(clock.now() + dt)
        await node.step()


async def test_requests_are_acknowledged_after_the_journal_and_survive_a_restart():
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    node = make(bus, clock)
    await node.start_lockstep()
    await bus.enqueue(REQUESTS, TourRequest(t=0.0, request_id="r1", user="ada", items=[{"exhibit": "1"},
                                                                                          {"exhibit": "12"}]))
    await bus.enqueue(REQUESTS, TourRequest(t=0.0, request_id="bad", user="eve", items=[{"exhibit": "99"}]))
    await step_for(node, clock, 0.25)
    assert await bus.pending(REQUESTS, GROUP) == 0
    journal = (await bus.latest(JOURNAL)).msg
    assert [r["id"] for r in journal["queue"]["records"]] == ["r1"]       # the bad one refused, not stored
    assert node.results["bad"]["field"] == "items[0].exhibit"
    await step_for(node, clock, 3.0)                                     # straight lines after 0.5 s
    assert node.control.current is not None and node.control.current.action == ("drive", "1")
    # A new node on the same bus (the restarted service) takes up the drive to 1.
    again = make(bus, clock)
    await again.start_lockstep()
    assert again.counts["restored"] == 1
    assert again.control.current.action == ("drive", "1") and again.control.queue.pending() == ["1", "12"]
    since = await bus.last_id("plan.goal")
    await step_for(again, clock, 0.5)
    goals = [e.msg for e in await bus.read({"plan.goal": since})]
    assert goals and goals[0].label.endswith("-1") and goals[0].label != node.control.current.label


async def test_malformed_beliefs_are_skipped_and_state_is_published_every_second():
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    node = make(bus, clock)
    await node.start_lockstep()
    bad = Belief(t=0.0, pose=Pose(x=float("nan"), y=0.0, theta=0.0), mean=Pose(x=0.0, y=0.0, theta=0.0),
                 cov=np.eye(3), entropy=1.0, updated_cells=0, hypotheses=np.zeros((0, 4)))
    await bus.publish("localize.belief", bad)
    await step_for(node, clock, 3.0)
    assert node.counts["malformed"] == 1 and node.pose is None
    states = await bus.read({"tasks.state": "0-0"})
    assert 3 <= len(states) <= 5 and all(e.msg.mode == "idle" for e in states)
    assert await bus.pending(BUTTONS, GROUP) == 0


async def test_a_retry_under_a_known_idempotency_key_is_found_by_its_id_after_a_restart():
    """Issue 18: web_position restarted between enqueueing a request and answering it, so the client's retry
    under the same Idempotency-Key got a new request id; tasks deduplicated it onto the first request. That id
    is the one the client holds: it must still find the request after tasks restarts (kill -9)."""
    from services.tasks.app import _record
    from shared.errors import NotFound

    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    node = make(bus, clock)
    await node.start_lockstep()
    await bus.enqueue(REQUESTS, TourRequest(t=0.0, request_id="first", user="ada", items=[{"exhibit": "5"}],
                                            idempotency_key="k-1", source="web_position"))
    await step_for(node, clock, 0.25)
    await bus.enqueue(REQUESTS, TourRequest(t=0.5, request_id="retry", user="ada", items=[{"exhibit": "5"}],
                                            idempotency_key="k-1", source="web_position"))
    await step_for(node, clock, 0.25)
    assert await bus.pending(REQUESTS, GROUP) == 0                          # acknowledged: journalled first
    assert node.results["retry"]["duplicate"] and _record(node, "retry")["id"] == "first"
    again = make(bus, clock)                                                # the restarted tasks
    await again.start_lockstep()
    assert again.results == {} and again.counts["restored"] == 1
    rec = _record(again, "retry")
    assert rec["id"] == "first" and [i["exhibit"] for i in rec["items"]] == ["5"]
    assert [r.id for r in again.control.queue.records.values()] == ["first"]   # queued once
    with pytest.raises(NotFound):
        _record(again, "never-sent")                                        # an unknown id stays a 404


async def test_a_slow_golex_step_does_not_hold_up_the_event_loop():
    """Issue 18: the cycle and the HTTP answers share one event loop; in real time GOLEX's step (GOLOG's
    search with a long queue) runs in a worker thread. A step that takes 0.6 s of CPU here leaves the loop
    answering within a few ms (it blocked the loop for the whole 0.6 s before)."""
    import asyncio
    import time

    from shared.clock import WallClock

    bus = InMemoryBus()
    node = TasksNode(bus, WallClock(), TasksSettings(period=0.05))
    real_step = node.control.step
    entered = asyncio.Event()
    loop = asyncio.get_running_loop()

    def slow_step(now, inputs):
        loop.call_soon_threadsafe(entered.set)
        t_end = time.perf_counter() + 0.6
        while time.perf_counter() < t_end:         # CPU work, as GOLOG's search is
            sum(range(200))
        return real_step(now, inputs)

    node.control.step = slow_step
    await node.start()
    try:
        await asyncio.wait_for(entered.wait(), 5.0)
        worst = 0.0
        for _ in range(20):                          # the loop goes on while the step runs
            t0 = loop.time()
            await asyncio.sleep(0.01)
            worst = max(worst, loop.time() - t0 - 0.01)
        assert worst < 0.3
    finally:
        await node.stop()
