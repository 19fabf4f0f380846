"""rhino chaos: faults under `rhino up` while web users ask for tours and a viewer watches (issue 18, §6).

The supervisor of `rhino up` runs the museum on its own ports and var directory. Then, for M minutes: a
random service is killed with SIGKILL every so often (the supervisor restarts it) — first `plan` while the
robot drives, then `tasks` with a request sent while it is down —, Redis is restarted once (its
append-only file keeps the streams), and the radio link is cut (the router's POST /link outage). A client
asks for tours on the public path (POST /api/requests, retried under the same Idempotency-Key until
acknowledged), a viewer watches /ws/live. The report: requests sent / acknowledged / served / lost (an
acknowledged request that tasks does not know at the end), collisions and hazard entries (the simulator's
truth), the longest time without a pose on the on-board bus, each restart's time.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import secrets
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

from compose.deploy.statistics import collision_table, collisions, robot_collisions
from shared.museum import load_default_museum

# what a web tour needs, and the router that joins the two buses (interaction, detection, pic_server and the
# recorder are not on that path: tasks' directives to them wait on the bus)
ROBOT_PATH = ("sim", "base", "laser", "localize", "map", "plan", "colli", "tasks", "web_position", "router")
NEVER_KILLED = ("sim",)        # the robot's body and the museum, not a module of the software


@dataclass(frozen=True)
class Fault:
    t: float                   # s after the start of the chaos
    kind: str                  # kill | redis | link
    target: str = ""
    duration: float = 0.0      # link: how long the outage lasts


def plan_faults(seed: int, seconds: float, kill_every: float, services: list[str]) -> list[Fault]:
    """The fault schedule after the first drive: `tasks` killed first, then random services every `kill_every`
    s (±30 %), one Redis restart at 45 % of the run and a link cut at 70 %; all over by the last 20 s, which
    are left to settle."""
    rng = np.random.default_rng(seed)
    victims = [s for s in services if s not in NEVER_KILLED]
    end = seconds - 20.0
    out: list[Fault] = []
    t = min(10.0, 0.1 * seconds)
    first = [s for s in ("tasks",) if s in victims]
    while t < end:
        target = first.pop(0) if first else str(rng.choice(victims))
        out.append(Fault(round(t, 3), "kill", target))
        t += kill_every * float(rng.uniform(0.7, 1.3))
    out.append(Fault(round(0.45 * seconds, 3), "redis"))
    if "router" in services:
        out.append(Fault(round(0.7 * seconds, 3), "link", "router", round(min(10.0, 0.1 * seconds), 3)))
    return sorted(out, key=lambda f: f.t)


@dataclass
class Request:
    n: int
    key: str
    body: dict
    sent_t: float
    attempts: int = 0
    request_id: str = ""
    acked_t: float | None = None
    tasks_down: bool = False   # acknowledged while tasks was down (killed, not yet healthy)
    outcome: str = ""          # served | failed | open | lost (at the end)


@dataclass
class Figures:
    kills: list[dict] = field(default_factory=list)
    redis_restart_s: float | None = None
    link_cut_s: float = 0.0
    pose_gap_s: float = 0.0
    viewer_frames: int = 0
    viewer_gap_s: float = 0.0
    viewer_reconnects: int = 0


class Chaos:
    def __init__(self, minutes: float, seed: int, kill_every: float = 15.0, request_every: float = 6.0,
                 port_offset: int = 2000, scale: float = 1.0, only: tuple[str, ...] = ROBOT_PATH,
                 settle_s: float = 20.0, out=sys.stdout) -> None:
        from compose.deployment import load_deployment
        from compose.supervisor import Supervisor, var_dir

        self.seconds = 60.0 * minutes
        self.settle_s = settle_s
        self.seed = seed
        self.request_every = request_every
        self.out = out
        self.rng = np.random.default_rng([seed, 0xC4A05])
        self.vdir = Path(tempfile.mkdtemp(prefix="rhino-chaos-"))
        (self.vdir / "cache").symlink_to((var_dir() / "cache").resolve(), target_is_directory=True)
        env = dict(os.environ, RHINO_DEMO="0", RHINO_OPERATOR_TOKEN=secrets.token_urlsafe(12),
                   RHINO_CLOCK_SCALE=str(scale), RHINO_TASKS_CAMERA_STOP_S="2")
        env.pop("RHINO_ONBOARD_REDIS", None)
        env.pop("RHINO_OFFBOARD_REDIS", None)
        (self.vdir / "log").mkdir(parents=True, exist_ok=True)
        self.sup = Supervisor(load_deployment(), vdir=self.vdir, port_offset=port_offset, env=env,
                              out=open(self.vdir / "log" / "chaos-supervisor.out", "w"), only=list(only))
        self.names = [p.spec.name for p in self.sup.procs]
        self.kill_every = kill_every
        self.faults = plan_faults(seed, self.seconds, kill_every, self.names)
        self.requests: list[Request] = []
        self.fig = Figures()
        self.down: dict[str, float] = {}           # service -> killed at (until healthy again)
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.send_now = threading.Event()
        self.t0 = 0.0
        self.t_faults = 0.0        # when the scheduled faults start (after the first drive)
        self.first_drive: dict = {}
        self.first_goal: list[float] = [0.0, 0.0, 0.0]
        self.first_reached_s: float | None = None
        self.rest_started = False  # the faults after the first drive (and the client's further requests) began
        self.sim_t0 = 0.0          # the simulator's clock at self.t0 (contacts are stamped with it)

    # --- helpers -------------------------------------------------------------------------------
    def say(self, text: str) -> None:
        print(f"[{time.monotonic() - self.t0:6.1f} s] {text}" if self.t0 else text, file=self.out, flush=True)

    def url(self, name: str) -> str:
        return next(p.url for p in self.sup.procs if p.spec.name == name)

    def healthy(self, name: str, timeout: float = 0.5) -> bool:
        try:
            return httpx.get(f"{self.url(name)}/health", timeout=timeout).status_code == 200
        except httpx.HTTPError:
            return False

    def status(self, name: str) -> dict:
        try:
            r = httpx.get(f"{self.url(name)}/status", timeout=2.0)
            return r.json() if r.status_code == 200 else {}
        except (httpx.HTTPError, ValueError):
            return {}

    def _driving(self) -> bool:
        try:
            v = httpx.get(f"{self.url('sim')}/truth", timeout=2.0).json().get("v", 0.0)
        except (httpx.HTTPError, ValueError):
            return False
        return self.status("plan").get("state") == "ok" and abs(float(v)) > 0.05

    # --- the supervisor ------------------------------------------------------------------------
    def _supervise(self) -> None:
        while not self.stop.is_set():
            try:
                self.sup.monitor_once()
            except (OSError, RuntimeError) as e:       # the supervision goes on whatever one look met
                self.say(f"supervisor: {type(e).__name__}: {e}")
            time.sleep(0.1)

    # --- faults --------------------------------------------------------------------------------
    def _faults(self) -> None:
        for f in self.faults:
            while not self.stop.is_set() and time.monotonic() - self.t_faults < f.t:
                time.sleep(0.05)
            if self.stop.is_set():
                return
            if f.kind == "kill":
                self._kill(f.target)
            elif f.kind == "redis":
                self._restart_redis()
            elif f.kind == "link":
                r = httpx.post(f"{self.url('router')}/link", json={"outage": True, "outage_s": f.duration},
                               timeout=5)
                self.fig.link_cut_s += f.duration if r.status_code == 200 else 0.0
                self.say(f"link cut for {f.duration:.0f} s ({r.status_code})")

    def _to_goal(self) -> float | None:
        """Straight-line distance (simulator truth) from the robot to the first request's exhibit, m."""
        try:
            p = httpx.get(f"{self.url('sim')}/truth", timeout=2.0).json()["pose"]
        except (httpx.HTTPError, ValueError, KeyError):
            return None
        return round(math.hypot(p["x"] - self.first_goal[0], p["y"] - self.first_goal[1]), 2)

    def _first_drive(self, timeout: float) -> None:
        """kill -9 of plan while the robot drives to the first request's exhibit (the nearest one): the faults'
        window starts then; the other faults follow once plan is back with the goal it had (resumed from
        plan.goal), and the robot must get there all the same (watched by `_first_watch`)."""
        t = time.monotonic()
        driving = False
        while time.monotonic() - t < timeout and not self.stop.is_set():
            driving = self._driving()
            if driving:
                break
            time.sleep(0.2)
        self.say("the robot drives to the first exhibit" if driving else "the robot does not drive yet")
        at_kill = self._to_goal()
        self.t_faults = time.monotonic()
        self._kill("plan")
        while "plan" in self.down and time.monotonic() - t < 2 * timeout and not self.stop.is_set():
            time.sleep(0.2)
        at_restart = self._to_goal()
        time.sleep(0.5)
        st = self.status("plan")
        self.first_drive = {"driving_when_killed": driving, "goal_reached_after_s": None,
                            "plan_back": {"state": st.get("state"), "goals": st.get("goals"),
                                          "resumed": st.get("resumed", {})},
                            "to_goal_m": {"at_kill": at_kill, "plan_back": at_restart, "end": None}}

    def _rest_after_first_drive(self, timeout: float) -> None:
        """The other faults come once the first exhibit is explained (or `timeout` after plan's kill), in what is
        left of the faults' window (a minute at least), so that they test the restarts, not that drive."""
        while self.first_reached_s is None and time.monotonic() - self.t_faults < timeout and not self.stop.is_set():
            time.sleep(0.2)
        done = time.monotonic() - self.t_faults
        rest = max(60.0, self.seconds - done)
        self.faults = [Fault(round(f.t + done, 3), f.kind, f.target, f.duration)
                       for f in plan_faults(self.seed, rest, self.kill_every, self.names)]
        self.seconds = done + rest
        self.rest_started = True
        self.say(f"{rest:.0f} s of faults from now: " + ", ".join(f"{f.kind} {f.target}@{f.t:.0f}s"
                                                                  for f in self.faults))

    def _first_watch(self) -> None:
        """When the first request (the drive on which plan was killed) is explained, s after plan's kill."""
        while not self.stop.is_set():
            r = self.requests[0] if self.requests else None
            if self.t_faults and r is not None and r.acked_t is not None and self._outcome(r) == "served":
                self.first_reached_s = round(time.monotonic() - self.t_faults, 1)
                self.say(f"first exhibit explained {self.first_reached_s} s after plan's kill")
                return
            time.sleep(1.0)

    def _kill(self, name: str) -> None:
        proc = next(p for p in self.sup.procs if p.spec.name == name)
        pid = proc.pid
        if pid is None or proc.state != "healthy":
            self.say(f"{name} is not up; not killed")
            return
        t = time.monotonic()
        with self.lock:
            self.down[name] = t
        os.kill(pid, signal.SIGKILL)
        self.say(f"kill -9 {name} (pid {pid})")
        if name == "tasks":
            self.send_now.set()               # a request while tasks is down
        threading.Thread(target=self._await_restart, args=(name, t, pid), daemon=True).start()

    def _await_restart(self, name: str, t: float, pid: int) -> None:
        proc = next(p for p in self.sup.procs if p.spec.name == name)
        while not self.stop.is_set():
            if proc.pid not in (None, pid) and self.healthy(name, 0.3):
                dt = time.monotonic() - t
                with self.lock:
                    self.down.pop(name, None)
                self.fig.kills.append({"service": name, "t": round(t - self.t0, 2), "restart_s": round(dt, 2)})
                self.say(f"{name} healthy again after {dt:.1f} s")
                return
            time.sleep(0.1)
        self.fig.kills.append({"service": name, "t": round(t - self.t0, 2), "restart_s": None})

    def _restart_redis(self) -> None:
        from compose.redis_server import _ping

        red = self.sup.redis
        t = time.monotonic()
        red.proc.send_signal(signal.SIGTERM)      # an orderly restart: the append-only file is synced
        self.say("restarting redis")
        while not self.stop.is_set():
            cur = self.sup.redis
            if cur is not red and _ping(cur.port):
                self.fig.redis_restart_s = round(time.monotonic() - t, 2)
                self.say(f"redis back after {self.fig.redis_restart_s:.1f} s")
                return
            time.sleep(0.05)

    # --- the web client ------------------------------------------------------------------------
    def _client(self, exhibits: list[str]) -> None:
        web = self.url("web_position")
        n = 0
        next_t = time.monotonic()
        with httpx.Client(timeout=5.0) as c:
            while not self.stop.is_set() and (not self.rest_started or time.monotonic() - self.t_faults
                                              < self.seconds - 20.0):
                # during the first drive only its one request (the robot must drive to that exhibit)
                if (time.monotonic() >= next_t and (n == 0 or self.rest_started)) or self.send_now.is_set():
                    self.send_now.clear()
                    n += 1
                    ex = exhibits[0] if n == 1 else str(self.rng.choice(exhibits))
                    self.requests.append(Request(n, f"chaos-{self.seed}-{n}",
                                                 {"user": f"chaos{n}", "items": [{"exhibit": ex}]},
                                                 time.monotonic()))
                    next_t = time.monotonic() + self.request_every * float(self.rng.uniform(0.5, 1.5))
                for r in self.requests:
                    if r.acked_t is None and time.monotonic() - r.sent_t >= 2.0 * r.attempts:
                        self._try(c, web, r)
                time.sleep(0.1)
            for r in self.requests:           # the last ones: until acknowledged or the settling is over
                deadline = time.monotonic() + 15.0
                while r.acked_t is None and time.monotonic() < deadline:
                    self._try(c, web, r)
                    if r.acked_t is None:
                        time.sleep(1.0)

    def _try(self, c: httpx.Client, web: str, r: Request) -> None:
        r.attempts += 1
        try:
            resp = c.post(f"{web}/api/requests", json=r.body, headers={"Idempotency-Key": r.key})
        except httpx.HTTPError:
            return
        if resp.status_code == 202:
            r.request_id = resp.json()["request_id"]
            r.acked_t = time.monotonic()
            with self.lock:
                r.tasks_down = "tasks" in self.down
            if r.tasks_down:
                self.say(f"request {r.n} acknowledged while tasks is down")

    # --- observers -----------------------------------------------------------------------------
    def _pose_watch(self) -> None:
        import redis

        last_id, last_change = None, time.monotonic()
        while not self.stop.is_set():
            try:
                cl = redis.Redis.from_url(self.sup.redis_urls[0], socket_timeout=0.5, socket_connect_timeout=0.5)
                rows = cl.xrevrange("localize.belief", count=1)
                cl.close()
                rid = rows[0][0] if rows else None
            except redis.RedisError:
                rid = last_id
            now = time.monotonic()
            if rid != last_id:
                last_id, last_change = rid, now
            self.fig.pose_gap_s = max(self.fig.pose_gap_s, now - last_change)
            time.sleep(0.1)

    def _viewer(self) -> None:
        from websockets.exceptions import WebSocketException
        from websockets.sync.client import connect

        url = self.url("web_position").replace("http://", "ws://") + "/ws/live"
        last_pose = time.monotonic()
        while not self.stop.is_set():
            try:
                with connect(url, open_timeout=3, close_timeout=1) as ws:
                    while not self.stop.is_set():
                        try:
                            frame = json.loads(ws.recv(timeout=1.0))
                        except TimeoutError:
                            frame = {}
                        now = time.monotonic()
                        if frame.get("type") == "state":
                            self.fig.viewer_frames += 1
                            if frame.get("pose"):
                                last_pose = now
                        self.fig.viewer_gap_s = max(self.fig.viewer_gap_s, now - last_pose)
            except (OSError, WebSocketException, ValueError):
                self.fig.viewer_reconnects += 1
                self.fig.viewer_gap_s = max(self.fig.viewer_gap_s, time.monotonic() - last_pose)
                time.sleep(0.5)

    # --- the run -------------------------------------------------------------------------------
    def run(self, first_drive_s: float = 150.0) -> dict:
        t_up = time.monotonic()
        ok = self.sup.up()
        deadline = time.monotonic() + 180.0        # a slow start (a loaded machine) is waited for, as `rhino up` does
        while not ok and time.monotonic() < deadline:
            self.sup.monitor_once()
            ok = all(p.state == "healthy" for p in self.sup.procs)
            time.sleep(0.2)
        if not ok:
            self.sup.down()
            raise RuntimeError(f"rhino up failed; see {self.vdir / 'log'}")
        up_s = time.monotonic() - t_up
        museum = httpx.get(f"{self.url('web_position')}/api/exhibits", timeout=5).json()["exhibits"]
        home = load_default_museum().home
        # first the nearest exhibit at least 4 m from home (the drive on which plan is killed), then any
        def dist(e: dict) -> float:
            d = math.hypot(e["approach"][0] - home[0], e["approach"][1] - home[1])
            return d if d >= 4.0 else 1e3 + d
        exhibits = [e["id"] for e in sorted(museum, key=dist)]
        self.first_goal = next(e["approach"] for e in museum if e["id"] == exhibits[0])
        self.t0 = time.monotonic()
        try:
            self.sim_t0 = float(httpx.get(f"{self.url('sim')}/health", timeout=5).json()["t"])
        except (httpx.HTTPError, ValueError, KeyError):
            self.sim_t0 = time.time()
        self.say(f"up in {up_s:.0f} s; {self.seconds:.0f} s of faults from plan's kill on the first drive on, "
                 f"seed {self.seed}")
        threads = [threading.Thread(target=fn, args=args, daemon=True, name=fn.__name__)
                   for fn, args in ((self._supervise, ()), (self._client, (exhibits,)), (self._pose_watch, ()),
                                    (self._viewer, ()), (self._first_watch, ()), (self._faults, ()))]
        for th in threads[:5]:
            th.start()
        try:
            if "plan" in self.names:
                self._first_drive(first_drive_s)
                self._rest_after_first_drive(first_drive_s)
            else:
                self.t_faults, self.rest_started = time.monotonic(), True
            threads[5].start()
            while time.monotonic() - self.t_faults < self.seconds:
                time.sleep(0.2)
            threads[1].join(timeout=60)           # the client's last retries
            return self._account(up_s)
        finally:
            self.stop.set()
            for th in threads:
                if th.is_alive():
                    th.join(timeout=5)
            self.sup.down()

    def _outcome(self, r: Request) -> str:
        """What tasks knows of an acknowledged request: served, failed (skipped), open, lost (404) or "" (no answer)."""
        try:
            resp = httpx.get(f"{self.url('tasks')}/requests/{r.request_id}", timeout=5.0)
        except httpx.HTTPError:
            return ""
        if resp.status_code == 404:
            return "lost"
        if resp.status_code != 200:
            return ""
        states = [it["state"] for it in resp.json()["items"]]
        if all(s == "explained" for s in states):
            return "served"
        return "failed" if all(s in ("explained", "skipped", "cancelled") for s in states) else "open"

    def _collision_row(self, c: dict) -> dict:
        """One collision: when (s from the start of the run), what, whose doing, and which services were down."""
        t = round(float(c["t"]) - self.sim_t0, 2)
        down = sorted({k["service"] for k in self.fig.kills
                       if k["t"] <= t <= k["t"] + (k["restart_s"] if k["restart_s"] is not None else 1e9)})
        return {"t": t, "what": c["what"], "id": str(c["id"]), "by": c["by"],
                "robot_v": round(float(c.get("robot_v", 0.0)), 3), "down": down}

    def _account(self, up_s: float) -> dict:
        # tasks (restarted, maybe) takes what waits on the stream; the first request's drive (plan killed on
        # the way) may still be going on: up to settle_s for both
        deadline = time.monotonic() + self.settle_s
        while True:
            for r in self.requests:
                if r.acked_t is not None and r.outcome not in ("served", "failed"):
                    r.outcome = merge_outcome(r.outcome, self._outcome(r))
            unsure = [r for r in self.requests if r.acked_t is not None and r.outcome in ("lost", "")]
            first = "served" if self.first_reached_s is not None or not self.requests else self.requests[0].outcome
            if (not unsure and first in ("served", "failed")) or time.monotonic() > deadline:
                break
            time.sleep(1.0)
        truth = self.status("sim")
        try:
            world = httpx.get(f"{self.url('sim')}/truth", timeout=5.0).json()
        except (httpx.HTTPError, ValueError):
            world = {}
        # contacts merged into collisions and judged (who moved toward whom) as `rhino deploy` does
        cols = collisions(world.get("contacts", []))
        table = collision_table(cols)
        kinds = {k: v for k, v in table.items() if v}
        if self.first_drive:
            self.first_drive["goal_reached_after_s"] = self.first_reached_s
            self.first_drive["to_goal_m"]["end"] = self._to_goal()
        plan, tasks_st = self.status("plan"), self.status("tasks")
        acked = [r for r in self.requests if r.acked_t is not None]
        down_acked = [r for r in acked if r.tasks_down]
        restarts: dict[str, list[float | None]] = {}
        for k in sorted(self.fig.kills, key=lambda k: k["t"]):
            restarts.setdefault(k["service"], []).append(k["restart_s"])
        out = {
            "minutes": self.seconds / 60.0, "seed": self.seed, "up_s": round(up_s, 1),
            "requests_sent": len(self.requests), "requests_acknowledged": len(acked),
            "requests_served": sum(r.outcome == "served" for r in acked),
            "requests_failed": sum(r.outcome == "failed" for r in acked),
            "requests_open": sum(r.outcome == "open" for r in acked),
            "requests_lost": sum(r.outcome in ("lost", "") for r in acked),
            "requests_unacknowledged": len(self.requests) - len(acked),
            "acknowledged_while_tasks_down": len(down_acked),
            "taken_after_tasks_back": sum(r.outcome in ("served", "failed", "open") for r in down_acked),
            "collisions": robot_collisions(table),
            "contacts": truth.get("contacts"), "hazard_entries": truth.get("hazard_entries"),
            "longest_without_pose_onboard_s": round(self.fig.pose_gap_s, 2),
            "viewer_frames": self.fig.viewer_frames, "viewer_longest_gap_s": round(self.fig.viewer_gap_s, 2),
            "viewer_reconnects": self.fig.viewer_reconnects,
            "kills": len(self.fig.kills), "restart_s": restarts,
            "redis_restart_s": self.fig.redis_restart_s, "link_cut_s": self.fig.link_cut_s,
            "first_request": self.requests[0].outcome if self.requests else None, "first_drive": self.first_drive,
            "collisions_by_kind": kinds, "distance_m": round(float(world.get("distance", 0.0)), 2),
            "collision_list": [self._collision_row(c) for c in cols],
            "end": {"plan": plan.get("state"), "tasks": tasks_st.get("text"), "mode": tasks_st.get("mode"),
                    "current": tasks_st.get("current")},
        }
        out["lost"] = [{"n": r.n, "id": r.request_id, "attempts": r.attempts, "tasks_down": r.tasks_down,
                        "acked_at_s": round(r.acked_t - self.t0, 1), "answer": "404" if r.outcome else "none"}
                       for r in acked if r.outcome in ("lost", "")]
        out["chaos_requests_lost"] = out["requests_lost"]
        return out


