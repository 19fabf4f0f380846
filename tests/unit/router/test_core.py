"""The emulated radio link (§2) in simulated time: bandwidth, latency, priorities, newest-only state,
decimation, and work topics that cross in order, once, across outages and losses."""

from __future__ import annotations

import math

import pytest

from services.router.core import CLASSES, LinkError, LinkParams, RadioLink, TopicPolicy

UP = "to_offboard"
DOWN = "to_onboard"


def drive(link: RadioLink, offers: list[tuple[float, str, str, bytes]], until: float, dt: float = 0.001):
    """Offer each (t, direction, topic, data) at its time, collect every dt; returns the deliveries."""
    offers = sorted(offers, key=lambda o: o[0])
    out, i, n = [], 0, 0
    steps = int(round(until / dt))
    for k in range(steps + 1):
        t = k * dt
        while i < len(offers) and offers[i][0] <= t + 1e-12:
            _, d, topic, data = offers[i]
            n += 1
            link.offer(d, topic, str(n), data, offers[i][0], t)
            i += 1
        out += link.collect(t)
    return out


def test_one_message_takes_its_send_time_plus_latency():
    link = RadioLink(LinkParams(bandwidth_bps=1e6, latency_s=0.02, overhead_bytes=0))
    link.offer(UP, "odom", "1-0", b"x" * 1250, 0.0, 0.0)      # 10 000 bits at 1 Mbit/s: 10 ms
    assert link.next_event() == pytest.approx(0.03)            # sent by 0.01, then 20 ms on the way
    assert link.collect(0.0299) == []
    assert link.next_event() == pytest.approx(0.03)
    (p,) = link.collect(0.03)
    assert p.data == b"x" * 1250 and p.arrive_at == pytest.approx(0.03)
    assert link.figures(0.03)["topics"][UP]["odom"]["age_s"] == pytest.approx(0.03)


@pytest.mark.parametrize("bandwidth", [256e3, 2e6])
def test_throughput_is_the_set_bandwidth_within_ten_percent(bandwidth):
    """A link kept busy by 1 kB messages carries the set bandwidth (payload and framing) and no more."""
    pol = {"map.update": TopicPolicy("reliable", 2, max_queue=10**6)}
    link = RadioLink(LinkParams(bandwidth_bps=bandwidth, latency_s=0.0), pol)
    rate = 2.0 * bandwidth / 8 / 1000                          # offered: twice what fits
    offers = [(k / rate, UP, "map.update", bytes(1000)) for k in range(int(rate * 10))]
    got = drive(link, offers, 10.0, dt=0.005)
    carried = sum(len(p.data) + link.params.overhead_bytes for p in got) * 8 / 10.0
    assert abs(carried - bandwidth) / bandwidth < 0.10
    assert carried <= bandwidth * 1.0001
    assert link.figures(10.0)["utilisation"] > 0.99


def test_priority_classes_under_saturation_safety_and_pose_first_images_last():
    pols = {"base.state": TopicPolicy("reliable", 0), "localize.belief": TopicPolicy("reliable", 1),
            "plan.path": TopicPolicy("reliable", 2), "laser.scan": TopicPolicy("reliable", 4),
            "pic.image": TopicPolicy("reliable", 6)}
    link = RadioLink(LinkParams(bandwidth_bps=1e5, latency_s=0.01), pols)
    order = ["pic.image", "laser.scan", "plan.path", "localize.belief", "base.state"]
    offers = [(0.0, UP if k % 2 else DOWN, topic, bytes(500)) for k in range(10) for topic in order]
    got = drive(link, offers, 5.0)
    assert len(got) == 50
    # the first image was already being sent when the rest came; after it, strictly by class
    assert got[0].topic == "pic.image"
    ranks = [order[::-1].index(p.topic) for p in got[1:]]
    assert ranks == sorted(ranks)
    assert [p.topic for p in got[-9:]] == ["pic.image"] * 9


def test_state_topics_keep_only_the_newest_while_the_link_is_down():
    link = RadioLink(LinkParams(outages=((1.0, 31.0),)), {"localize.belief": CLASSES["pose"]})
    offers = [(0.5 + 0.1 * k, DOWN, "localize.belief", k.to_bytes(4, "little")) for k in range(300)]
    got = drive(link, offers, 32.0, dt=0.01)
    during = [p for p in got if 1.0 <= p.arrive_at < 31.0]
    assert during == []
    after = [p for p in got if 31.0 <= p.arrive_at < 31.05]
    # exactly one message crosses when the link returns: the newest of those that waited
    assert len(after) == 1 and int.from_bytes(after[0].data, "little") == 305 - 6
    f = link.figures(32.0)["topics"][DOWN]["localize.belief"]
    assert f["drops"]["superseded"] > 250 and f["queue"] == 0


