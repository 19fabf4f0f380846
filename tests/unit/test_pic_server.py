"""pic_server's core (viewers' periods, pairing by instant, the bounded store, ETags) and the node with the
real sim in lockstep (pairs at the viewers' rate, the on-board image follows the robot)."""

from __future__ import annotations

import asyncio
import math

import pytest

from compose.lockstep import Lockstep
from services.pic_server.core import (
    DEFAULT_PERIOD,
    Frame,
    InvalidPeriod,
    InvalidViewer,
    Pairing,
    PairStore,
    PicError,
    Viewers,
    capture_due,
    etag_matches,
    etag_of,
)
from services.pic_server.node import PicServerNode, PicServerSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.messages import PanTiltCommand, PicViewer
from sim.node import SimNode, SimSettings


def frame(req: str, camera: str, t: float, data: bytes = b"\xff\xd8x") -> Frame:
    return Frame(req, camera, "cam" if camera == "scene" else "onboard", t, data, 320, 240)


def test_the_rate_is_the_fastest_recent_viewers_and_idle_without_any():
    v = Viewers(grace=1.0)
    assert v.period(0.0) is None
    assert v.touch("a", None, 0.0) == DEFAULT_PERIOD
    assert v.touch("b", 4.0, 0.0) == 4.0
    assert v.period(1.0) == 4.0
    assert v.period(9.5) == DEFAULT_PERIOD       # b lapsed after 2 x 4 s + 1 s unseen
    assert v.touch("a", None, 10.0) == DEFAULT_PERIOD   # keeps its own period
    assert v.period(10.0 + 31.5) is None         # a lapsed too: idle
    for bad in (0.5, 121, float("nan"), float("inf"), "5"):
        with pytest.raises(InvalidPeriod):
            v.touch("c", bad, 0.0)
    for bad in ("", "a b", "x" * 65, "<script>"):
        with pytest.raises(InvalidViewer):
            v.touch(bad, 5.0, 0.0)
    assert not v.leave("zz") and v.touch("z", 2.0, 50.0) and v.leave("z") and v.period(50.0) is None
    small = Viewers(max_viewers=3)
    for k in range(5):
        small.touch(f"v{k}", 10.0, float(k))
    assert sorted(small.active(5.0)) == ["v2", "v3", "v4"]      # bounded: the oldest are forgotten


def test_capture_due():
    assert not capture_due(10.0, None, None, None, 5.0)           # nobody watches
    assert capture_due(10.0, 15.0, None, None, 5.0)               # first picture at once
    assert not capture_due(10.0, 15.0, 0.0, None, 5.0)
    assert capture_due(15.0, 15.0, 0.0, None, 5.0)
    assert not capture_due(20.0, 1.0, 18.0, 18.0, 5.0)            # one request outstanding
    assert capture_due(23.5, 1.0, 18.0, 18.0, 5.0)                # unanswered too long: ask again


def test_pairs_need_both_cameras_at_one_instant():
    p = Pairing(max_age=10.0, max_pending=2)
    assert p.add(frame("p1", "onboard", 1.0), 1.0) is None
    pair = p.add(frame("p1", "scene", 1.0, b"\xff\xd8y"), 1.1)
    assert pair is not None and pair.id == "p1" and pair.t == 1.0
    assert pair.etags == (etag_of(b"\xff\xd8x"), etag_of(b"\xff\xd8y")) and pair.etags[0] != pair.etags[1]
    assert pair.frame("scene").jpeg == b"\xff\xd8y" and pair.meta()["scene"]["url"] == "/images/pairs/p1/scene.jpg"
    assert p.add(frame("p2", "onboard", 2.0), 2.0) is None
    assert p.add(frame("p2", "scene", 2.5), 2.5) is None and p.mismatched == 1   # not one instant
    p.add(frame("p3", "onboard", 3.0), 3.0)
    assert p.add(frame("p3", "scene", 3.0), 30.0) is None and p.dropped == 2     # too late: both dropped
    assert p.waiting == 0
    for k in range(4):
        p.add(frame(f"q{k}", "onboard", 40.0), 40.0)
    assert p.waiting == 2 and p.dropped == 4
    with pytest.raises(PicError):
        p.add(frame("p9", "rear", 1.0), 1.0)


