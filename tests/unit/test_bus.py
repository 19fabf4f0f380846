"""One bus test suite for both transports: ordering, latest, blocking reads, consumer groups, trimming."""

import asyncio

import numpy as np
import pytest

from shared.bus import FIELD, START, BusError, InMemoryBus, RedisBus
from shared.messages import LaserScan, Pose, VelocityCommand


@pytest.fixture(params=["memory", "redis"])
async def make_bus(request):
    """A factory so a test can make a second bus on the same store (a 'restarted' process)."""
    made = []
    if request.param == "memory":
        shared = InMemoryBus()
        factory = lambda: shared  # one process: the same in-memory store
    else:
        url = request.getfixturevalue("redis_url")
        factory = lambda: RedisBus(url)

    def make():
        b = factory()
        made.append(b)
        return b

    yield make
    for b in made:
        await b.close()


def cmd(i: int) -> VelocityCommand:
    return VelocityCommand(t=float(i), seq=i, v=0.01 * i, w=0.0)


async def test_publish_read_in_order(make_bus):
    bus = make_bus()
    ids = [await bus.publish("base.cmd", cmd(i)) for i in range(20)]
    envs = await bus.read({"base.cmd": START})
    assert [e.id for e in envs] == ids
    assert [e.msg.seq for e in envs] == list(range(20))
    assert isinstance(envs[0].msg, VelocityCommand)
    later = await bus.read({"base.cmd": ids[14]})
    assert [e.msg.seq for e in later] == [15, 16, 17, 18, 19]
    assert await bus.read({"base.cmd": ids[-1]}) == []


async def test_read_many_topics_is_ordered_across_topics(make_bus):
    # Redis ids are per-stream milliseconds, so across topics order holds to the millisecond
    bus = make_bus()
    order = []
    for i in range(6):
        topic = "base.cmd" if i % 2 else "odd.topic"
        await bus.publish(topic, cmd(i) if topic == "base.cmd" else {"i": i})
        order.append(i)
        await asyncio.sleep(0.003)
    envs = await bus.read({"base.cmd": START, "odd.topic": START})
    got = [e.msg.seq if e.topic == "base.cmd" else e.msg["i"] for e in envs]
    assert got == order


async def test_latest_and_last_id(make_bus):
    bus = make_bus()
    assert await bus.latest("base.cmd") is None
    assert await bus.last_id("base.cmd") == START
    for i in range(5):
        last = await bus.publish("base.cmd", cmd(i))
    env = await bus.latest("base.cmd")
    assert env.msg.seq == 4 and env.id == last
    assert await bus.last_id("base.cmd") == last


async def test_arrays_travel_exactly(make_bus):
    bus = make_bus()
    ranges = np.random.default_rng(3).uniform(0, 10, 360).astype(np.float32)
    scan = LaserScan(t=1.5, ranges=ranges, angle_min=-1.56, angle_increment=0.0174, range_min=0.05,
                     range_max=10.0, odom=Pose(x=1, y=2, theta=3))
    await bus.publish("laser.scan", scan)
    got = (await bus.latest("laser.scan")).msg
    assert got.ranges.dtype == np.float32 and np.array_equal(got.ranges, ranges)
    assert got.odom.theta == 3


async def test_wrong_schema_is_refused_at_publish(make_bus):
    bus = make_bus()
    with pytest.raises(TypeError):
        await bus.publish("laser.scan", cmd(1))
    with pytest.raises(ValueError):
        await bus.publish("base.cmd", {"t": 0.0, "v": "fast", "w": 0.0})


async def test_blocking_read_wakes_on_publish(make_bus):
    bus = make_bus()
    writer = make_bus()
    since = await bus.last_id("base.cmd")

    async def later():
        await asyncio.sleep(0.1)
        await writer.publish("base.cmd", cmd(7))

    task = asyncio.create_task(later())
    t0 = asyncio.get_running_loop().time()
    envs = await bus.read({"base.cmd": since}, block=5.0)
    waited = asyncio.get_running_loop().time() - t0
    await task
    assert [e.msg.seq for e in envs] == [7]
    assert 0.05 < waited < 4.0


async def test_blocking_read_times_out_empty(make_bus):
    bus = make_bus()
    since = await bus.last_id("base.cmd")
    assert await bus.read({"base.cmd": since}, block=0.05) == []


