"""The supervisor behind `rhino up`, `rhino down`, `rhino status` (CARMEN's proccontrol, STYLE lesson 7).

It keeps a process table (desired state, pid, health, restarts), starts the embedded Redis (the
on-board bus in database 0, the off-board bus in database 1) unless RHINO_ONBOARD_REDIS /
RHINO_OFFBOARD_REDIS name servers, starts the services of compose/museum.toml in
dependency order (each once its dependencies' `/health` is ok), restarts a crashed service with backoff, and on Ctrl-C,
SIGTERM or `rhino down` stops everything in reverse order, Redis last. Children die with it even if
it is killed (PR_SET_PDEATHSIG). State for `rhino status` and `rhino down` is in var/run/.
"""

from __future__ import annotations

import ctypes
import json
import os
import secrets
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import httpx

from compose.deployment import ROOT, Deployment, ServiceSpec, load_deployment
from compose.redis_server import RedisServer, start_redis_server

HEALTH_TIMEOUT = 90.0        # s a service may take to become healthy (the first run compiles numba kernels)
BACKOFF = (0.5, 1.0, 2.0, 4.0, 8.0, 15.0)
REDIS_TIMEOUT = 60.0         # s a restarted redis-server may take to load its append-only file
STABLE_AFTER = 60.0          # s healthy after which the backoff starts over
START_HEALTH_TIMEOUT = 2.0   # s a starting service's /health may take (a busy machine answers late)
# the public web service's WebSockets: the sans-I/O implementation (bench/web.py: 1,000 viewers p50 63 ms
# against 1.25 s with the legacy one on a loaded machine), no per-client compression of the one frame, and
# frames from the public above 64 KiB close the connection (smaller malformed ones are ignored and counted)
PUBLIC_WS_ARGS = ["--ws", "websockets-sansio", "--ws-per-message-deflate", "false", "--ws-max-size", "65536"]


