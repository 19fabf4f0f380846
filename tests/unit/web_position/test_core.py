"""web_position's core: the live state's pieces, request validation, rate limits, frames, the forum."""

import math

import numpy as np
import pytest

from services.web_position.core import (
    Awaiting,
    Forum,
    Submitted,
    TokenBucket,
    clean_name,
    cov_ellipse,
    decimate_path,
    event_json,
    exhibit_index,
    parse_client_frame,
    queue_json,
    ticker_text,
    tour_request,
)
from services.web_position.kernels import rdp_keep
from shared.messages import PlanPath, RequestItem, ScheduledItem, TasksState
from shared.museum import load_default_museum
from shared.requests import InvalidRequest

MUSEUM = load_default_museum()
EXHIBITS = exhibit_index(MUSEUM)


def rdp_reference(p: np.ndarray, tol: float) -> np.ndarray:
    """Douglas-Peucker, recursive and obvious."""
    keep = np.zeros(len(p), bool)
    keep[0] = keep[-1] = True

    def seg(a: int, b: int) -> None:
        if b - a < 2:
            return
        d = p[b] - p[a]
        L2 = d @ d
        q = p[a + 1:b] - p[a]
        u = np.clip(q @ d / L2, 0, 1) if L2 > 0 else np.zeros(len(q))
        e = np.linalg.norm(q - u[:, None] * d, axis=1)
        i = int(np.argmax(e))
        if e[i] > tol:
            keep[a + 1 + i] = True
            seg(a, a + 1 + i)
            seg(a + 1 + i, b)

    seg(0, len(p) - 1)
    return keep


@pytest.mark.parametrize("seed", range(6))
def test_rdp_kernel_matches_the_reference(seed):
    rng = np.random.default_rng(seed)
    p = np.cumsum(rng.normal(0, 0.2, (int(rng.integers(3, 200)), 2)), axis=0)
    for tol in (0.0, 0.05, 0.3, 5.0):
        np.testing.assert_array_equal(rdp_keep(p, tol), rdp_reference(p, tol))


def test_rdp_edge_cases():
    assert rdp_keep(np.zeros((0, 2)), 0.1).tolist() == []
    assert rdp_keep(np.array([[0.0, 0.0], [1.0, 1.0]]), 0.1).tolist() == [True, True]
    # repeated points (zero-length chord) and a straight line: only the ends and the far point stay
    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    assert rdp_keep(p, 0.1).tolist() == [True, True, True]
    line = np.column_stack([np.linspace(0, 10, 50), np.zeros(50)])
    assert rdp_keep(line, 0.01).sum() == 2


def test_decimate_path_keeps_corners_and_bounds_the_size():
    # an L: 100 points along x then 100 along y; the corner must survive
    p = np.vstack([np.column_stack([np.linspace(0, 5, 100), np.zeros(100)]),
                   np.column_stack([np.full(100, 5.0), np.linspace(0, 5, 100)])])
    d = decimate_path(p)
    assert d[0] == [0.0, 0.0] and d[-1] == [5.0, 5.0] and [5.0, 0.0] in d and len(d) == 3
    wiggle = np.column_stack([np.linspace(0, 30, 2000), np.sin(np.linspace(0, 300, 2000))])
    d = decimate_path(wiggle, max_points=60)
    assert len(d) <= 60 and d[0] == [0.0, 0.0] and d[-1][0] == 30.0
    assert decimate_path(np.array([[np.nan, 1.0], [1.0, 1.0]])) == [[1.0, 1.0]]


def test_cov_ellipse_axes_and_angle():
    e = cov_ellipse(np.diag([0.04, 0.01, 0.0025]))
    assert e["a"] == pytest.approx(0.2) and e["b"] == pytest.approx(0.1) and e["sd_theta"] == pytest.approx(0.05)
    assert abs(math.sin(e["angle"])) < 1e-9                      # the long axis along x
    R = np.array([[math.cos(0.5), -math.sin(0.5)], [math.sin(0.5), math.cos(0.5)]])
    c = np.eye(3)
    c[:2, :2] = R @ np.diag([0.09, 0.01]) @ R.T
    e = cov_ellipse(c)
    assert e["a"] == pytest.approx(0.3) and e["b"] == pytest.approx(0.1)
    assert math.remainder(e["angle"] - 0.5, math.pi) == pytest.approx(0.0, abs=1e-4)
    assert cov_ellipse(np.full((3, 3), np.nan))["a"] == 0.0


