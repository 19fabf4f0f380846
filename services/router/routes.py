"""What crosses the radio link, declared once in the deployment file's [link] table (§2, DESIGN §5).

`to_offboard` lists the topics the off-board side reads from the on-board side, `to_onboard` the
reverse; `[link.classes]` gives each topic its class (safety, pose, plan, command, work, status, scan,
labels, diagnostic, image: services/router/core.py). Only messages published on a side itself cross:
what the router delivered carries a `via` field and never goes back.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from services.router.core import CLASSES, DIRECTIONS, LinkError, TopicPolicy

DEFAULT_DEPLOYMENT = Path(__file__).resolve().parents[2] / "compose" / "museum.toml"


@dataclass(frozen=True)
class Routes:
    """Per direction, the topics that cross; per topic, its policy."""

    topics: dict[str, tuple[str, ...]]
    policies: dict[str, TopicPolicy]

    def __post_init__(self) -> None:      # the router asks for these on every pass: split once
        split = {d: (tuple(t for t in ts if self.policies[t].kind == "work"),
                     tuple(t for t in ts if self.policies[t].kind != "work")) for d, ts in self.topics.items()}
        object.__setattr__(self, "_split", split)

    def work(self, direction: str) -> tuple[str, ...]:
        return self._split[direction][0]

    def streams(self, direction: str) -> tuple[str, ...]:
        return self._split[direction][1]


def parse_routes(table: dict, where: str = "[link]") -> Routes:
    """The [link] table as Routes; LinkError naming the field otherwise."""
    classes = table.get("classes", {})
    if not isinstance(classes, dict):
        raise LinkError(f"{where}.classes: expected a table topic = class, got {classes!r}")
    topics: dict[str, tuple[str, ...]] = {}
    policies: dict[str, TopicPolicy] = {}
    for d in DIRECTIONS:
        names = table.get(d, [])
        if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
            raise LinkError(f"{where}.{d}: expected a list of topic names, got {names!r}")
        topics[d] = tuple(dict.fromkeys(names))
        for n in names:
            cls = classes.get(n)
            if cls not in CLASSES:
                raise LinkError(f"{where}.classes.{n}: expected one of {sorted(CLASSES)}, got {cls!r}")
            policies[n] = CLASSES[cls]
    return Routes(topics, policies)


def load_routes(path: str | Path = DEFAULT_DEPLOYMENT) -> Routes:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise LinkError(f"{path}: no such deployment file") from None
    except tomllib.TOMLDecodeError as e:
        raise LinkError(f"{path.name}: expected valid TOML, got {e}") from None
    return parse_routes(data.get("link", {}), f"{path.name}: [link]")