async def test_malformed_entries_are_skipped_and_counted(make_bus):
    bus = make_bus()
    await bus.publish("base.cmd", cmd(1))
    await bus.publish_raw("base.cmd", {FIELD: b"\xc1 not msgpack"})
    await bus.publish_raw("base.cmd", {b"other": b"x"})
    from shared import codec

    await bus.publish_raw("base.cmd", {FIELD: codec.encode({"t": 0, "v": "x", "w": 0})})
    await bus.publish("base.cmd", cmd(2))
    envs = await bus.read({"base.cmd": START})
    assert [e.ok for e in envs] == [True, False, False, False, True]
    assert [e.msg.seq for e in envs if e.ok] == [1, 2]
    assert bus.malformed == 3
    assert (await bus.latest("base.cmd")).msg.seq == 2
    await bus.publish_raw("base.cmd", {FIELD: b"\xc1"})
    assert (await bus.latest("base.cmd")).msg.seq == 2   # latest skips a malformed newest entry


async def test_consumer_group_redelivers_unacked_after_restart(make_bus):
    bus = make_bus()
    await bus.create_group("test.work", "tasks")
    await bus.create_group("test.work", "tasks")  # idempotent
    for i in range(3):
        await bus.enqueue("test.work", {"tour": i})
    got = await bus.consume("test.work", "tasks", "worker-1", count=10)
    assert [e.msg["tour"] for e in got] == [0, 1, 2]
    assert await bus.ack("test.work", "tasks", got[0].id) == 1
    assert await bus.pending("test.work", "tasks") == 2
    # the worker dies; a new process with the same consumer name gets what it had not acknowledged
    restarted = make_bus()
    again = await restarted.consume("test.work", "tasks", "worker-1", count=10)
    assert [e.msg["tour"] for e in again] == [1, 2]
    await restarted.ack("test.work", "tasks", *[e.id for e in again])
    assert await restarted.pending("test.work", "tasks") == 0
    assert await restarted.consume("test.work", "tasks", "worker-1") == []
    await bus.enqueue("test.work", {"tour": 9})
    nxt = await restarted.consume("test.work", "tasks", "worker-1", block=1.0)
    assert [e.msg["tour"] for e in nxt] == [9]


async def test_two_groups_each_get_everything(make_bus):
    bus = make_bus()
    await bus.create_group("q", "a")
    await bus.create_group("q", "b")
    await bus.enqueue("q", {"n": 1})
    a = await bus.consume("q", "a", "x")
    b = await bus.consume("q", "b", "y")
    assert [e.msg["n"] for e in a] == [1] and [e.msg["n"] for e in b] == [1]


async def test_claim_stale_moves_pending_to_another_consumer(make_bus):
    bus = make_bus()
    await bus.create_group("q", "g")
    await bus.enqueue("q", {"n": 1})
    await bus.consume("q", "g", "dead-worker")
    claimed = await bus.claim_stale("q", "g", "live-worker", min_idle=0.0)
    assert [e.msg["n"] for e in claimed] == [1]
    assert [e.msg["n"] for e in await bus.consume("q", "g", "live-worker")] == [1]


async def test_malformed_work_goes_to_dead_letter_not_lost(make_bus):
    bus = make_bus()
    await bus.create_group("q", "g")
    await bus.publish_raw("q", {FIELD: b"\xc1"})
    await bus.enqueue("q", {"n": 2})
    got = await bus.consume("q", "g", "w")
    assert [e.msg["n"] for e in got] == [2]
    assert await bus.length("q.dead") == 1
    await bus.ack("q", "g", got[0].id)
    assert await bus.pending("q", "g") == 0


async def test_consume_without_group_is_a_clear_error(make_bus):
    bus = make_bus()
    with pytest.raises(BusError, match="create_group"):
        await bus.consume("nogroup.q", "g", "w")


async def test_trimming_bounds_length(make_bus):
    bus = make_bus()
    for i in range(400):
        await bus.publish("base.cmd", cmd(i), maxlen=10)
    n = await bus.length("base.cmd")
    # Redis trims approximately (MAXLEN ~, whole nodes of ~100 entries), in memory exactly
    assert 10 <= n <= 200
    removed = await bus.trim("base.cmd", 5)
    assert await bus.length("base.cmd") == 5 and removed == n - 5
    envs = await bus.read({"base.cmd": START})
    assert [e.msg.seq for e in envs] == [395, 396, 397, 398, 399]


async def test_inmemory_is_deterministic():
    async def run():
        bus = InMemoryBus()
        ids = []
        for i in range(5):
            ids.append(await bus.publish("base.cmd", cmd(i)))
            ids.append(await bus.publish("x", {"i": i}))
        return ids, [(e.topic, e.id) for e in await bus.read({"base.cmd": START, "x": START})]

    assert await run() == await run()
