"""interaction node (§5.1; Table 1's buttons, sound, showpic, pantilt): the on-board interface's bus wiring.

In: `hw.buttons` (presses; each one is forwarded as work on `interaction.buttons`, consumer group `tasks`),
`interaction.say` / `interaction.sound` / `interaction.screen` / `interaction.pantilt` (the directives task
control sends), `localize.belief` and `odom` (where the robot is, for tracking a world point), `plan.path`
(the desired direction of travel), `hw.speaker` / `hw.pantilt` (what the hardware does). Out: the hardware
commands `hw.speaker.cmd`, `hw.screen`, `hw.lamps`, `hw.pantilt.cmd`, and `interaction.state` on every change
and every second. A directive that cannot be followed is logged, counted and skipped.
"""

from __future__ import annotations

import math
from collections import deque
from typing import ClassVar, Literal

from pydantic import Field

from services.interaction.core import (
    HeadDirector,
    PoseEstimate,
    say_command,
    sound_command,
    validate_colour,
)
from shared.bus import START, Bus
from shared.clock import Clock
from shared.config import Settings
from shared.errors import InvalidInput
from shared.geometry import travel_direction
from shared.messages import (
    Belief,
    ButtonLamps,
    ButtonPress,
    InteractionState,
    Odometry,
    PanTiltCommand,
    PanTiltRequest,
    PanTiltState,
    PlanPath,
    SayRequest,
    ScreenRequest,
    SoundRequest,
    SpeakerState,
)
from shared.node import Node, on, periodic

BUTTONS_QUEUE = "interaction.buttons"
BUTTONS_GROUP = "tasks"


class InteractionSettings(Settings):
    env_prefix: ClassVar[str] = "RHINO_INTERACTION_"
    side: Literal["onboard", "offboard"] = "onboard"
    state_period: float = Field(1.0, gt=0, le=10, description="interaction.state at least this often, s")
    head_period: float = Field(0.1, gt=0, le=1, description="the camera head's target is recomputed this often, s")
    head_deadband_deg: float = Field(0.5, ge=0, le=10, description="smaller changes of the target are not sent")
    lookahead_m: float = Field(1.5, gt=0, le=10, description="the direction of travel: toward the path this far on")
    path_stale_s: float = Field(3.0, gt=0, le=60, description="an older plan.path gives no direction of travel")
    press_max_age_s: float = Field(10.0, gt=0, le=600, description="an older press is not forwarded")
    history: int = Field(30, ge=1, le=1000, description="sounds remembered for GET /sound")


SETTINGS = InteractionSettings


