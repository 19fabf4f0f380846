"""The deployment file (compose/museum.toml): every service, its host, port and dependencies."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FILE = ROOT / "compose" / "museum.toml"
HOSTS = ("onboard", "offboard")


class DeploymentError(ValueError):
    """A deployment file that cannot be used; names the file and the field."""


@dataclass(frozen=True)
class ServiceSpec:
    name: str
    host: str                 # onboard | offboard: which bus the service is on (DESIGN §5)
    app: str                  # uvicorn import path, module:attribute
    node: str                 # module:factory used by the in-process lockstep deployment
    port: int
    depends: tuple[str, ...] = ()
    role: str = ""            # e.g. "hardware" for the simulator that stands in for the robot's body
    env: dict[str, str] = field(default_factory=dict)

    @property
    def side(self) -> str:
        return self.host


@dataclass(frozen=True)
class Deployment:
    name: str
    path: Path
    web: str                  # the service whose root page is the web page
    services: dict[str, ServiceSpec]

    def ordered(self) -> list[ServiceSpec]:
        """Services in dependency order (a dependency before what depends on it)."""
        done: list[str] = []
        visiting: set[str] = set()

        def visit(n: str, chain: tuple[str, ...]) -> None:
            if n in done:
                return
            if n in visiting:
                raise DeploymentError(f"{self.path.name}: services.{n}.depends: expected no cycle, got "
                                      f"{' -> '.join(chain + (n,))}")
            visiting.add(n)
            for d in self.services[n].depends:
                visit(d, chain + (n,))
            visiting.discard(n)
            done.append(n)

        for n in self.services:
            visit(n, ())
        return [self.services[n] for n in done]


def load_deployment(path: str | Path = DEFAULT_FILE) -> Deployment:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise DeploymentError(f"{path}: no such deployment file") from None
    except tomllib.TOMLDecodeError as e:
        raise DeploymentError(f"{path.name}: expected valid TOML, got {e}") from None
    name = path.name
    services: dict[str, ServiceSpec] = {}
    raw = data.get("services")
    if not isinstance(raw, dict) or not raw:
        raise DeploymentError(f"{name}: services: expected a table of services, got {raw!r}")
    ports: dict[int, str] = {}
    for sname, s in raw.items():
        where = f"{name}: services.{sname}"
        if not isinstance(s, dict):
            raise DeploymentError(f"{where}: expected a table, got {s!r}")
        unknown = set(s) - {"host", "app", "node", "port", "depends", "role", "env"}
        if unknown:
            raise DeploymentError(f"{where}: expected keys host, app, node, port, depends, role, env; "
                                  f"got unknown {sorted(unknown)}")
        host = s.get("host")
        if host not in HOSTS:
            raise DeploymentError(f"{where}.host: expected one of {HOSTS}, got {host!r}")
        port = s.get("port")
        if not isinstance(port, int) or not 1024 <= port <= 65000:
            raise DeploymentError(f"{where}.port: expected an integer port 1024..65000, got {port!r}")
        if port in ports:
            raise DeploymentError(f"{where}.port: expected a free port, got {port} (used by {ports[port]})")
        ports[port] = sname
        for key in ("app", "node"):
            v = s.get(key)
            if not isinstance(v, str) or ":" not in v:
                raise DeploymentError(f"{where}.{key}: expected 'module:attribute', got {v!r}")
        deps = s.get("depends", [])
        if not isinstance(deps, list) or not all(isinstance(d, str) for d in deps):
            raise DeploymentError(f"{where}.depends: expected a list of service names, got {deps!r}")
        env = s.get("env", {})
        if not isinstance(env, dict):
            raise DeploymentError(f"{where}.env: expected a table of strings, got {env!r}")
        services[sname] = ServiceSpec(sname, host, s["app"], s["node"], port, tuple(deps), str(s.get("role", "")),
                                      {str(k): str(v) for k, v in env.items()})
    for s in services.values():
        for d in s.depends:
            if d not in services:
                raise DeploymentError(f"{name}: services.{s.name}.depends: expected known services, got {d!r}")
    web = data.get("deployment", {}).get("web", "")
    if web and web not in services:
        raise DeploymentError(f"{name}: deployment.web: expected a service name, got {web!r}")
    dep = Deployment(str(data.get("deployment", {}).get("name", path.stem)), path, web, services)
    dep.ordered()
    return dep
