"""What happens during a simulated deployment and when (paper §6): pure and seeded, no I/O, no clock.

A day of `hours` opening hours, the last part of it an "Internet night" (§6: the museum empty, the robot
driving at the web speed for web users only). During the day visitors arrive and leave (the crowd is
drawn again every `crowd_every_s` at the size the day's curve gives: a morning and an afternoon peak of
100+), stools are moved, now and then a group blocks the robot, herds it toward the staircase, lines
up like a wall or stands round it, visitors start tours with the robot's buttons, web users queue exhibits all the time
(more of them at night), the batteries are changed at set times (the robot is out of service: requests
fail with that reason, as the paper's did), the robot is kidnapped now and then and the radio link
drops out. `schedule` lists every timed event; `choose_press` decides a visitor's button at the robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# The visitors of an ordinary hour walk among the exhibits or follow the robot. Those who stand round it
# ("crowd": sim/visitors keeps a ring of them round the robot wherever it goes) come as an episode, like
# the blockers, herders and walls of §5.3: a ring that stayed for the whole 15 minutes of a crowd draw
# held the robot fast on the map, and no request was served while it lasted.
NORMAL_MIX = {"wander": 0.9, "follow": 0.1}
EPISODES = ("block", "herd", "wall", "crowd")                     # §5.3: the visitors who challenge the robot
BATTERY = "battery change"                                        # the reason requests fail then


@dataclass(frozen=True)
class ScenarioParams:
    """The deployment's rates and sizes; times in simulated seconds from the opening."""

    hours: float = 8.0
    night_fraction: float = 0.125     # the last eighth of the run is the Internet night
    base_visitors: int = 8            # at the opening and closing
    peak_visitors: int = 110          # at the two peaks (11 o'clock and 15 o'clock of a 10-to-18 day)
    crowd_every_s: float = 900.0      # the crowd is drawn again this often (arrivals and departures)
    stool_moves_per_h: float = 4.0
    episodes_per_h: float = 1.5       # blockers, herders, walls
    episode_s: tuple[float, float] = (60.0, 150.0)
    episode_size: tuple[int, int] = (3, 8)
    # §6: 2,060 web visitors in 47 hours, one every 82 s; web users queue items all the time, more at night
    web_every_s: float = 82.0         # mean time between web requests by day ...
    night_web_every_s: float = 30.0   # ... and at night
    press_every_s: float = 40.0       # mean time between visitors' presses at the robot (visitors present)
    battery_at_h: tuple[float, ...] = (2.5, 5.0)   # battery changes (hours from the opening, if within the day)
    battery_s: float = 600.0
    kidnaps_per_h: float = 0.25
    outages_per_h: float = 1.0
    outage_s: tuple[float, float] = (3.0, 20.0)
    start_s: float = 5.0              # nothing is asked of the robot before this
    # §5.3: the robot "asks" for clearance with its horn and people make room; not all of them (many stepped
    # in its way again for the "acoustic reward"), so a chance (sim.visitors; bench/colli.py's HORN_HEED)
    horn_heed: float = 0.8

    def __post_init__(self) -> None:
        checks = (("hours", 0 < self.hours <= 200, "0 < hours <= 200"),
                  ("night_fraction", 0 <= self.night_fraction < 1, "0 <= fraction < 1"),
                  ("peak_visitors", 0 <= self.base_visitors <= self.peak_visitors <= 300, "0 <= base <= peak <= 300"),
                  ("crowd_every_s", self.crowd_every_s >= 60, ">= 60 s"),
                  ("web_every_s", self.web_every_s > 0 and self.night_web_every_s > 0, "> 0 s"),
                  ("press_every_s", self.press_every_s > 0, "> 0 s"),
                  ("battery_s", self.battery_s > 0, "> 0 s"),
                  ("horn_heed", 0 <= self.horn_heed <= 1, "a chance in [0, 1]"))
        for name, ok, what in checks:
            if not ok:
                raise ValueError(f"{name}: expected {what}")

    @property
    def total_s(self) -> float:
        return self.hours * 3600.0

    @property
    def night_start_s(self) -> float:
        return self.total_s * (1.0 - self.night_fraction)


@dataclass(frozen=True)
class Event:
    """One thing that happens at time t (s): kind and its arguments; `seed` for choices made on the spot."""

    t: float
    kind: str            # crowd | stool | web | press | battery_start | battery_end | kidnap | outage | night
    args: dict = field(default_factory=dict)
    seed: int = 0


def visitors_at(p: ScenarioParams, t: float) -> int:
    """The number of visitors in the museum at time t: two peaks during the day, none at night."""
    if t >= p.night_start_s:
        return 0
    day = p.night_start_s
    u = t / day if day > 0 else 0.0
    bump = math.exp(-((u - 0.125) / 0.09) ** 2) + math.exp(-((u - 0.625) / 0.11) ** 2)
    return int(round(p.base_visitors + (p.peak_visitors - p.base_visitors) * min(1.0, bump)))


def _poisson_times(rng: np.random.Generator, rate_per_s: float, t0: float, t1: float) -> list[float]:
    out: list[float] = []
    if rate_per_s <= 0 or t1 <= t0:
        return out
    t = t0
    while True:
        t += float(rng.exponential(1.0 / rate_per_s))
        if t >= t1:
            return out
        out.append(t)