def merge_outcome(prev: str, new: str) -> str:
    """A request's outcome after one more look: no answer ("", tasks busy or restarting: a GET timed out) keeps
    what tasks last said; any answer (a 404 too) replaces it. Issue 18: a 5 s stall of tasks' event loop in the
    last look of the accounting had turned two requests that tasks held ("open") into "lost"."""
    return new if new else prev


def print_report(r: dict, out=sys.stdout) -> None:
    print(f"\nchaos {r['minutes']:.1f} min, seed {r['seed']} (up in {r['up_s']:.0f} s)", file=out)
    print(f"requests: {r['requests_sent']} sent, {r['requests_acknowledged']} acknowledged, "
          f"{r['requests_served']} served, {r['requests_failed']} failed, {r['requests_open']} still open, "
          f"{r['requests_lost']} LOST; {r['acknowledged_while_tasks_down']} acknowledged while tasks was down, "
          f"{r['taken_after_tasks_back']} of them taken", file=out)
    print(f"collisions {r['collisions']}, hazard entries {r['hazard_entries']}; longest without a pose on board "
          f"{r['longest_without_pose_onboard_s']:.1f} s; viewer {r['viewer_frames']} frames, longest gap "
          f"{r['viewer_longest_gap_s']:.1f} s, {r['viewer_reconnects']} reconnects", file=out)
    print(f"redis restarted in {r['redis_restart_s']} s; link cut {r['link_cut_s']:.0f} s", file=out)
    for name, ts in r["restart_s"].items():
        print(f"  {name:<12} restarted in " + ", ".join("never" if t is None else f"{t:.1f} s" for t in ts),
              file=out)


