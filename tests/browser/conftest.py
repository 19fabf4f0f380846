"""Browser tests: Debian's Chromium driven by Playwright (never a downloaded browser)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from compose.redis_server import free_port

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = os.environ.get("RHINO_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="package")
def browser():
    """One Chromium for the browser package; torn down with it, because Playwright's sync API keeps an event
    loop running in the main thread while it lives, and the asyncio tests that follow need that thread."""
    if not shutil.which(CHROMIUM) and not os.path.exists(CHROMIUM):
        pytest.fail(f"no Chromium at {CHROMIUM}: `make test` installs Debian's chromium")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture
def serve(redis_url, tmp_path):
    """Start a service as its own uvicorn process on the real Redis; yields a function name -> base URL."""
    procs = []

    def start(app: str, extra_env: dict | None = None) -> str:
        port = free_port()
        env = dict(os.environ, RHINO_ONBOARD_REDIS=redis_url, RHINO_OFFBOARD_REDIS=redis_url,
                   PYTHONPATH=str(ROOT), **(extra_env or {}))
        log = open(tmp_path / f"{app.split(':')[0]}.log", "wb")
        proc = subprocess.Popen([sys.executable, "-m", "uvicorn", app, "--host", "127.0.0.1", "--port", str(port),
                                 "--log-level", "warning"], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        procs.append(proc)
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            try:
                if httpx.get(url + "/health", timeout=0.5).status_code == 200:
                    return url
            except httpx.HTTPError:
                pass
            if proc.poll() is not None:
                raise RuntimeError(f"{app} exited: {(tmp_path / (app.split(':')[0] + '.log')).read_text()[-2000:]}")
            time.sleep(0.1)
        raise RuntimeError(f"{app} did not become healthy")

    yield start
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
