"""What crosses the link is declared once (compose/museum.toml [link]); bad declarations and settings
are refused with one line naming the field."""

from __future__ import annotations

import pytest

from services.router.core import LinkError
from services.router.node import RouterSettings
from services.router.routes import load_routes, parse_routes
from shared.config import ConfigError


def test_the_museum_deployment_routes_work_and_state_topics():
    r = load_routes()
    assert r.work("to_offboard") == ("interaction.buttons", "tasks.request")
    assert r.work("to_onboard") == ("hw.buttons",)
    assert "localize.belief" in r.streams("to_onboard") and "laser.scan" in r.streams("to_offboard")
    assert r.policies["odom"].priority < r.policies["plan.path"].priority < r.policies["laser.scan"].priority
    assert r.policies["colli.state"].kind == "diagnostic"


@pytest.mark.parametrize("table, field", [
    ({"to_offboard": ["odom"]}, "classes.odom"),
    ({"to_offboard": ["odom"], "classes": {"odom": "urgent"}}, "classes.odom"),
    ({"to_onboard": "plan.path"}, "to_onboard"),
    ({"to_onboard": [""]}, "to_onboard"),
    ({"classes": ["odom"]}, "classes"),
])
def test_bad_link_tables_name_the_field(table, field):
    with pytest.raises(LinkError) as e:
        parse_routes(table)
    assert str(e.value).startswith(f"[link].{field}:")


@pytest.mark.parametrize("env", [{"RHINO_ROUTER_BANDWIDTH_BPS": "-1"}, {"RHINO_ROUTER_LOSS": "1"},
                                 {"RHINO_ROUTER_OUTAGES": "[[5, 1]]"}, {"RHINO_ROUTER_LATENCY_S": "1e9"}])
def test_bad_settings_stop_the_router_with_one_line(env):
    with pytest.raises(ConfigError) as e:
        RouterSettings.from_env(env)
    assert str(e.value).startswith(next(iter(env)))
