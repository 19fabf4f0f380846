"""The one validator of tour requests (§5.2): tasks and web_position check a request exactly alike.

A request names items: an exhibit, optionally seen from one of its viewpoints ("For four of the
exhibits (9-12) the users could additionally specify the heading"). Refused, with the field and the
reason: unknown exhibits or viewpoints, empty or oversized item lists, user names that are too long or
hold control characters, unknown tours, and web-only items ("the crew") asked for from on board.
"""

from __future__ import annotations

import unicodedata
from collections.abc import Iterable, Mapping
from typing import Any

from shared.errors import InvalidInput
from shared.messages import RequestItem
from shared.museum import Museum

MAX_USER = 40
ORIGINS = ("web", "onboard", "operator", "demo")


class InvalidRequest(InvalidInput):
    """A request that cannot be queued: `field` says which part, the detail why (HTTP 422)."""

    code = "invalid_request"

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}", field=field, reason=reason)
        self.field = field
        self.reason = reason


def item_key(exhibit: str, viewpoint: int | None = None) -> str:
    """The place an item is seen from: the exhibit's approach pose ("9") or one of its viewpoints ("9@3")."""
    return exhibit if viewpoint is None else f"{exhibit}@{viewpoint}"


def split_key(key: str) -> tuple[str, int | None]:
    ex, _, vp = key.partition("@")
    return ex, (int(vp) if vp else None)


def distinct_items(museum: Museum) -> int:
    """How many different items can be asked for (13 exhibits + 36 viewpoints in Bonn, + the crew here)."""
    return sum(1 + len(e.viewpoints) for e in museum.exhibits)


def validate_user(user: Any) -> str:
    if not isinstance(user, str):
        raise InvalidRequest("user", f"expected a string, got {type(user).__name__}")
    name = user.strip()
    if len(name) > MAX_USER:
        raise InvalidRequest("user", f"at most {MAX_USER} characters, got {len(name)}")
    bad = [c for c in name if unicodedata.category(c)[0] == "C"]
    if bad:
        raise InvalidRequest("user", f"control characters are not allowed (got {bad[0]!r})")
    return name


def validate_items(museum: Museum, items: Any, origin: str = "web") -> list[RequestItem]:
    """The items, checked against the museum (duplicates within a request count once)."""
    if not isinstance(items, (list, tuple)):
        raise InvalidRequest("items", "expected a list of {exhibit, viewpoint} items")
    if not items:
        raise InvalidRequest("items", "at least one item is needed")
    limit = distinct_items(museum)
    if len(items) > limit:
        raise InvalidRequest("items", f"at most {limit} items (every distinct item of the museum), got {len(items)}")
    out: dict[str, RequestItem] = {}
    for k, raw in enumerate(items):
        item = _item(raw, k)
        where = f"items[{k}]"
        try:
            ex = museum.exhibit(item.exhibit)
        except KeyError:
            raise InvalidRequest(f"{where}.exhibit", f"no exhibit {item.exhibit!r}; known: "
                                 f"{', '.join(museum.exhibit_ids())}") from None
        if item.viewpoint is not None and item.viewpoint >= len(ex.viewpoints):
            have = f"0..{len(ex.viewpoints) - 1}" if ex.viewpoints else "none"
            raise InvalidRequest(f"{where}.viewpoint", f"exhibit {ex.id} has no viewpoint {item.viewpoint} "
                                 f"(its viewpoints: {have})")
        if ex.web_only and origin == "onboard":
            raise InvalidRequest(f"{where}.exhibit", f"{ex.id} ({ex.name}) can be requested from the web only")
        out.setdefault(item_key(item.exhibit, item.viewpoint), item)
    return list(out.values())


def _item(raw: Any, k: int) -> RequestItem:
    if isinstance(raw, RequestItem):
        return raw
    if not isinstance(raw, Mapping):
        raise InvalidRequest(f"items[{k}]", "expected an object {\"exhibit\": id, \"viewpoint\": n}")
    unknown = set(raw) - {"exhibit", "viewpoint"}
    if unknown:
        raise InvalidRequest(f"items[{k}].{sorted(unknown)[0]}", "unknown field")
    ex, vp = raw.get("exhibit"), raw.get("viewpoint")
    if not isinstance(ex, (str, int)) or isinstance(ex, bool) or str(ex) == "":
        raise InvalidRequest(f"items[{k}].exhibit", "expected an exhibit id")
    if vp is not None and (not isinstance(vp, int) or isinstance(vp, bool) or vp < 0):
        raise InvalidRequest(f"items[{k}].viewpoint", "expected a viewpoint index (an integer >= 0)")
    if len(str(ex)) > 40:
        raise InvalidRequest(f"items[{k}].exhibit", "at most 40 characters")
    return RequestItem(exhibit=str(ex), viewpoint=vp)


def validate_tour(museum: Museum, name: Any) -> tuple[str, ...]:
    """The exhibits of a museum-file tour (§5.1)."""
    if not isinstance(name, str) or name not in museum.tours:
        raise InvalidRequest("tour", f"no tour {name!r}; known: {', '.join(sorted(museum.tours))}")
    return museum.tours[name]


def validate_origin(origin: Any) -> str:
    if origin not in ORIGINS:
        raise InvalidRequest("origin", f"one of {', '.join(ORIGINS)}, got {origin!r}")
    return origin


def validate_request(museum: Museum, user: Any, items: Any, origin: str = "web") -> tuple[str, list[RequestItem]]:
    """A web or on-board request: the clean user name and the items (InvalidRequest otherwise)."""
    origin = validate_origin(origin)
    return validate_user(user), validate_items(museum, items, origin)


def keys_of(items: Iterable[RequestItem]) -> list[str]:
    return [item_key(i.exhibit, i.viewpoint) for i in items]