def test_validation_is_the_one_of_tasks():
    body = {"user": "  Ada <b>L</b> ", "items": [{"exhibit": "9", "viewpoint": 8}, {"exhibit": "crew"},
                                                 {"exhibit": "9", "viewpoint": 8}]}
    msg = tour_request(body, "r1", 12.0, MUSEUM, idempotency_key="k")
    assert msg.user == "Ada <b>L</b>" and msg.origin == "web" and msg.kind == "add" and msg.t == 12.0
    assert [(i.exhibit, i.viewpoint) for i in msg.items] == [("9", 8), ("crew", None)]     # the same item once
    assert msg.idempotency_key == "k" and msg.source == "web_position"
    bad = [({"items": [{"exhibit": "99"}]}, "items[0].exhibit"),
           ({"items": [{"exhibit": "1", "viewpoint": 0}]}, "items[0].viewpoint"),
           ({"items": [{"exhibit": "9", "viewpoint": 9}]}, "items[0].viewpoint"),
           ({"items": []}, "items"), ({"items": "5"}, "items"), ({}, "items"),
           ({"user": "a\x07b", "items": [{"exhibit": "5"}]}, "user"),
           ({"user": "x" * 41, "items": [{"exhibit": "5"}]}, "user"),
           ({"items": [{"exhibit": "5"}], "admin": True}, "admin"), ([1], "body"),
           ({"items": [{"exhibit": "5"}], "idempotency_key": 5}, "idempotency_key")]
    for b, field in bad:
        with pytest.raises(InvalidRequest) as e:
            tour_request(b, "r", 0.0, MUSEUM)
        assert e.value.field == field and e.value.status == 422, b


def test_token_bucket_rate_burst_and_bounded_memory():
    b = TokenBucket(rate=0.5, burst=3, max_keys=100)
    assert [b.take("a", 0.0) for _ in range(3)] == [0.0, 0.0, 0.0]
    assert b.take("a", 0.0) == pytest.approx(2.0)      # one token per 2 s
    assert b.take("b", 0.0) == 0.0                     # another client is not affected
    assert b.take("a", 1.0) == pytest.approx(1.0)
    assert b.take("a", 2.0) == 0.0
    for i in range(1000):
        b.take(f"k{i}", 3.0)
    assert len(b._b) == 100 and b.refused == 2


def test_client_frames():
    assert parse_client_frame('{"type": "ping"}') == ("ok", {"type": "ping"})
    for bad in ["{", "[]", '{"type": "shutdown"}', b"\xff\xfe", None, '"ping"']:
        assert parse_client_frame(bad)[0] == "malformed"
    assert parse_client_frame("x" * 5000)[0] == "oversized"


def test_queue_awaits_until_tasks_lists_the_request():
    aw = Awaiting(ttl_unseen_s=20.0)
    aw.add(Submitted("r1", "Ada", [RequestItem(exhibit="5")], t=100.0))
    aw.add(Submitted("r2", "Bo", [RequestItem(exhibit="9", viewpoint=2)], t=100.0))
    q = queue_json(None, aw, EXHIBITS)
    assert [(w["name"], w["users"]) for w in q["waiting"]] == [("CFC-free refrigerator", ["Ada"]),
                                                               ("Transrapid maglev train model", ["Bo"])]
    ts = TasksState(t=101.0, mode="driving", schedule=[ScheduledItem(exhibit="5", users=["Ada"], request_ids=["r1"])])
    aw.reconcile(ts)
    q = queue_json(ts, aw, EXHIBITS)
    assert [s["name"] for s in q["schedule"]] == ["CFC-free refrigerator"]
    assert [w["request_ids"] for w in q["waiting"]] == [["r2"]]
    aw.reconcile(TasksState(t=130.0))             # never listed long after: refused or done
    assert not aw.requests


def test_ticker_and_event():
    ts = TasksState(t=1.0, mode="explaining", text="explaining exhibit 5", event="arrived",
                    current=ScheduledItem(exhibit="5"))
    ev = event_json(7, 2.0, ts, EXHIBITS)
    assert ev["type"] == "event" and ev["event"] == "arrived" and ev["current"]["name"] == "CFC-free refrigerator"
    assert ev["current"]["text"] == MUSEUM.exhibit("5").short_text and ev["ticker"] == "explaining exhibit 5"
    path = PlanPath(t=0, state="ok", points=np.zeros((2, 2)), label="exhibit 3")
    assert ticker_text(None, path) == "driving to exhibit 3" and ticker_text(None, None) == "waiting for visitors"
    arrived = PlanPath(t=0, state="arrived", points=np.zeros((0, 2)), label="exhibit 3")
    assert ticker_text(None, arrived) == "arrived at exhibit 3" and ticker_text(ts, arrived) == "explaining exhibit 5"


def test_forum_threads_and_names():
    f = Forum(limit=3)
    f.add({"post_id": "a", "parent": "", "text": "first", "t": 1})
    f.add({"post_id": "b", "parent": "a", "text": "re", "t": 2})
    f.add({"post_id": "c", "parent": "", "text": "second", "t": 3})
    th = f.threads()
    assert [p["post_id"] for p in th] == ["c", "a"] and [r["post_id"] for r in th[1]["replies"]] == ["b"]
    f.add({"post_id": "d", "parent": "", "text": "third", "t": 4})
    assert list(f.posts) == ["b", "c", "d"]
    assert clean_name("a\u0007b\n\n  c") == "ab c"