def test_the_store_keeps_the_recent_pairs():
    s = PairStore(keep=3)
    p = Pairing()
    for k in range(5):
        p.add(frame(f"p{k}", "onboard", float(k)), float(k))
        s.add(p.add(frame(f"p{k}", "scene", float(k)), float(k)))
    assert len(s) == 3 and s.get("p1") is None and s.latest().id == "p4"
    assert [x.id for x in s.recent(2)] == ["p4", "p3"]


def test_etags():
    tag = etag_of(b"abc")
    assert tag.startswith('"') and tag.endswith('"') and len(tag) == 22
    assert etag_matches(tag, tag) and etag_matches(f'"x", W/{tag}', tag) and etag_matches("*", tag)
    assert not etag_matches(None, tag) and not etag_matches('"x"', tag)


def test_pairs_in_lockstep_follow_the_robot():
    async def run():
        clock = SimClock()
        bus = InMemoryBus(clock=clock)
        sim = SimNode(bus, clock, SimSettings(visitors=4, seed=2))
        pic = PicServerNode(bus, clock, PicServerSettings(tick=0.1, keep=10))
        ls = Lockstep([sim, pic], bus, clock)
        await ls.start()
        await ls.run_for(2.0)
        assert pic.counts["requests"] == 0 and len(pic.store) == 0     # idle: nobody watches
        pic.watch("alice", 2.0)
        pic.watch("bob", 5.0)
        await ls.run_for(5.05)                                          # pictures at 0, 2 and 4 s
        assert len(pic.store) == 3 and pic.counts["requests"] == 3
        pairs = pic.store.recent(10)[::-1]
        assert [round(b.t - a.t, 6) for a, b in zip(pairs, pairs[1:], strict=False)] == [2.0, 2.0]
        assert all(p.onboard.t == p.scene.t for p in pairs)
        assert all(p.onboard.jpeg[:2] == b"\xff\xd8" and p.scene.jpeg[:2] == b"\xff\xd8" for p in pairs)
        # the on-board picture changes when the robot turns (the world changes; the camera follows it)
        sim.world.kidnap(10.0, 10.0, 0.0)
        await ls.run_for(2.0)
        a = pic.store.latest()
        sim.world.kidnap(10.0, 10.0, math.pi / 2)
        await ls.run_for(2.0)
        b = pic.store.latest()
        assert a.id != b.id and a.onboard.jpeg != b.onboard.jpeg
        envs = await bus.read({"pic.pair": "0-0"})
        assert [e.msg.id for e in envs][-1] == b.id and envs[-1].msg.onboard_etag == b.etags[0]
        imgs = await bus.read({"pic.images": "0-0"})
        assert bytes(imgs[-1].msg.scene_jpeg) == b.scene.jpeg
        # the on-board camera looks where the pan-tilt head points (commanded on hw.pantilt.cmd, robot frame)
        await bus.publish("hw.pantilt.cmd", PanTiltCommand(t=clock.now(), pan=0.5, tilt=-0.1, source="interaction"))
        pic.watch("alice", 2.0)                        # alice still watches (else bob's 5 s would rule)
        await ls.run_for(2.0)
        frames = [e.msg for e in await bus.read({"hw.camera.frame": "0-0"}) if e.msg.camera == "onboard"]
        assert frames[-2].pose.theta == pytest.approx(math.pi / 2, abs=1e-3)
        assert frames[-1].pose.theta == pytest.approx(math.pi / 2 + 0.5, abs=1e-3) and frames[-1].tilt == -0.1
        await ls.stop()

    asyncio.run(run())


async def test_a_restarted_pic_server_knows_the_viewers_still_watching():
    """kill -9 and restart (a new node on the same bus): the viewers of the recent pic.viewer messages watch on."""
    clock = SimClock(start=100.0)
    bus = InMemoryBus(clock=clock)
    for t, viewer, period in ((60.0, "old", 5.0), (95.0, "left", 2.0), (96.0, "left", 0.0), (98.0, "web-1", 3.0)):
        await bus.publish("pic.viewer", PicViewer(t=t, viewer=viewer, period=period))
    node = PicServerNode(bus, clock, PicServerSettings(viewer_grace=5.0))
    await node.setup()
    # "old" was last seen 40 s ago (beyond 2 x 5 s + 5 s), "left" said it left; "web-1" watches every 3 s
    assert node.viewers.active(clock.now()) == {"web-1": 3.0}
    assert node.figures()["resumed_viewers"] == 1 and node.period() == 3.0