def test_scans_are_decimated_when_saturated_and_diagnostics_always():
    pols = {"map.update": TopicPolicy("reliable", 2, max_queue=10**6), "laser.scan": CLASSES["scan"],
            "colli.state": CLASSES["diagnostic"]}
    link = RadioLink(LinkParams(bandwidth_bps=2e5), pols)
    heavy = [(k * 0.01, UP, "map.update", bytes(500)) for k in range(500)]      # 400 kbit/s offered
    scans = [(k * 0.1 + 0.005, UP, "laser.scan", bytes(200)) for k in range(50)]
    diag = [(k * 0.25 + 0.003, UP, "colli.state", bytes(200)) for k in range(20)]
    drive(link, heavy + scans + diag, 5.0)
    f = link.figures(5.0)["topics"][UP]
    assert f["laser.scan"]["drops"]["decimated"] >= 30
    assert f["colli.state"]["offered"] == 20 and f["colli.state"]["drops"]["decimated"] == 15   # 1 Hz of 4 Hz


def test_work_topics_cross_in_order_exactly_once_across_an_outage_and_losses():
    pols = {"tasks.request": CLASSES["work"], "odom": CLASSES["pose"], "laser.scan": CLASSES["scan"]}
    link = RadioLink(LinkParams(bandwidth_bps=5e5, loss=0.3, outages=((2.0, 32.0),)), pols, seed=4)
    work = [(0.05 + 0.3 * k, UP, "tasks.request", b"req%03d" % k) for k in range(110)]      # until 33 s
    noise = [(0.02 * k, UP, "odom", bytes(100)) for k in range(2000)] + \
            [(0.1 * k, UP, "laser.scan", bytes(3000)) for k in range(400)]
    got = drive(link, work + noise, 40.0, dt=0.005)
    req = [p.data for p in got if p.topic == "tasks.request"]
    assert req == [b"req%03d" % k for k in range(110)]
    assert not [p for p in got if 2.0 + 0.02 < p.arrive_at < 32.0]       # in flight before it may land
    f = link.figures(40.0)["topics"][UP]
    assert f["tasks.request"]["resent"] > 10 and f["tasks.request"]["drops"]["lost"] == 0
    assert f["odom"]["drops"]["lost"] > 0


def test_commanded_outage_cuts_the_packet_being_sent_and_ends_when_stopped():
    link = RadioLink(LinkParams(bandwidth_bps=1e4, latency_s=0.0, overhead_bytes=0),
                     {"hw.buttons": CLASSES["work"], "odom": CLASSES["pose"]})
    link.offer(UP, "odom", "1-0", bytes(100), 0.0, 0.0)         # 80 ms to send
    link.offer(UP, "hw.buttons", "2-0", b"press", 0.0, 0.0)
    link.start_outage(0.04)
    assert not link.is_up(0.05) and link.down_until(0.05) == math.inf
    assert link.collect(10.0) == []
    link.stop_outage(10.0)
    got = link.collect(11.0)
    assert [p.topic for p in got] == ["hw.buttons"]
    assert link.figures(11.0)["topics"][UP]["odom"]["drops"]["lost"] == 1


def test_random_outages_are_seeded():
    def downs(seed):
        link = RadioLink(LinkParams(outage_rate_per_h=60, outage_mean_s=5), seed=seed)
        return [link.is_up(t * 0.5) for t in range(2400)]

    a, b, c = downs(1), downs(1), downs(2)
    assert a == b and a != c
    assert 0.75 < sum(a) / len(a) < 0.99                        # about 1 outage of 5 s per minute


@pytest.mark.parametrize("bad", [{"bandwidth_bps": -1}, {"bandwidth_bps": 1e12}, {"latency_s": -0.1},
                                 {"loss": 1.0}, {"jitter_s": float("nan")}, {"outages": ((5.0, 1.0),)}])
def test_absurd_parameters_are_refused_naming_the_field(bad):
    with pytest.raises(LinkError) as e:
        LinkParams(**bad)
    assert str(e.value).startswith(next(iter(bad)))
    link = RadioLink()
    if "outages" not in bad:
        with pytest.raises(LinkError):
            link.configure(**bad)
        assert link.params == LinkParams()


def test_a_big_message_goes_in_frames_and_does_not_hold_up_the_pose():
    link = RadioLink(LinkParams(bandwidth_bps=256e3, latency_s=0.02), {"pic.image": CLASSES["image"],
                                                                        "localize.belief": CLASSES["pose"]})
    link.offer(DOWN, "pic.image", "1-0", bytes(64_000), 0.0, 0.0)           # 2 s on the air
    link.offer(DOWN, "localize.belief", "2-0", bytes(400), 0.1, 0.1)
    got = []
    for k in range(300):
        got += link.collect(k * 0.01)
    arrived = {p.topic: p.arrive_at for p in got}
    frame = 1500 * 8 / 256e3
    assert arrived["localize.belief"] < 0.1 + frame + (464 * 8 / 256e3) + 0.02 + 1e-9
    assert arrived["pic.image"] == pytest.approx((64_064 + 464) * 8 / 256e3 + 0.02, abs=1e-6)
