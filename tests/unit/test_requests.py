"""The one request validator (shared/requests.py) that tasks and web_position share (§5.2)."""

from __future__ import annotations

import pytest

from shared.museum import load_default_museum
from shared.requests import InvalidRequest, item_key, keys_of, split_key, validate_request, validate_tour

MUSEUM = load_default_museum()


def test_a_good_request_is_cleaned_and_duplicates_count_once():
    user, items = validate_request(MUSEUM, "  ada ", [{"exhibit": "9", "viewpoint": 3}, {"exhibit": "crew"},
                                                      {"exhibit": "9", "viewpoint": 3}, {"exhibit": 12}])
    assert user == "ada" and keys_of(items) == ["9@3", "crew", "12"]
    assert split_key(item_key("9", 3)) == ("9", 3) and split_key("12") == ("12", None)
    assert validate_tour(MUSEUM, "tour1") == MUSEUM.tours["tour1"]


@pytest.mark.parametrize("user, items, origin, field", [
    ("ada", [{"exhibit": "14"}], "web", "items[0].exhibit"),
    ("ada", [{"exhibit": "1"}, {"exhibit": "9", "viewpoint": 9}], "web", "items[1].viewpoint"),
    ("ada", [{"exhibit": "9", "viewpoint": -1}], "web", "items[0].viewpoint"),
    ("ada", [{"exhibit": "9", "viewpoint": True}], "web", "items[0].viewpoint"),
    ("ada", [], "web", "items"),
    ("ada", None, "web", "items"),
    ("ada", [{"exhibit": "1"}] * 51, "web", "items"),
    ("ada", ["1"], "web", "items[0]"),
    ("a" * 41, [{"exhibit": "1"}], "web", "user"),
    ("a\nb", [{"exhibit": "1"}], "web", "user"),
    ("a\u200bb", [{"exhibit": "1"}], "web", "user"),
    (7, [{"exhibit": "1"}], "web", "user"),
    ("ada", [{"exhibit": "crew"}], "onboard", "items[0].exhibit"),
    ("ada", [{"exhibit": "1"}], "mars", "origin"),
])
def test_bad_requests_name_the_field_and_the_reason(user, items, origin, field):
    with pytest.raises(InvalidRequest) as e:
        validate_request(MUSEUM, user, items, origin)
    assert e.value.field == field and e.value.reason
    assert e.value.as_dict()["field"] == field and e.value.status == 422


def test_unknown_tours_are_refused():
    with pytest.raises(InvalidRequest, match="tour1, tour2"):
        validate_tour(MUSEUM, "tour3")
