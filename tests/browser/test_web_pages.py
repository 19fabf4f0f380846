"""The web interface in a real browser (Debian's Chromium) against web_position and the real navigation nodes
(sim, base, laser, localize, plan, colli, interaction, tasks in lockstep on a real Redis, paced to the wall
clock; §5.2).

pic_server runs beside them (its own process) and the simulator's cameras answer it. Nothing is injected:
where the robot is, where it goes, what the ticker says and what the kiosk shows come from the real nodes
(tasks schedules the requests the page makes and runs the tour its buttons start; interaction shows it).
Screenshots of every page go to var/artifacts/screenshots/."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
import redis

from compose.redis_server import free_port
from compose.supervisor import PUBLIC_WS_ARGS
from shared import codec
from shared.bus import FIELD
from shared.messages import schema_for
from shared.museum import load_default_museum, museum_to_json
from tests.contract.probe import Probe

ROOT = Path(__file__).resolve().parents[2]
SHOTS = ROOT / "var" / "artifacts" / "screenshots"
MUSEUM = load_default_museum()
WORLD = museum_to_json(MUSEUM)
TOKEN = "browser-test-token-91c3"


def latest(probe: Probe, topic: str):
    """The newest message on a topic (one entry read, not the stream)."""
    rows = probe.r.xrevrange(topic, count=1)
    assert rows, f"nothing on {topic}"
    return schema_for(topic).model_validate(codec.decode(rows[0][1][FIELD]))


def _wait_http(url: str, proc: subprocess.Popen, log: Path, timeout: float = 90) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if httpx.get(url, timeout=0.5).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        if proc.poll() is not None:
            raise RuntimeError(log.read_text()[-3000:])
        time.sleep(0.1)
    raise RuntimeError(f"{url} not healthy: {log.read_text()[-2000:]}")


@pytest.fixture(scope="module")
def site(redis_server_url, tmp_path_factory):
    """web_position and the navigation stack on a fresh Redis database; yields (base URL, probe)."""
    url = f"{redis_server_url}/12"
    r = redis.Redis.from_url(url)
    r.flushdb()
    r.close()
    tmp = tmp_path_factory.mktemp("web_site")
    env = dict(os.environ, RHINO_ONBOARD_REDIS=url, RHINO_OFFBOARD_REDIS=url, PYTHONPATH=str(ROOT),
               RHINO_OPERATOR_TOKEN=TOKEN, RHINO_VAR_DIR=str(tmp), RHINO_WEB_POSITION_REQUEST_BURST="20")
    env.pop("RHINO_DEMO", None)
    stack_log = tmp / "stack.log"
    stack = subprocess.Popen([sys.executable, "-m", "tests.browser.stack", url, "1.0"], cwd=ROOT, env=env,
                             stdout=open(stack_log, "wb"), stderr=subprocess.STDOUT)
    pic_port = free_port()
    pic_log = tmp / "pic.log"
    pic = subprocess.Popen([sys.executable, "-m", "uvicorn", "services.pic_server.app:app", "--host", "127.0.0.1",
                            "--port", str(pic_port), "--log-level", "warning"], cwd=ROOT,
                           env={**env, "RHINO_PIC_SERVER_REQUEST_TIMEOUT": "60"}, stdout=open(pic_log, "wb"),
                           stderr=subprocess.STDOUT)
    env["RHINO_WEB_POSITION_PIC_SERVER_URL"] = f"http://127.0.0.1:{pic_port}"
    port = free_port()
    web_log = tmp / "web.log"
    web = subprocess.Popen([sys.executable, "-m", "uvicorn", "services.web_position.app:app", "--host", "127.0.0.1",
                            "--port", str(port), "--log-level", "warning", *PUBLIC_WS_ARGS], cwd=ROOT, env=env,
                           stdout=open(web_log, "wb"), stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    probe = Probe(url)
    try:
        _wait_http(base + "/health", web, web_log)
        _wait_http(f"http://127.0.0.1:{pic_port}/health", pic, pic_log)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not probe.read("localize.belief"):
            assert stack.poll() is None, stack_log.read_text()[-3000:]
            time.sleep(0.2)
        yield base, probe
    finally:
        probe.close()
        for p in (web, pic, stack):
            p.terminate()
        for p in (web, pic, stack):
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.fixture
def page(browser):
    pg = browser.new_page(viewport={"width": 1200, "height": 900})
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    yield pg
    pg.close()
    assert errors == []


def shot(pg, name: str) -> None:
    SHOTS.mkdir(parents=True, exist_ok=True)
    pg.screenshot(path=str(SHOTS / f"{name}.png"), full_page=True)


def canvas_point(pg, x: float, y: float) -> tuple[float, float]:
    """The page coordinates of world point (x, y) on the map canvas (the map's own transform)."""
    box = pg.locator("#map").bounding_box()
    x0, y0, x1, y1 = WORLD["bounds"]
    s = box["width"] / (x1 - x0 + 1)
    return box["x"] + (x - (x0 - 0.5)) * s, box["y"] + ((y1 + 0.5) - y) * s


def open_main(pg, base: str) -> None:
    pg.goto(base + "/")
    pg.wait_for_function("() => document.getElementById('map').dataset.robotX !== undefined",
                         timeout=20000)


def test_kiosk_buttons_start_a_tour_that_the_real_task_control_runs(site, page):
    """First, while the robot waits at home: Tour 1 pressed on the kiosk page reaches the real interaction and
    tasks (hw.buttons -> interaction.buttons), which start the museum file's tour 1; the robot drives toward its
    first exhibit, the page shows the robot's own screen, lamps and speech; "blue" on the page ends the tour."""
    base, probe = site
    page.goto(base + "/kiosk.html")
    page.wait_for_function("() => document.getElementById('link').textContent === 'live'", timeout=10000)
    # idle: the tour and help buttons lit, as interaction shows what tasks asks for
    page.wait_for_function("() => document.getElementById('btn-red').classList.contains('lit')", timeout=30000)
    shot(page, "kiosk")
    first = MUSEUM.exhibit(MUSEUM.tours["tour1"][0])
    start = latest(probe, "localize.belief").pose
    d0 = math.hypot(start.x - first.approach[0], start.y - first.approach[1])
    since = {t: probe.last_id(t) for t in ("hw.buttons", "tasks.state")}
    page.click("#btn-red")
    press = probe.wait_for("hw.buttons", since=since["hw.buttons"])
    assert press.colour == "red" and press.source == "kiosk"
    st = probe.wait_for("tasks.state", lambda m: m.tour == "tour1", since=since["tasks.state"], timeout=30)
    assert st.mode != "idle" and st.source == "tasks"
    # the robot (as localized) drives toward the tour's first exhibit
    deadline = time.monotonic() + 60
    d = d0
    while time.monotonic() < deadline and d > d0 - 1.5:
        p = latest(probe, "localize.belief").pose
        d = math.hypot(p.x - first.approach[0], p.y - first.approach[1])
        time.sleep(0.2)
    assert d <= d0 - 1.5, (d0, d)
    assert latest(probe, "tasks.state").tour == "tour1"
    # what the robot shows and says is on the page: its screen title, lamps and (at the exhibit) the speech
    page.wait_for_function("(t) => document.getElementById('caption').textContent === t", arg=first.short_text,
                           timeout=60000)
    page.wait_for_function("(t) => document.getElementById('screen-title').textContent === t", arg=first.name,
                           timeout=10000)
    assert page.text_content("#screen-text") == first.short_text
    assert "lit" in page.get_attribute("#btn-blue", "class")          # "move on", as the robot's lamps say
    assert latest(probe, "interaction.state").screen.title == first.name
    shot(page, "kiosk_tour")
    # "blue" on the page: the visitors end the tour (§5.1), and tasks says so
    since = probe.last_id("tasks.state")
    page.click("#btn-blue")
    assert probe.wait_for("tasks.state", lambda m: m.tour == "", since=since, timeout=30).source == "tasks"


def test_click_an_exhibit_queues_it_with_the_name(site, page):
    base, probe = site
    open_main(page, base)
    since = probe.last_id("tasks.request")
    page.fill("#name", "<b>Ada</b>")
    ex = MUSEUM.exhibit("5")
    page.mouse.click(*canvas_point(page, *ex.position))
    assert page.is_checked("#ex-5")
    page.click("#select")
    page.wait_for_function("() => document.getElementById('queue').textContent.includes('CFC-free refrigerator')",
                           timeout=10000)
    row = page.text_content("#queue li")
    assert "CFC-free refrigerator" in row and "<b>Ada</b>" in row          # the name as text, not markup
    assert page.locator("#queue b").count() == 0
    msg = probe.wait_for("tasks.request", since=since)
    assert msg.user == "<b>Ada</b>" and [(i.exhibit, i.viewpoint) for i in msg.items] == [("5", None)]
    shot(page, "main")


def test_marker_follows_the_belief_while_driving_and_the_ticker_changes(site, page):
    """The request queued above (exhibit 5) is scheduled by tasks, which sends the robot there."""
    base, probe = site
    open_main(page, base)
    samples, tickers = [], []
    t_end = time.monotonic() + 60.0
    while time.monotonic() < t_end:
        d = page.evaluate("(() => { const d = document.getElementById('map').dataset;"
                          " return [+d.robotX, +d.robotY, +d.beliefX, +d.beliefY,"
                          " document.getElementById('ticker').textContent]; })()")
        if d[4].startswith("approaching exhibit 5") or samples:
            samples.append(d[:4])
        if not tickers or tickers[-1] != d[4]:
            tickers.append(d[4])
        if d[4].startswith("arrived at exhibit 5"):
            break
        page.wait_for_timeout(100)
    assert samples, tickers
    moved = math.hypot(samples[-1][0] - samples[0][0], samples[-1][1] - samples[0][1])
    off = max(math.hypot(mx - bx, my - by) for mx, my, bx, by in samples)
    assert moved > 1.0, samples[-1]                    # the robot (as localized) drove at web speed
    assert off < 0.3                                  # the animated marker stays within 0.3 m of the belief
    # the page's belief is the bus's (never the simulator's truth)
    last = latest(probe, "localize.belief").pose
    assert math.hypot(samples[-1][2] - last.x, samples[-1][3] - last.y) < 0.5
    # the ticker says what tasks does, and changes on arrival; the exhibit's text is shown (§5.2)
    ex = MUSEUM.exhibit("5")
    assert f"approaching exhibit 5: {ex.name}" in tickers and tickers[-1] == f"arrived at exhibit 5: {ex.name}"
    page.wait_for_function("() => document.getElementById('last-event').textContent.startsWith('arrived at')",
                           timeout=10000)
    assert page.text_content("#last-event") == f"arrived at {ex.name}"
    assert ex.short_text in page.text_content("#exhibit")
    shot(page, "main_driving")
    phone = page.context.browser.new_page(viewport={"width": 390, "height": 844})
    phone.goto(base + "/")
    phone.wait_for_function("() => document.getElementById('map').dataset.robotX !== undefined", timeout=20000)
    width = phone.evaluate("document.documentElement.scrollWidth")
    assert width <= 390                               # usable on a phone: nothing wider than the screen
    shot(phone, "main_phone")
    phone.close()


def test_viewpoint_picked_around_the_exhibit_reaches_tasks_request(site, page):
    base, probe = site
    open_main(page, base)
    since = probe.last_id("tasks.request")
    ex = MUSEUM.exhibit("9")
    vx, vy, _ = ex.viewpoints[3]
    # a click between the exhibit and its 4th viewpoint, in that viewpoint's direction
    cx, cy = ex.position
    page.mouse.click(*canvas_point(page, cx + 0.8 * (vx - cx), cy + 0.8 * (vy - cy)))
    assert "view 4 of 9" in page.text_content("#exhibit-list")
    page.check("#ex-1")                                                    # several at once from the list
    page.click("#select")
    msg = probe.wait_for("tasks.request", since=since)
    assert sorted((i.exhibit, i.viewpoint) for i in msg.items) == [("1", None), ("9", 3)]
    page.wait_for_function("() => document.getElementById('queue').textContent.includes('(view 4)')", timeout=10000)


def test_forum_post_with_script_shows_as_text(site, page):
    base, _ = site
    page.goto(base + "/forum.html")
    evil = "<script>window.pwned = 1</script><img src=x onerror=\"window.pwned=2\"> hello"
    page.fill("#f-author", "<b>Mallory</b>")
    page.fill("#f-text", evil)
    page.click("#f-post")
    page.wait_for_function("() => document.getElementById('threads').textContent.includes('hello')", timeout=10000)
    assert page.text_content(".post .body") == evil
    assert page.evaluate("window.pwned") is None
    assert page.locator("#threads script, #threads img, #threads b").count() == 0
    shot(page, "forum")


def test_operator_page_refuses_without_the_token(site, page):
    base, _ = site
    page.goto(base + "/operator.html")
    page.wait_for_selector("#refused:not([hidden])", timeout=10000)
    assert "Refused" in page.text_content("#refused") and page.is_hidden("#op")
    shot(page, "operator_refused")
    page.goto(base + f"/operator.html#token={TOKEN}")
    page.reload()
    page.wait_for_selector("#op:not([hidden])", timeout=10000)
    page.wait_for_function("() => document.querySelectorAll('#health tr').length >= 7", timeout=10000)
    page.wait_for_function("() => document.getElementById('vinfo').textContent.includes('mode')", timeout=10000)
    shot(page, "operator")


def _cell(pg, topic: str, direction: str, col: int) -> str:
    return pg.text_content(f"#link-topics tr[data-topic='{topic}'][data-direction='{direction}'] td:nth-child({col})")


def test_operator_page_shows_the_routers_link_figures_and_commands_an_outage(site, page, redis_server_url, tmp_path):
    """A real router joins the site's bus (its off-board side, where web_position is) to an on-board bus of its own:
    the pose, plans and tasks' state the real nodes publish cross to it; the page's table shows the router.link
    figures, and its outage button stops the link through router.cmd."""
    base, _ = site
    on_url = f"{redis_server_url}/13"
    r = redis.Redis.from_url(on_url)
    r.flushdb()
    r.close()
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT), RHINO_ONBOARD_REDIS=on_url,
               RHINO_OFFBOARD_REDIS=f"{redis_server_url}/12", RHINO_VAR_DIR=str(tmp_path))
    log = tmp_path / "router.log"
    router = subprocess.Popen([sys.executable, "-m", "uvicorn", "services.router.app:app", "--host", "127.0.0.1",
                               "--port", str(port), "--log-level", "warning"], cwd=ROOT, env=env,
                              stdout=open(log, "wb"), stderr=subprocess.STDOUT)
    rurl = f"http://127.0.0.1:{port}"
    try:
        _wait_http(rurl + "/health", router, log)
        up = time.monotonic()
        page.goto(base + f"/operator.html#token={TOKEN}")
        page.wait_for_selector("#op:not([hidden])", timeout=10000)
        row = "#link-topics tr[data-topic='localize.belief'][data-direction='to_onboard']"
        page.wait_for_function(f"() => {{ const r = document.querySelector(\"{row}\");"
                               " return r && +r.children[3].textContent > 1; }", timeout=20000)
        assert page.get_attribute("#link-state", "data-up") == "true"
        assert page.text_content("#link-state").startswith("up · 2.00 Mbit/s · latency 20 ms")
        # the figures are the router's own: compare with its HTTP view of the same link, once its 5 s window is full
        page.wait_for_timeout(max(0.0, 7.0 - (time.monotonic() - up)) * 1000)
        truth = httpx.get(rurl + "/link").json()["topics"]["to_onboard"]["localize.belief"]
        assert abs(float(_cell(page, "localize.belief", "to_onboard", 4)) - truth["msgs_per_s"]) <= 2.0
        assert float(_cell(page, "localize.belief", "to_onboard", 3)) > 0.1          # kB/s
        # the age: at least the link's latency (the stack's simulated clock may lag the wall clock under load)
        age_ms = float(_cell(page, "localize.belief", "to_onboard", 7))
        assert age_ms >= 20 and abs(age_ms - 1000 * truth["age_s"]) <= max(500, 0.5 * age_ms)
        assert _cell(page, "localize.belief", "to_onboard", 5) == "0"                  # queue
        assert page.locator("#link-topics tr[data-topic='tasks.state']").count() == 1
        shot(page, "operator_link")
        # an outage from the page: the router obeys the router.cmd, its figures say so, and the page shows it
        page.fill("#outage-s", "30")
        page.click("#outage-start")
        page.wait_for_function("() => document.getElementById('link-state').dataset.up === 'false'", timeout=10000)
        assert page.text_content("#link-state").startswith("down for ")
        assert httpx.get(rurl + "/link").json()["up"] is False
        page.click("#outage-stop")
        page.wait_for_function("() => document.getElementById('link-state').dataset.up === 'true'", timeout=10000)
        assert httpx.get(rurl + "/link").json()["up"] is True
    finally:
        router.terminate()
        try:
            router.wait(10)
        except subprocess.TimeoutExpired:
            router.kill()


def test_both_camera_images_at_the_chosen_rate(site, page):
    base, probe = site
    open_main(page, base)
    page.select_option("#cam-rate", "2")              # every 2 s: pic_server takes pictures that often now
    page.wait_for_function("() => ['onboard', 'scene'].every((k) => document.getElementById('cam-' + k)"
                           ".naturalWidth === 320)", timeout=30000)
    assert page.locator(".cams figure.missing").count() == 0
    pair = probe.wait_for("pic.pair", timeout=10)
    assert pair.width == 320 and pair.height == 240 and pair.onboard_bytes > 1000 and pair.scene_bytes > 1000
    shot(page, "main_cameras")