def _chaos(args: argparse.Namespace) -> int:
    only = tuple(s for s in args.only.split(",") if s) if args.only else ROBOT_PATH
    ch = Chaos(args.minutes, args.seed, kill_every=args.kill_every, request_every=args.request_every,
               port_offset=args.port_offset, scale=args.scale, only=only, settle_s=args.settle)
    report = ch.run()
    print_report(report)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    print(json.dumps(report))
    return 0 if report["requests_lost"] == 0 else 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("chaos", help="kill -9 services, restart Redis, cut the link while web users ask for tours")
    p.add_argument("--minutes", type=float, default=2.0, help="length of the faults' run (after start-up)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--kill-every", type=float, default=15.0, help="mean s between two kills")
    p.add_argument("--request-every", type=float, default=6.0, help="mean s between two web requests")
    p.add_argument("--port-offset", type=int, default=2000, help="added to every port (beside a `rhino up`)")
    p.add_argument("--scale", type=float, default=1.0, help="RHINO_CLOCK_SCALE of the run")
    p.add_argument("--only", default="", help="services to run (default: what a tour needs, and the router)")
    p.add_argument("--settle", type=float, default=20.0, help="s after the faults for the accounting")
    p.add_argument("--json", default=None, help="write the figures to this file (bench/deployment.py reads it)")
    p.set_defaults(func=_chaos)
