"""Every service's OpenAPI fuzzed by schemathesis against the running service (its node on a real Redis):
no route answers 5xx, data that breaks the schema is refused with a 4xx, and what is answered conforms to
the schema. A bounded number of examples per route keeps the suite short; the seed is fixed so a failure
reproduces."""

from __future__ import annotations

import importlib

import pytest
import redis
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import positive_data_acceptance, unsupported_method

from compose.deployment import load_deployment

EXAMPLES = 12
# Not asked of our services: that every schema-valid body is accepted (a goal inside a wall is valid JSON
# and rightly refused with 422), and Allow headers on 405 answers.
# 503 is "not ready / a dependency does not answer" (e.g. the image proxy without pic_server): documented on
# every route and allowed; any other 5xx is a failure.
EXCLUDED = [positive_data_acceptance, unsupported_method, not_a_server_error]


def no_server_error_but_not_ready(ctx, response, case) -> bool | None:
    """Like schemathesis' not_a_server_error, with 503 (documented: not ready) allowed."""
    if response.status_code >= 500 and response.status_code != 503:
        raise AssertionError(f"{case.method} {case.formatted_path}: server error {response.status_code}: "
                             f"{response.text[:300]}")
    return None
BASE_URL = "http://testserver"
DEPLOYMENT = load_deployment()


def _app_module(name: str):
    return importlib.import_module(DEPLOYMENT.services[name].app.partition(":")[0])


def _node_settings(name: str):
    return importlib.import_module(DEPLOYMENT.services[name].node.partition(":")[0]).SETTINGS


def _send(client: TestClient, case):
    """One generated request through the service's own TestClient (its lifespan, its node, its loop)."""
    kw = case.as_transport_kwargs(base_url=BASE_URL)
    body = {k: kw[k] for k in ("json", "data", "files") if kw.get(k) is not None}
    if "data" in body:
        body["content"] = body.pop("data")
    if kw.get("cookies"):
        client.cookies.clear()
        client.cookies.update(kw["cookies"])
    return client.request(kw["method"], kw["url"], headers=kw.get("headers"), params=kw.get("params"), **body)


def _fuzz_class(name: str, db: int):
    mod = _app_module(name)
    schema = schemathesis.openapi.from_dict(mod.app.openapi())

    class Fuzz:
        @pytest.fixture(scope="class")
        @classmethod
        def client(cls_, redis_server_url, tmp_path_factory):
            url = f"{redis_server_url}/{db}"
            r = redis.Redis.from_url(url)
            r.flushdb()
            r.close()
            cls = _node_settings(name)
            extra = {}                   # the default var dir: the localizer's tables are cached there
            if "out_dir" in cls.model_fields:
                extra["out_dir"] = str(tmp_path_factory.mktemp(f"out-{name}"))
            if "live_port" in cls.model_fields:
                extra["live_port"] = 0
            app = mod.create_app(cls(onboard_redis=url, offboard_redis=url, **extra))
            with TestClient(app, raise_server_exceptions=False) as c:
                yield c

        @schema.parametrize()
        @settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                  suppress_health_check=list(HealthCheck))
        def test_no_server_error_and_strict_bodies(self, case, client):
            if case.method.upper() != case.operation.method.upper():
                return                      # the "unsupported method" phase probes Allow headers (not asked)
            case.validate_response(_send(client, case), excluded_checks=EXCLUDED,
                                   additional_checks=[no_server_error_but_not_ready])

    Fuzz.__name__ = Fuzz.__qualname__ = f"TestFuzz_{name}"
    return Fuzz


for _i, _name in enumerate(DEPLOYMENT.services):
    globals()[f"TestFuzz_{_name}"] = _fuzz_class(_name, 10 + _i % 6)   # Redis has 16; one class at a time