def schedule(p: ScenarioParams, seed: int, exhibits: list[tuple[str, int]], stools: list[str]) -> list[Event]:
    """Every timed event of the deployment, in time order (ties in a fixed order); exhibits: (id, viewpoints)."""
    root = np.random.SeedSequence([seed, 0xDE910])
    r_crowd, r_stool, r_ep, r_web, r_press, r_kid, r_out, r_seed = (np.random.default_rng(s) for s in root.spawn(8))
    T, night = p.total_s, p.night_start_s
    ev: list[Event] = []
    batteries = [(h * 3600.0, h * 3600.0 + p.battery_s) for h in p.battery_at_h if h * 3600.0 + p.battery_s < T]

    def in_battery(t: float) -> bool:
        return any(a <= t < b for a, b in batteries)

    # the crowd through the day: drawn again every crowd_every_s; an episode replaces it for a while
    episodes = []
    for t in _poisson_times(r_ep, p.episodes_per_h / 3600.0, p.start_s + 60.0, night - p.episode_s[1]):
        if episodes and t < episodes[-1][1] + 60.0:
            continue            # one episode at a time, a minute apart
        kind = EPISODES[int(r_ep.integers(0, len(EPISODES)))]
        dur = float(r_ep.uniform(*p.episode_s))
        size = int(r_ep.integers(p.episode_size[0], p.episode_size[1] + 1))
        episodes.append((t, t + dur, kind, size))
    draws = [k * p.crowd_every_s for k in range(int(math.ceil(night / p.crowd_every_s)))]
    for t in draws:
        if any(a <= t < b for a, b, _, _ in episodes):
            continue
        ev.append(Event(t, "crowd", {"visitors": visitors_at(p, t), "mix": dict(NORMAL_MIX)}))
    for a, b, kind, size in episodes:
        n = max(visitors_at(p, a), size)
        mix = {b: (n - size) * f for b, f in NORMAL_MIX.items()} | {kind: float(size)}    # sums to n
        mix = {b: f for b, f in mix.items() if f > 0}
        ev.append(Event(a, "crowd", {"visitors": n, "mix": mix, "episode": kind}))
        ev.append(Event(b, "crowd", {"visitors": visitors_at(p, b), "mix": dict(NORMAL_MIX)}))
    if night < T:
        ev.append(Event(night, "night", {}))
        ev.append(Event(night, "crowd", {"visitors": 0, "mix": dict(NORMAL_MIX)}))
    # stools moved (by the staff, by visitors who carry them off): a random free spot chosen on the spot
    if stools:
        for t in _poisson_times(r_stool, p.stool_moves_per_h / 3600.0, p.start_s, night):
            ev.append(Event(t, "stool", {"stool": stools[int(r_stool.integers(0, len(stools)))]},
                            seed=int(r_seed.integers(0, 2**31))))
    # web users all the time, more at night; each asks for 1-3 exhibits, sometimes a viewpoint
    k = 0
    first = [p.start_s + 5.0] if p.start_s + 5.0 < T else []      # the first web user is there at the opening
    for t0, t1, every in ((p.start_s, night, p.web_every_s), (night, T, p.night_web_every_s)):
        for t in (first if t0 == p.start_s else []) + _poisson_times(r_web, 1.0 / every, t0, t1):
            n = int(r_web.integers(1, 4))
            picks = r_web.choice(len(exhibits), size=min(n, len(exhibits)), replace=False) if exhibits else []
            items = []
            for j in picks:
                eid, nv = exhibits[int(j)]
                vp = int(r_web.integers(0, nv)) if nv and r_web.random() < 0.3 else None
                items.append({"exhibit": eid, "viewpoint": vp})
            k += 1
            ev.append(Event(t, "web", {"user": f"web{k:05d}", "items": items, "request_id": f"deploy-{seed}-{k:05d}"}))
    # visitors at the robot press its buttons (by day only, not during a battery change)
    for t in _poisson_times(r_press, 1.0 / p.press_every_s, p.start_s, night):
        if not in_battery(t):
            ev.append(Event(t, "press", {"u": float(r_press.random())}))
    for a, b in batteries:
        ev.append(Event(a, "battery_start", {"until": b}))
        ev.append(Event(b, "battery_end", {}))
    for t in _poisson_times(r_kid, p.kidnaps_per_h / 3600.0, p.start_s + 120.0, T - 120.0):
        if not in_battery(t):
            ev.append(Event(t, "kidnap", {}, seed=int(r_seed.integers(0, 2**31))))
    for t in _poisson_times(r_out, p.outages_per_h / 3600.0, p.start_s, T):
        ev.append(Event(t, "outage", {"duration": round(float(r_out.uniform(*p.outage_s)), 3)}))
    order = {k: i for i, k in enumerate(("night", "battery_end", "crowd", "battery_start", "stool", "kidnap",
                                         "outage", "press", "web"))}
    ev.sort(key=lambda e: (e.t, order[e.kind]))
    return ev


def choose_press(mode: str, lit: list[str], u: float) -> str | None:
    """The button a visitor at the robot presses (§5.1): a tour (red/yellow) or one green press when it is
    idle; one of the lit buttons ("more", "next") during a tour; nothing while it drives."""
    if mode == "idle":
        options = ["red", "yellow", "green"]
    elif mode in ("explaining", "waiting") and lit:
        options = sorted(lit)
    else:
        return None
    return options[min(len(options) - 1, int(u * len(options)))]


def in_battery_change(events: list[Event], t: float) -> bool:
    """Whether t falls in one of the schedule's battery changes."""
    starts = [(e.t, e.args["until"]) for e in events if e.kind == "battery_start"]
    return any(a <= t < b for a, b in starts)