def _die_with_parent() -> None:
    """In the child, before exec: receive SIGTERM when the supervisor dies, however it dies."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass
    os.setpgrp()  # Ctrl-C reaches only the supervisor, which stops children in order


def var_dir() -> Path:
    return Path(os.environ.get("RHINO_VAR_DIR", ROOT / "var")).resolve()


def state_file(vdir: Path | None = None) -> Path:
    return (vdir or var_dir()) / "run" / "supervisor.json"


@dataclass
class Proc:
    spec: ServiceSpec
    port: int
    popen: subprocess.Popen | None = None
    started: float = 0.0
    healthy_since: float | None = None
    restarts: int = 0
    failures: int = 0            # consecutive, for the backoff
    next_start: float = 0.0
    state: str = "stopped"       # stopped | starting | healthy | crashed

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def pid(self) -> int | None:
        return self.popen.pid if self.popen is not None else None


class Supervisor:
    def __init__(self, deployment: Deployment, vdir: Path | None = None, port_offset: int = 0,
                 env: dict[str, str] | None = None, out=sys.stdout, only: list[str] | None = None) -> None:
        self.dep = deployment
        self.vdir = vdir or var_dir()
        self.logdir = self.vdir / "log"
        self.env = dict(os.environ if env is None else env)
        # one clock epoch for the whole deployment, so that scaled clocks agree between processes
        self.env.setdefault("RHINO_CLOCK_EPOCH", f"{time.time():.6f}")
        self.out = out
        specs = deployment.ordered()
        if only:
            wanted = set(only)
            for s in reversed(specs):       # dependents first: dependencies of dependencies too
                if s.name in wanted:
                    wanted |= set(s.depends)
            if len({s.host for s in specs if s.name in wanted}) > 1:   # both sides: the router joins them
                wanted |= {s.name for s in specs if s.role == "link"}
            specs = [s for s in specs if s.name in wanted]
        self.procs = [Proc(s, s.port + port_offset) for s in specs]
        self.redis: RedisServer | None = None
        self.redis_urls: tuple[str, str] = ("", "")
        self._stopping = False
        self._log = None

    # --- output --------------------------------------------------------------------------------
    def say(self, text: str) -> None:
        stamp = time.strftime("%H:%M:%S")
        print(text, file=self.out, flush=True)
        if self._log is not None:
            self._log.write(f"{stamp} {text}\n")
            self._log.flush()

    def write_state(self) -> None:
        path = state_file(self.vdir)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.snapshot(), indent=1))
        tmp.replace(path)

    def snapshot(self) -> dict:
        web = next((p for p in self.procs if p.spec.name == self.dep.web), None)
        return {
            "supervisor": {"pid": os.getpid(), "deployment": str(self.dep.path), "var_dir": str(self.vdir)},
            "redis": {"pid": self.redis.proc.pid if self.redis else None, "onboard": self.redis_urls[0],
                      "offboard": self.redis_urls[1], "embedded": self.redis is not None},
            "web": f"{web.url}/" if web else None,
            "services": {p.spec.name: {"pid": p.pid, "port": p.port, "url": p.url, "host": p.spec.host,
                                       "state": p.state, "started": p.started, "restarts": p.restarts}
                         for p in self.procs},
        }

    # --- redis ---------------------------------------------------------------------------------
    def start_redis(self) -> None:
        on, off = self.env.get("RHINO_ONBOARD_REDIS"), self.env.get("RHINO_OFFBOARD_REDIS")
        if on or off:
            # two named servers are the two buses; one named alone serves both sides (the router idles)
            self.redis_urls = (on or off, off or on)
            self.say(f"using Redis {self.redis_urls[0]} (on-board) and {self.redis_urls[1]} (off-board)")
            return
        # a new run starts from empty buses; within the run the append-only file brings them back after a
        # restart of Redis (kill -9 or `rhino chaos`): nothing acknowledged is lost with it
        for old in (self.vdir / "redis").glob("appendonly*"):
            old.unlink()
        self.redis = start_redis_server(self.vdir / "redis", preexec_fn=_die_with_parent, persist=True)
        # one embedded server holds both buses as two databases; the router joins them (DESIGN §5)
        self.redis_urls = (f"{self.redis.url}/0", f"{self.redis.url}/1")
        self.say(f"embedded redis-server pid {self.redis.proc.pid} on {self.redis.url} "
                 f"(on-board bus /0, off-board bus /1)")

    # --- processes -----------------------------------------------------------------------------
    def child_env(self, p: Proc) -> dict[str, str]:
        env = dict(self.env)
        env.update({"RHINO_ONBOARD_REDIS": self.redis_urls[0], "RHINO_OFFBOARD_REDIS": self.redis_urls[1],
                    "RHINO_SIDE": p.spec.host, "RHINO_SERVICE": p.spec.name, "RHINO_VAR_DIR": str(self.vdir),
                    "PYTHONUNBUFFERED": "1"})
        # every service is its own process on a few cores: threaded BLAS would only contend
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        env.setdefault("OMP_NUM_THREADS", "1")
        for d in self.procs:  # every service knows where the others answer
            env[f"RHINO_URL_{d.spec.name.upper()}"] = d.url
        env.update(p.spec.env)
        pp = env.get("PYTHONPATH", "")
        env["PYTHONPATH"] = str(ROOT) + (os.pathsep + pp if pp else "")
        return env

    def spawn(self, p: Proc) -> None:
        self.logdir.mkdir(parents=True, exist_ok=True)
        log = open(self.logdir / f"{p.spec.name}.log", "ab")
        log.write(f"\n=== {time.strftime('%Y-%m-%d %H:%M:%S')} starting {p.spec.name} on port {p.port}\n".encode())
        log.flush()
        host = "0.0.0.0" if p.spec.role == "public" else "127.0.0.1"   # only the web face is public (DESIGN §8)
        cmd = [sys.executable, "-m", "uvicorn", p.spec.app, "--host", host, "--port", str(p.port),
               "--log-level", "warning", "--no-access-log", "--timeout-graceful-shutdown", "5"]
        if p.spec.role == "public":
            cmd += PUBLIC_WS_ARGS
        p.popen = subprocess.Popen(cmd, cwd=str(ROOT), env=self.child_env(p), stdout=log, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        log.close()
        p.started = time.time()
        p.state = "starting"
        p.healthy_since = None
        self.write_state()

    def check_health(self, p: Proc, timeout: float = 0.5) -> bool:
        try:
            r = httpx.get(f"{p.url}/health", timeout=timeout)
            return r.status_code == 200 and r.json().get("status") == "ok"
        except (httpx.HTTPError, ValueError):
            return False

    def tail_log(self, p: Proc, n: int = 8) -> str:
        try:
            lines = (self.logdir / f"{p.spec.name}.log").read_text(errors="replace").splitlines()
        except FileNotFoundError:
            return ""
        return "\n".join("    " + line for line in lines[-n:])

    # --- lifecycle -----------------------------------------------------------------------------
    def up(self) -> bool:
        """Start Redis and every service, each as soon as its dependencies are healthy (so services on separate
        branches of the dependency graph start side by side); True if all became healthy."""
        self.vdir.mkdir(parents=True, exist_ok=True)
        self.logdir.mkdir(parents=True, exist_ok=True)
        self._log = open(self.logdir / "supervisor.log", "a")
        t0 = time.monotonic()
        self.start_redis()
        self.write_state()
        ours = {p.spec.name for p in self.procs}
        settled: dict[str, bool] = {}          # name -> became healthy (False: failed to)
        waiting = list(self.procs)             # in dependency order
        starting: dict[str, float] = {}        # name -> deadline for its /health
        while (waiting or starting) and not self._stopping:
            for p in [p for p in waiting if all(d in settled for d in p.spec.depends if d in ours)]:
                waiting.remove(p)
                self.spawn(p)
                starting[p.spec.name] = time.monotonic() + HEALTH_TIMEOUT
            for p in [p for p in self.procs if p.spec.name in starting]:
                exited = p.popen is not None and p.popen.poll() is not None
                if not exited and self.check_health(p, timeout=START_HEALTH_TIMEOUT):
                    p.state, p.healthy_since = "healthy", time.monotonic()
                    self.write_state()
                    settled[p.spec.name] = True
                    del starting[p.spec.name]
                    self.say(f"  {p.spec.name:<12} healthy  pid {p.pid:<7} {p.url}")
                elif exited:
                    self._failed_start(p)
                    settled[p.spec.name] = False
                    del starting[p.spec.name]
                elif time.monotonic() > starting[p.spec.name]:
                    # slow (a loaded machine, a first numba compile), not dead: its dependents start anyway and
                    # the monitor marks it healthy when it answers; killing it would only start it over
                    settled[p.spec.name] = False
                    del starting[p.spec.name]
                    self.say(f"  {p.spec.name:<12} not healthy after {HEALTH_TIMEOUT:.0f} s; still starting")
            time.sleep(0.1)
        if self._stopping:
            return False
        self.print_table(time.monotonic() - t0)
        return all(settled.values())

    def _failed_start(self, p: Proc) -> None:
        """A service that exited before it became healthy: left to the monitor's restart with backoff."""
        p.state = "crashed"
        p.failures += 1
        p.next_start = time.monotonic() + BACKOFF[0]
        self.say(f"  {p.spec.name:<12} FAILED to become healthy; last lines of "
                 f"{self.logdir / (p.spec.name + '.log')}:\n{self.tail_log(p)}")
        self.write_state()

    def print_table(self, took: float) -> None:
        self.say("")
        self.say(f"{'service':<12} {'host':<9} {'port':>5}  {'state':<8} {'pid':>7}")
        for p in self.procs:
            self.say(f"{p.spec.name:<12} {p.spec.host:<9} {p.port:>5}  {p.state:<8} {p.pid or '-':>7}")
        web = next((p for p in self.procs if p.spec.name == self.dep.web), None)
        self.say(f"\nup in {took:.1f} s. Web page: {web.url + '/' if web else '(no web service listed)'}")
        token = self.env.get("RHINO_OPERATOR_TOKEN", "")
        if web and token:
            self.say(f"Operator page: {web.url}/operator.html#token={token}  (RHINO_OPERATOR_TOKEN={token})")
        self.say("Stop with Ctrl-C or `rhino down`; `rhino status` shows health.")

    def monitor_once(self) -> None:
        now = time.monotonic()
        for p in self.procs:
            if p.popen is not None and p.popen.poll() is not None and p.state != "crashed":
                code = p.popen.returncode
                p.state = "crashed"
                stable = p.healthy_since is not None and now - p.healthy_since > STABLE_AFTER
                p.failures = 0 if stable else p.failures + 1
                delay = BACKOFF[min(max(p.failures - 1, 0), len(BACKOFF) - 1)]
                p.next_start = now + delay
                self.say(f"{time.strftime('%H:%M:%S')} {p.spec.name} (pid {p.pid}) exited with code {code}; "
                         f"restarting in {delay:.1f} s")
                self.write_state()
            elif p.state == "crashed" and now >= p.next_start:
                p.restarts += 1
                self.say(f"{time.strftime('%H:%M:%S')} restarting {p.spec.name} (restart {p.restarts})")
                self.spawn(p)
            elif p.state == "starting" and self.check_health(p, timeout=1.0):
                p.state = "healthy"
                p.healthy_since = now
                self.say(f"{time.strftime('%H:%M:%S')} {p.spec.name} healthy again (pid {p.pid})")
                self.write_state()
        if self.redis is not None and self.redis.proc.poll() is not None and not self._stopping:
            self.say("the embedded redis-server died; restarting it on the same port")
            try:     # loading the append-only file of a busy bus may take a while on a loaded machine
                self.redis = start_redis_server(self.vdir / "redis", port=self.redis.port,
                                                preexec_fn=_die_with_parent, persist=True, timeout=REDIS_TIMEOUT)
            except RuntimeError as e:       # tried again at the next look; the services wait for it
                self.say(f"redis-server did not come back: {e}")
            self.write_state()

    def run(self) -> int:
        def stop_signal(signum, frame):
            self._stopping = True

        signal.signal(signal.SIGINT, stop_signal)
        signal.signal(signal.SIGTERM, stop_signal)
        try:
            self.up()
            while not self._stopping:
                self.monitor_once()
                time.sleep(0.1)
        finally:
            self.down()
        return 0

    def down(self) -> None:
        self._stopping = True
        self.say("stopping services")
        for p in reversed(self.procs):
            if p.popen is not None and p.popen.poll() is None:
                p.popen.terminate()
        deadline = time.monotonic() + 8.0
        for p in reversed(self.procs):
            if p.popen is None:
                continue
            try:
                p.popen.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.say(f"{p.spec.name} did not stop in time; killing it")
                p.popen.kill()
                p.popen.wait()
            p.state = "stopped"
        if self.redis is not None:
            self.redis.stop()
            self.say("redis-server stopped")
        try:
            state_file(self.vdir).unlink()
        except FileNotFoundError:
            pass
        self.say("all stopped")
        if self._log is not None:
            self._log.close()
            self._log = None


