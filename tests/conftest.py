"""Fixtures shared by every test: a real Redis server (the embedded one, or RHINO_TEST_REDIS)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

# Many processes share two cores: threaded BLAS only contends (see compose/supervisor.py)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.deploy_day import RUNS, deployed_day, start_runs, stop_runs  # noqa: E402, F401  (one `rhino deploy` day)


@pytest.hookimpl(trylast=True)          # after -k, -m and --deselect have chosen the tests
def pytest_collection_modifyitems(session, config, items):
    """The tests on the deployed day go last, and its two runs start now, in the background: they take
    minutes of CPU and the rest of the suite does not wait for them."""
    users = [it for it in items if "deployed_day" in getattr(it, "fixturenames", ())]
    if not users or config.option.collectonly:
        return
    items[:] = [it for it in items if "deployed_day" not in getattr(it, "fixturenames", ())] + users
    config.stash[RUNS] = start_runs(config._tmp_path_factory.mktemp("deploy"))


def pytest_unconfigure(config):
    started = config.stash.get(RUNS, None)
    if started is not None:
        stop_runs(started[1])


@pytest.fixture(scope="session")
def redis_server_url(tmp_path_factory):
    """URL (without db number) of a real Redis for the whole session."""
    url = os.environ.get("RHINO_TEST_REDIS")
    if url:
        yield url.rstrip("/")
        return
    from compose.redis_server import start_redis_server

    server = start_redis_server(tmp_path_factory.mktemp("redis"))
    yield server.url
    server.stop()


@pytest.fixture
def redis_url(redis_server_url):
    """A freshly flushed database on the real Redis, as a URL with db number."""
    import redis

    url = f"{redis_server_url}/9"
    client = redis.Redis.from_url(url)
    client.flushdb()
    client.close()
    return url
