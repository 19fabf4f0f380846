"""The §5.1 on-board tour, end to end in the simulator (lockstep, simulated time), every node the real one:
sim (its buttons, speaker, screen and head) → interaction → tasks → plan/colli → base, with localize, map
and detection. A visitor presses Tour 1 on the robot; the museum file's whole tour is given (a copy of the
Bonn file whose tour 1 is its first two exhibits, to keep the test short): at the first exhibit the visitor
presses "more" and hears the long text, at the second nobody presses and after five seconds the robot moves
on with the short version only; then, the screen no longer offering "more / move on", it returns home and
waits. All the while somebody stands on the first exhibit's approach pose: plan refuses that goal and the
robot explains from the nearest free pose facing the exhibit. The simulator's speaker, screen and truth
decide. (One lockstep run for all of it; the long text shortened in the copy to keep the test short.)"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from compose.lockstep import Lockstep
from services.base.node import BaseNode, BaseSettings
from services.colli.node import ColliNode, ColliSettings
from services.detection.node import DetectionNode, DetectionSettings
from services.interaction.node import InteractionNode, InteractionSettings
from services.laser.node import LaserNode, LaserSettings
from services.localize.node import LocalizeNode, LocalizeSettings
from services.map.node import MapNode, MapSettings
from services.plan.node import PlanNode, PlanSettings
from shared.bus import InMemoryBus
from shared.clock import SimClock
from shared.hmi import HEAD_LIMITS, SOUNDS
from shared.messages import PanTiltRequest, SpeakerState, TasksState, Truth
from shared.museum import load_museum, museum_path
from shared.node import Node, on
from sim.node import SimNode, SimSettings
from sim.staging import stand_visitor

tasks_node = pytest.importorskip("services.tasks.node", reason="task control (services/tasks) not merged yet")
TasksNode, TasksSettings = tasks_node.TasksNode, tasks_node.TasksSettings
TOUR = ["1", "2"]


class Listener(Node):
    """What the visitors hear (the simulated speaker) and see, and where the robot truly is."""

    name = "listener"

    def __init__(self, bus, clock, sim: SimNode | None = None) -> None:
        super().__init__(bus, clock)
        self.sim = sim
        self.heard: list[tuple[float, str, str]] = []      # started, kind, text
        self.truth: Truth | None = None
        self.state: TasksState | None = None
        # while driving to an exhibit: (exhibit, t, x, y, theta, v, head pan, screen title, what plays)
        self.drive: list[tuple[str, float, float, float, float, float, float, str, str]] = []
        self.passing: list[tuple[float, float]] = []      # passing head directives (§5.3's look along the way)

    @on("hw.speaker")
    def on_speaker(self, msg: SpeakerState) -> None:
        if msg.playing and (not self.heard or self.heard[-1][0] != msg.started):
            self.heard.append((msg.started, msg.kind, msg.text))

    @on("sim.truth")
    def on_truth(self, msg: Truth) -> None:
        self.truth = msg
        st, hmi = self.state, self.sim.hmi if self.sim is not None else None
        if hmi is not None and st is not None and st.mode == "driving" and st.current is not None:
            sp = hmi.speaker.current()
            self.drive.append((st.current.exhibit, msg.t, msg.pose.x, msg.pose.y, msg.pose.theta, msg.v,
                               hmi.head.pan, hmi.screen.title if hmi.screen is not None else "",
                               sp.kind if sp is not None else ""))

    @on("interaction.pantilt")
    def on_pantilt(self, msg: PanTiltRequest) -> None:
        if msg.for_s:
            self.passing.append((self.clock.now(), self.clock.now() + msg.for_s))

    @on("tasks.state")
    def on_state(self, msg: TasksState) -> None:
        self.state = msg


LONG_1 = ("Konrad Zuse built the Z22 for universities; about fifty were sold. It kept its programs on a "
          "magnetic drum.")


@pytest.fixture(scope="module")
def museum_file(tmp_path_factory):
    text = museum_path("bonn").read_text(encoding="utf-8")
    short = re.sub(r"^tour1 = \[.*\]$", "tour1 = [" + ", ".join(f'"{e}"' for e in TOUR) + "]", text, flags=re.M)
    # exhibit 1's long text, shorter (the first long_text of the file)
    short = re.sub(r'^long_text = """\\\n(.*?)"""', f'long_text = "{LONG_1}"', short, count=1, flags=re.M | re.S)
    p = tmp_path_factory.mktemp("museum") / "bonn-short-tour.toml"
    p.write_text(short, encoding="utf-8")
    return str(p)


async def run_until(ls: Lockstep, cond, limit_s: float, step: float = 0.25) -> bool:
    t0 = ls.clock.now()
    while ls.clock.now() - t0 < limit_s:
        await ls.run_for(step)
        if cond():
            return True
    return False


async def test_tour_1_by_the_buttons_more_at_one_exhibit_the_fast_tour_at_the_next_then_home(museum_file):
    museum = load_museum(museum_file)
    home = list(museum.home)
    clock = SimClock()
    bus = InMemoryBus(clock=clock)
    m = {"museum": museum_file}
    sim = SimNode(bus, clock, SimSettings(seed=5, visitors=1, mix={"wander": 1.0}, start=home, **m))
    lis = Listener(bus, clock, sim)
    nodes = [sim, BaseNode(bus, clock, BaseSettings(**m)), LaserNode(bus, clock, LaserSettings(**m)),
             LocalizeNode(bus, clock, LocalizeSettings(initial_pose=home, **m)), MapNode(bus, clock, MapSettings(**m)),
             PlanNode(bus, clock, PlanSettings(**m)), ColliNode(bus, clock, ColliSettings(**m)),
             InteractionNode(bus, clock, InteractionSettings(**m)), DetectionNode(bus, clock, DetectionSettings(**m)),
             TasksNode(bus, clock, TasksSettings(**m)), lis]
    ls = Lockstep(nodes, bus, clock)
    await ls.start()
    ex1, ex2 = (museum.exhibit(e) for e in TOUR)
    assert ex1.long_text == LONG_1
    stand_visitor(sim.world, 0, *ex1.approach[:2])                 # and stays there
    await ls.run_for(5.0)                                          # long enough to be in the map for good
    assert set(sim.hmi.lit) >= {"red", "yellow", "green"}          # idle: the tour and help buttons lit
    await sim.press_button("red")                                  # Tour 1, on the robot itself
    tasks = ls.node("tasks")

    def offering() -> bool:          # the short text is over and "more" / "move on" are lit
        sp = sim.hmi.speaker.current()
        return (sp is None or sp.kind != "speech") and set(sim.hmi.lit) == {"green", "blue"}

    def spoken(text: str) -> bool:
        return any(k == "speech" and t == text for _, k, t in lis.heard)

    assert await run_until(ls, lambda: spoken(ex1.short_text) and offering(), 90)
    # explained from a free pose near the occupied one, facing the exhibit
    p, used, ap = lis.truth.pose, tasks.control.poses["1"], ex1.approach
    vis = sim.world.truth()["visitors"][0]
    assert math.hypot(vis[0] - ap[0], vis[1] - ap[1]) < 0.2                      # still standing there
    assert 0.2 < math.hypot(used[0] - ap[0], used[1] - ap[1]) < 1.2
    assert math.hypot(p.x - used[0], p.y - used[1]) < 0.45
    bearing = math.atan2(ex1.position[1] - p.y, ex1.position[0] - p.x)
    assert abs(math.remainder(p.theta - bearing, math.tau)) < math.radians(15)
    await sim.press_button("green")                                # "more"
    assert await run_until(ls, lambda: spoken(ex1.long_text), 5)
    t_more = next(s for s, k, t in lis.heard if t == ex1.long_text)
    assert await run_until(ls, lambda: spoken(ex2.short_text) and offering(), 120)
    # §5.1 while it drove to the next exhibit: the screen named it, music played, the camera head pointed at
    # it (within 10° once it had turned there), at guide speed (web visitors' tours go at 0.4 m/s)
    d = [r for r in lis.drive if r[0] == ex2.id]
    assert len(d) >= 50
    assert np.mean([r[7] == f"Next: {ex2.name}" for r in d]) > 0.95
    # after the horn that starts every drive, until the arrival (where the music stops, and the turn to the
    # exhibit is still part of the drive)
    middle = [r[8] for r in d if d[0][1] + SOUNDS["horn"].seconds + 0.5 < r[1] < d[-1][1] - 1.5]
    assert len(middle) >= 50 and set(middle) == {"music"}, [r[8] for r in d]
    h = np.array([r[1:7] for r in d])                   # t, x, y, theta, v, pan
    rel = np.angle(np.exp(1j * (np.arctan2(ex2.position[1] - h[:, 2], ex2.position[0] - h[:, 1]) - h[:, 3])))
    err = np.degrees(np.abs(np.angle(np.exp(1j * (h[:, 5] - rel)))))
    # where it lies within the head's range (+-160°: behind the robot, as it turns from the first exhibit, it
    # does not) and no passing directive holds the head (detection's look along the way at a blocker, the
    # visitor left on the first exhibit's pose), after the time to slew across the range (3 s)
    busy = [*h[np.abs(rel) > HEAD_LIMITS.pan_max, 0], *(b for a, b in lis.passing if a < h[-1, 0])]
    settled = h[:, 0] > max(h[0, 0], *busy) + 3.0
    assert np.percentile(err[settled], 95) < 10.0, str(np.round(err, 1).tolist())
    assert h[:, 4].max() > 0.5
    # the long text was heard out before the robot left for the next exhibit
    left = next(s for s, k, t in lis.heard if t == ex2.short_text)
    assert left - t_more > 0.9 * len(ex1.long_text.split()) / 2.5
    t_offer = clock.now()
    # nobody presses: after five seconds it moves on (home: the tour's last exhibit)
    assert await run_until(ls, lambda: lis.state.mode in ("driving", "returning"), 10)
    assert 4.5 <= clock.now() - t_offer <= 6.5
    await ls.run_for(0.5)
    # on the way home the screen offers nothing more: its buttons dark, it says so
    assert lis.state.mode == "returning" and sim.hmi.lit == () and "returning" in sim.hmi.screen.text
    assert await run_until(ls, lambda: lis.state is not None and lis.state.mode == "idle"
                           and lis.state.tour == "", 90)
    p = lis.truth.pose
    assert math.hypot(p.x - home[0], p.y - home[1]) < 0.45           # home again, waiting
    speech = [t for _, k, t in lis.heard if k == "speech"]
    assert [t for t in speech if t in {ex1.short_text, ex1.long_text, ex2.short_text, ex2.long_text}] == [
        ex1.short_text, ex1.long_text, ex2.short_text]                # the fast version at the second
    assert [c for c in sim.world.all_contacts if c["what"] != "person"] == []
    await ls.stop()