# --- commands that talk to a running supervisor --------------------------------------------------

def _alive(pid: int | None) -> bool:
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie is not alive
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return True


def read_state(vdir: Path | None = None) -> dict | None:
    try:
        return json.loads(state_file(vdir).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def status(vdir: Path | None = None) -> dict:
    st = read_state(vdir)
    if st is None or not _alive(st["supervisor"]["pid"]):
        return {"running": False, "services": {}}
    out = {"running": True, "supervisor_pid": st["supervisor"]["pid"], "web": st.get("web"),
           "redis": st["redis"], "services": {}}
    now = time.time()
    with httpx.Client(timeout=0.5) as client:
        for name, s in st["services"].items():
            health = "down"
            if _alive(s["pid"]):
                try:
                    r = client.get(f"{s['url']}/health")
                    health = r.json().get("status", "?") if r.headers.get("content-type", "").startswith(
                        "application/json") else f"http {r.status_code}"
                except httpx.HTTPError:
                    health = "unreachable"
            out["services"][name] = {"health": health, "pid": s["pid"], "port": s["port"], "host": s["host"],
                                     "uptime_s": round(now - s["started"], 1) if s["started"] else 0.0,
                                     "restarts": s["restarts"], "url": s["url"]}
    return out


def print_status(st: dict, out=sys.stdout) -> None:
    if not st["running"]:
        print("rhino is not running (start it with `rhino up`)", file=out)
        return
    print(f"supervisor pid {st['supervisor_pid']}; web page {st['web']}", file=out)
    print(f"{'service':<12} {'host':<9} {'health':<11} {'pid':>7} {'uptime':>9} {'restarts':>8}", file=out)
    for name, s in st["services"].items():
        print(f"{name:<12} {s['host']:<9} {s['health']:<11} {s['pid'] or '-':>7} {s['uptime_s']:>8.0f}s "
              f"{s['restarts']:>8}", file=out)


def down(vdir: Path | None = None, timeout: float = 20.0, out=sys.stdout) -> int:
    """Stop a running supervisor and everything it started; clean up after one that died."""
    st = read_state(vdir)
    if st is None:
        print("rhino is not running", file=out)
        return 0
    pid = st["supervisor"]["pid"]
    if _alive(pid):
        os.kill(pid, signal.SIGTERM)
        deadline = time.monotonic() + timeout
        while _alive(pid) and time.monotonic() < deadline:
            time.sleep(0.1)
    # whatever is left (the supervisor was killed, or did not stop in time) is stopped here
    leftovers = [s["pid"] for s in st["services"].values()] + [st["redis"].get("pid")]
    for p in leftovers:
        if _alive(p):
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
    if _alive(pid):
        os.kill(pid, signal.SIGKILL)
    try:
        state_file(vdir).unlink()
    except FileNotFoundError:
        pass
    print("rhino stopped", file=out)
    return 0


def main_up(port_offset: int = 0, only: list[str] | None = None, deployment: str | None = None) -> int:
    existing = read_state()
    if existing is not None and _alive(existing["supervisor"]["pid"]):
        print(f"rhino is already running (supervisor pid {existing['supervisor']['pid']}); "
              f"`rhino status` shows it, `rhino down` stops it", file=sys.stderr)
        return 1
    dep = load_deployment(deployment) if deployment else load_deployment()
    env = dict(os.environ)
    # the operator's token for this run (DESIGN §8), unless one is given; the demo is on unless RHINO_DEMO=0
    env.setdefault("RHINO_OPERATOR_TOKEN", secrets.token_urlsafe(18))
    env.setdefault("RHINO_DEMO", "1")
    return Supervisor(dep, port_offset=port_offset, only=only, env=env).run()
