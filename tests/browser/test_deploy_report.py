"""The deployment report page (`rhino deploy --report`) opens in Chromium with its plots and its table."""

from pathlib import Path

import pytest

pytestmark = pytest.mark.browser
SHOTS = Path(__file__).resolve().parents[2] / "var" / "artifacts" / "screenshots"


def test_report_page_shows_plots_and_table(deployed_day, browser):
    _, report = deployed_day
    page = browser.new_page()
    try:
        page.goto((report / "index.html").as_uri())
        page.wait_for_load_state("load")
        widths = page.eval_on_selector_all("img", "imgs => imgs.map(i => i.complete ? i.naturalWidth : 0)")
        assert len(widths) == 3 and all(w > 300 for w in widths), widths
        rows = page.eval_on_selector_all("#table6 tbody tr", "rs => rs.map(r => r.cells[0].textContent)")
        assert "distance (km)" in rows and "requests served" in rows
        distance = page.eval_on_selector("#table6", "t => [...t.rows].find(r => r.cells[0].textContent === "
                                                    "'distance (km)').cells[1].textContent")
        assert float(distance) > 0
        # no external resources: every src is a file next to the page
        srcs = page.eval_on_selector_all("[src], link[href]", "es => es.map(e => e.getAttribute('src') || "
                                                             "e.getAttribute('href'))")
        assert srcs and all("://" not in s and not s.startswith("//") for s in srcs)
        SHOTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(SHOTS / "deploy-report.png"), full_page=True)
    finally:
        page.close()
