"""The simulator's live view in a real browser: the museum is drawn and the robot's pose updates."""

import re

import httpx


def test_viewer_draws_museum_and_follows_the_robot(browser, serve):
    url = serve("sim.app:app", {"RHINO_SIM_VISITORS": "4"})
    page = browser.new_page(viewport={"width": 1100, "height": 820})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url + "/")
    page.wait_for_function("document.getElementById('info').textContent.includes('pose')", timeout=15000)
    assert page.text_content("#museum") == "Deutsches Museum Bonn"
    # the canvas is not blank: walls drawn in dark grey
    dark = page.evaluate("""() => {
        const c = document.getElementById('map');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0; for (let i = 0; i < d.length; i += 4) if (d[i] < 80 && d[i+1] < 80 && d[i+2] < 80 && d[i+3] > 0) n++;
        return n; }""")
    assert dark > 2000
    first = page.text_content("#info")
    home = re.search(r"pose \(([-\d.]+), ([-\d.]+)", first)
    truth = httpx.get(url + "/truth").json()["pose"]
    assert abs(float(home.group(1)) - truth["x"]) < 0.05 and abs(float(home.group(2)) - truth["y"]) < 0.05
    # kidnap the robot: the page follows
    x, y, th = httpx.get(url + "/world").json()["exhibits"][9]["approach"]
    httpx.post(url + "/kidnap", json={"x": x, "y": y, "theta": th}).raise_for_status()
    page.wait_for_function(f"document.getElementById('info').textContent.includes('pose ({x:.2f}, {y:.2f}')",
                           timeout=10000)
    assert errors == []
    page.close()