class InteractionNode(Node):
    name = "interaction"

    def __init__(self, bus: Bus, clock: Clock, settings: InteractionSettings | None = None) -> None:
        super().__init__(bus, clock)
        self.settings = s = settings or InteractionSettings()
        self.state_period, self.head_period = s.state_period, s.head_period
        self.head = HeadDirector()
        self.pose = PoseEstimate()
        self.path: PlanPath | None = None
        self.screen: ScreenRequest | None = None
        self.speaker: SpeakerState | None = None
        self.pantilt: PanTiltState | None = None
        self.last_button = ""
        self.sounds: deque[dict] = deque(maxlen=s.history)       # what the speaker played, with times
        self.requests: deque[dict] = deque(maxlen=s.history)     # what was asked of it
        self.counts = {"presses": 0, "forwarded": 0, "said": 0, "sounds": 0, "screens": 0, "pantilt": 0,
                       "head_commands": 0, "rejected": 0}
        self.rejections: deque[dict] = deque(maxlen=20)
        self._sent: tuple[float, float] | None = None
        self._state_key: tuple | None = None
        self.head_target = None
        self._forwarded_t = -math.inf

    async def setup(self) -> None:
        # The group exists before the first press, so none is lost before task control starts reading.
        await self.bus.create_group(BUTTONS_QUEUE, BUTTONS_GROUP, START)
        # After a restart (kill -9) the presses of the last seconds that were not forwarded yet still are.
        last = await self.bus.latest(BUTTONS_QUEUE)
        self._forwarded_t = last.msg.t if last is not None and last.ok else -math.inf

    # --- rejecting ---------------------------------------------------------------------------------
    def _reject(self, topic: str, e: InvalidInput, msg: object) -> None:
        self.counts["rejected"] += 1
        self.rejections.append({"t": self.clock.now(), "topic": topic, "reason": e.detail,
                                "source": getattr(msg, "source", "")})
        self.log.warning("%s from %r skipped: %s", topic, getattr(msg, "source", ""), e.detail)

    # --- buttons -----------------------------------------------------------------------------------
    @on("hw.buttons", start="all")
    async def on_button(self, msg: ButtonPress) -> None:
        """A press on the robot (or the kiosk page): task control decides what it means (CONTRACTS)."""
        if msg.t <= self._forwarded_t or self.clock.now() - msg.t > self.settings.press_max_age_s:
            return              # forwarded before a restart, or too old to mean anything now
        self._forwarded_t = msg.t
        self.counts["presses"] += 1
        self.last_button = msg.colour
        await self.bus.enqueue(BUTTONS_QUEUE, ButtonPress(t=msg.t, seq=msg.seq, colour=msg.colour,
                                                          source=msg.source or self.name))
        self.counts["forwarded"] += 1
        await self._publish_state_if_changed()

    async def press(self, colour: str) -> ButtonPress:
        """POST /buttons/{colour}: a press through the hardware path (hw.buttons), as the robot's would be."""
        validate_colour(colour)
        msg = ButtonPress(t=self.clock.now(), colour=colour, source="http")
        await self.bus.publish("hw.buttons", msg)
        return msg

    # --- speech and sound --------------------------------------------------------------------------
    @on("interaction.say")
    async def on_say(self, msg: SayRequest) -> None:
        try:
            await self.say(msg)
        except InvalidInput as e:
            self._reject("interaction.say", e, msg)

    async def say(self, msg: SayRequest) -> dict:
        cmd = say_command(msg, self.clock.now())
        await self.publish("hw.speaker.cmd", cmd)
        self.counts["said"] += 1
        self.requests.append({"t": cmd.t, "name": "speech", "id": msg.id, "seconds": cmd.seconds,
                              "text": msg.text[:120], "source": msg.source})
        return {"seconds": cmd.seconds, "id": msg.id}

    @on("interaction.sound")
    async def on_sound(self, msg: SoundRequest) -> None:
        try:
            await self.sound(msg)
        except InvalidInput as e:
            self._reject("interaction.sound", e, msg)

    async def sound(self, msg: SoundRequest) -> dict:
        cmd = sound_command(msg, self.clock.now())
        await self.publish("hw.speaker.cmd", cmd)
        self.counts["sounds"] += 1
        self.requests.append({"t": cmd.t, "name": msg.name, "id": msg.id, "seconds": cmd.seconds,
                              "source": msg.source})
        return {"name": msg.name, "seconds": cmd.seconds, "priority": cmd.priority}

    @on("hw.speaker")
    async def on_speaker(self, msg: SpeakerState) -> None:
        prev = self.speaker
        self.speaker = msg
        if msg.playing and (prev is None or (prev.playing, prev.id, prev.started) != (msg.playing, msg.id,
                                                                                       msg.started)):
            self.sounds.append({"name": msg.playing, "kind": msg.kind, "id": msg.id, "started": msg.started,
                                "until": msg.until, "text": msg.text[:120]})
        await self._publish_state_if_changed()

    # --- screen and lamps --------------------------------------------------------------------------
    @on("interaction.screen")
    async def on_screen(self, msg: ScreenRequest) -> None:
        await self.show(msg)

    async def show(self, msg: ScreenRequest) -> None:
        now = self.clock.now()
        self.screen = ScreenRequest(t=msg.t, title=msg.title, text=msg.text, image=msg.image, lit=list(msg.lit),
                                    source=msg.source)
        await self.publish("hw.screen", ScreenRequest(t=now, title=msg.title, text=msg.text, image=msg.image,
                                                      lit=list(msg.lit)))
        await self.publish("hw.lamps", ButtonLamps(t=now, lit=list(msg.lit)))
        self.counts["screens"] += 1
        await self._publish_state_if_changed()

    # --- the camera head ---------------------------------------------------------------------------
    @on("interaction.pantilt")
    async def on_pantilt(self, msg: PanTiltRequest) -> None:
        try:
            await self.point(msg)
        except InvalidInput as e:
            self._reject("interaction.pantilt", e, msg)

    async def point(self, msg: PanTiltRequest) -> None:
        self.head.set(msg, self.clock.now())
        self.counts["pantilt"] += 1
        await self.steer_head()

    @on("localize.belief", latest_only=True)
    def on_belief(self, msg: Belief) -> None:
        p = msg.pose
        self.pose.on_belief((p.x, p.y, p.theta), msg.t)

    @on("odom", latest_only=True)
    def on_odom(self, msg: Odometry) -> None:
        self.pose.on_odom((msg.x, msg.y, msg.theta), msg.t)

    @on("plan.path", latest_only=True)
    def on_path(self, msg: PlanPath) -> None:
        self.path = msg

    @on("hw.pantilt", latest_only=True)
    def on_head_state(self, msg: PanTiltState) -> None:
        self.pantilt = msg

    def travel(self, pose: tuple[float, float, float] | None) -> float | None:
        """The desired direction of travel (world, rad): along the current path, else None."""
        p = self.path
        if pose is None or p is None or p.state != "ok" or self.clock.now() - p.t > self.settings.path_stale_s:
            return None
        return travel_direction(p.points, pose, self.settings.lookahead_m)

    @periodic("head_period")
    async def steer_head(self) -> None:
        """Send the head the angles the directive wants now (the robot moves, the target stays put)."""
        pose = self.pose.now()
        tgt = self.head.target(self.clock.now(), pose, self.travel(pose))
        self.head_target = tgt
        if tgt is None:
            return
        band = math.radians(self.settings.head_deadband_deg)
        if self._sent is not None and abs(tgt.pan - self._sent[0]) < band and abs(tgt.tilt - self._sent[1]) < band:
            return
        self._sent = (tgt.pan, tgt.tilt)
        await self.publish("hw.pantilt.cmd", PanTiltCommand(t=self.clock.now(), pan=tgt.pan, tilt=tgt.tilt))
        self.counts["head_commands"] += 1

    # --- state -------------------------------------------------------------------------------------
    def state(self) -> InteractionState:
        return InteractionState(t=self.clock.now(), screen=self.screen, speaker=self.speaker, pantilt=self.pantilt,
                                last_button=self.last_button)

    def _key(self) -> tuple:
        sp, sc = self.speaker, self.screen
        tgt = self._sent
        return ((sc.title, sc.text, sc.image, tuple(sc.lit)) if sc else None,
                (sp.playing, sp.id, sp.started) if sp else None,
                (round(tgt[0], 2), round(tgt[1], 2)) if tgt else None, self.last_button)

    async def _publish_state_if_changed(self) -> None:
        key = self._key()
        if key != self._state_key:
            self._state_key = key
            await self.publish("interaction.state", self.state())

    @periodic("state_period")
    async def publish_state(self) -> None:
        self._state_key = self._key()
        await self.publish("interaction.state", self.state())

    def sound_view(self) -> dict:
        sp = self.speaker
        return {"playing": sp.model_dump(mode="json") if sp and sp.playing else None,
                "played": list(self.sounds)[::-1], "requested": list(self.requests)[::-1]}

    def pantilt_view(self) -> dict:
        d = self.head.active(self.clock.now())
        tgt = self.head_target
        return {"directive": d.model_dump(mode="json", exclude={"seq"}),
                "target": None if tgt is None else {"pan": tgt.pan, "tilt": tgt.tilt, "reachable": tgt.reachable,
                                                    "mode": tgt.mode},
                "head": self.pantilt.model_dump(mode="json") if self.pantilt else None,
                "pose": self.pose.now()}

    def figures(self) -> dict:
        return {**self.counts, "rejections": list(self.rejections)[-5:],
                "directive": self.head.active(self.clock.now()).mode, "last_button": self.last_button}

    def report(self) -> dict:
        r = super().report()
        r.update({k: v for k, v in self.counts.items()})
        return r


def make_node(bus: Bus, clock: Clock, settings: InteractionSettings | None = None) -> InteractionNode:
    return InteractionNode(bus, clock, settings)
