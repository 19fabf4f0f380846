"""The museum's visitors: who they are, where they want to go and how hard they push (paper §1, §5.3).

Every visitor is a physical disc in the world (`sim.world`); this module decides, once per step and
for the whole crowd at once in one numba kernel, the velocity each one *wants*. The world turns it
into a bounded force, so people push but never teleport. Behaviours (paper §1, §5.3: visitors
crowd the robot, block its way on purpose, line up like a wall, try to push it toward the
staircase):

- ``wander``: walk to a random exhibit along its flow field, linger 5-60 s, pick another; now and
  then carry a stool found nearby and put it down at the next exhibit (§1: stools left "close to
  exhibits");
- ``follow``: stay ~1-1.5 m behind the robot;
- ``crowd``: stand in a ring 0.6-1.2 m around it;
- ``block``: stand ~0.8-1.2 m ahead of it, in its way;
- ``wall``: line up side by side, ~1.5-2.5 m ahead, across its heading;
- ``herd``: stand on the robot's side away from the staircase and push it toward it.

Rare events (arrivals, new targets, stools) are handled in Python with the crowd's own Generator.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numba
import numpy as np

from shared.museum import Museum, distance_to_segments, points_in_polygon, polygon_edges
from sim.navfield import (
    NavGrid,
    cell_of,
    distance_field,
    flow_field,
    sample_scalar,
    sample_vector,
    sources_near,
)

BEHAVIOURS = ("wander", "follow", "crowd", "block", "wall", "herd")
WANDER, FOLLOW, CROWD, BLOCK, WALL, HERD = range(6)
CHALLENGERS = (BLOCK, WALL, HERD)    # §5.3: out to "break the system", they do not make room at the horn
DEFAULT_MIX = {"wander": 0.8, "follow": 0.1, "crowd": 0.05, "block": 0.05}

WALKING, LINGERING = 0, 1            # wander phases
APPROACHING, PRESSING = 0, 1         # herd phases
EV_NONE, EV_ARRIVED, EV_LINGER_DONE, EV_TIMEOUT = 0, 1, 2, 3

# Steering gains (desired-velocity terms, m/s per m of error).
K_ARRIVE = 1.2          # approach a spot near the robot: slow down as it gets close
K_SEPARATE = 1.5        # keep a little personal space from other people and stools
K_WALL = 3.0            # step away from a wall one is about to brush
K_ROBOT = 3.0           # do not walk into the robot unless one means to
SEPARATION_GAP = 0.2    # m between two bodies' surfaces below which people edge apart
WALL_GAP = 0.3          # m between body and solid below which people edge away
ROBOT_GAP = 0.1         # m to the robot's surface that non-pushing visitors keep
LOOKAHEAD = 3.0         # s ahead a walker sees that it would run into the robot
PASS_GAP = 0.3          # m to the robot's surface at which walkers pass it
FAR_FROM_ROBOT = 3.0    # m of walking distance beyond which robot-seekers follow the robot's flow field
DETOUR = 1.0            # m by which the walking distance may exceed the straight one before they do too
HERD_STATION_IN = 0.4   # m: a herder this close to its station starts pressing ...
HERD_STATION_OUT = 0.7  # ... and stops pressing (to walk round again) only beyond this
ARRIVALS_KEPT = 10_000  # arrivals remembered (a 47-hour run would otherwise keep ~200,000)


@dataclass(frozen=True)
class VisitorParams:
    """Who the visitors are (bodies, speeds) and how they behave; units m, kg, s."""

    radius: tuple[float, float] = (0.22, 0.28)
    mass: tuple[float, float] = (60.0, 80.0)
    speed: tuple[float, float] = (0.6, 1.4)       # preferred walking speed
    hurry: float = 1.2                            # robot-seekers walk at least this fast
    max_acc: float = 3.0                          # force bound = mass * max_acc (a firm push, ~200 N)
    tau: float = 0.25                             # s, how quickly a walker reaches its desired velocity
    linger: tuple[float, float] = (5.0, 60.0)     # s at an exhibit
    walk_timeout: float = 120.0                   # s before a stuck wanderer gives up on its exhibit
    exhibit_reach: float = 1.1                    # m from the exhibit (or its case) where people stand
    follow: tuple[float, float] = (1.0, 1.5)
    crowd: tuple[float, float] = (0.6, 1.2)
    block: tuple[float, float] = (0.8, 1.2)
    wall: tuple[float, float] = (1.5, 2.5)
    spacing: float = 0.6                          # m between neighbours in a wall or a block
    wall_reform: float = 1.0                      # m the robot moves (or 30° it turns) before a wall re-forms
    push_speed: float = 0.8                       # m/s a herder presses toward the staircase
    stool_pick: float = 0.2                       # chance a wanderer leaving an exhibit takes a nearby stool
    stool_reach: float = 1.0                      # m: how near a stool must be to be taken
    horn_heed: float = 0.0                        # chance a visitor in the robot's way makes room at its horn
    horn_reach: float = 4.0                       # m ahead of the robot (and 1.5 m to its sides) the horn asks
    horn_yield_s: float = 8.0                     # s a heeding visitor stands aside before going on


def counts_from_mix(count: int, mix: dict[str, float] | None) -> dict[str, int]:
    """Split `count` visitors by behaviour fractions (largest remainder); validates names and values."""
    if not isinstance(count, int | np.integer) or count < 0:
        raise ValueError(f"visitors: expected a count >= 0, got {count!r}")
    mix = DEFAULT_MIX if mix is None else mix
    if not isinstance(mix, dict) or not mix:
        raise ValueError(f"mix: expected a dict behaviour -> fraction, names from {BEHAVIOURS}, got {mix!r}")
    for name, f in mix.items():
        if name not in BEHAVIOURS:
            raise ValueError(f"mix: expected behaviours from {BEHAVIOURS}, got {name!r}")
        if not isinstance(f, int | float) or not math.isfinite(f) or f < 0:
            raise ValueError(f"mix[{name!r}]: expected a fraction >= 0, got {f!r}")
    total = float(sum(mix.values()))
    if total <= 0:
        raise ValueError(f"mix: expected fractions with a positive sum, got {mix!r}")
    names = [b for b in BEHAVIOURS if b in mix]
    exact = [count * mix[b] / total for b in names]
    counts = [int(math.floor(e)) for e in exact]
    # Largest remainder, ties broken by the order of BEHAVIOURS: deterministic.
    order = sorted(range(len(names)), key=lambda k: (-(exact[k] - counts[k]), k))
    for k in order[:count - sum(counts)]:
        counts[k] += 1
    return dict(zip(names, counts, strict=True))


@dataclass(frozen=True)
class ExhibitFields:
    """Per exhibit: what counts as standing at it and how to walk there (T fields on the nav grid)."""

    ids: tuple[str, ...]
    objects: tuple[tuple[np.ndarray, ...], ...]   # polygons of each exhibit (footprint, its case or plate)
    centres: np.ndarray                           # (T, 2)
    dist: np.ndarray                              # (T, ny, nx) float32 walking distance to the zone, m
    flow: np.ndarray                              # (T, ny, nx, 2) float32 walking direction


def build_exhibit_fields(museum: Museum, nav: NavGrid, reach: float) -> ExhibitFields:
    """One Dijkstra per exhibit from the cells within `reach` of it (its footprint and any case or plate)."""
    ids, objects, centres, dists, flows = [], [], [], [], []
    for e in museum.exhibits:
        polys = [e.footprint] if len(e.footprint) else []
        polys += [g.polygon for g in (*museum.glass_cases, *museum.plates)
                  if points_in_polygon(np.array([e.position]), g.polygon)[0]]
        src = sources_near(nav, polys, e.position, reach)
        if not src.any():
            src = sources_near(nav, polys, e.position, 2.0 * reach)
        if not src.any():
            continue  # nowhere to stand near it: not a wandering target
        d = distance_field(nav, src)
        ids.append(e.id)
        objects.append(tuple(polys))
        centres.append(e.position)
        dists.append(d.astype(np.float32))
        flows.append(flow_field(d))
    ny, nx = nav.grid.shape
    return ExhibitFields(
        tuple(ids), tuple(objects), np.array(centres, dtype=np.float64).reshape(-1, 2),
        np.array(dists, dtype=np.float32).reshape(-1, ny, nx),
        np.array(flows, dtype=np.float32).reshape(-1, ny, nx, 2))


@dataclass
class Action:
    """What the crowd asks the world to do with a stool: pick it up or put it down at (x, y)."""

    kind: str            # "pick" | "drop"
    visitor: int
    stool: int
    exhibit: int = -1    # for a drop on arrival: the exhibit (field index) to put it down near


class Crowd:
    """The visitors' minds: behaviour, targets and timers as arrays, one kernel call per step."""

    def __init__(self, museum: Museum, nav: NavGrid, fields: ExhibitFields, count: int,
                 mix: dict[str, float] | None, rng: np.random.Generator,
                 params: VisitorParams | None = None, t: float = 0.0) -> None:
        self.params = params or VisitorParams()
        self.nav = nav
        self.fields = fields
        self.rng = rng
        self._gp = nav.params
        p = self.params
        counts = counts_from_mix(count, mix)
        beh = np.concatenate([np.full(c, BEHAVIOURS.index(b), dtype=np.int64) for b, c in counts.items()]
                             or [np.zeros(0, dtype=np.int64)])
        n = len(beh)
        self.n = n
        self.behaviour = beh
        self._seekers = bool((beh != WANDER).any())     # anyone who walks toward the robot (its flow field)
        self._names: tuple[str, ...] | None = None       # behaviour_names, made at the first call
        self.radius = rng.uniform(*p.radius, n)
        self.mass = rng.uniform(*p.mass, n)
        pref = rng.uniform(*p.speed, n)
        self.vmax = np.where(beh == WANDER, pref, np.maximum(pref, p.hurry))
        self.phase = np.zeros(n, dtype=np.int64)
        self.target = np.zeros(n, dtype=np.int64)
        self.timer = np.zeros(n)
        self.pa = np.zeros(n)
        self.pb = np.zeros(n)
        self.carry = np.full(n, -1, dtype=np.int64)
        self.events = np.zeros(n, dtype=np.int8)
        self.v_des = np.zeros((n, 2))
        # Wanderers' arrivals at exhibits (for tests and statistics), the most recent ones only.
        self.arrivals: deque[dict] = deque(maxlen=ARRIVALS_KEPT)
        self._assign_parameters(t)
        self._wall_anchor = np.zeros(3)         # x, y, theta of the line the "wall" forms across
        self._wall_ref: np.ndarray | None = None   # robot pose the wall was formed for
        self._hazards = [tuple(float(v) for v in np.asarray(h.polygon, dtype=np.float64).mean(axis=0))
                         for h in museum.hazards]     # plain floats: the nearest is looked up every step
        # Robot-seekers far away walk the robot's own flow field, recomputed when it has moved.
        self._robot_dist = np.full(nav.grid.shape, np.inf, dtype=np.float32)
        self._robot_flow = np.zeros((*nav.grid.shape, 2), dtype=np.float32)
        self._robot_field_at: tuple[float, float, float] | None = None   # (x, y, t) it was made for
        self._no_stools = np.zeros((0, 2))
        self._no_carried = np.zeros(0, dtype=np.int64)
        # §5.3: people make room when the robot blows its horn. Who heeds is drawn from a Generator of its
        # own (spawned: the crowd's own stream, hence every other seeded behaviour, stays as it was).
        self._horn_rng = rng.spawn(1)[0]
        self.yield_until = np.full(n, -np.inf)
        self.yield_to = np.zeros((n, 2))           # where each heeding visitor steps aside to

    # ---------------------------------------------------------------------------------------------
    def _assign_parameters(self, t: float) -> None:
        """Per-visitor constants of each behaviour: distances, slots in a ring, a wall or a push."""
        p, rng, beh = self.params, self.rng, self.behaviour
        for code in range(len(BEHAVIOURS)):
            idx = np.flatnonzero(beh == code)
            k = len(idx)
            if k == 0:
                continue
            slots = (np.arange(k) - (k - 1) / 2.0)
            if code == WANDER:
                if len(self.fields.ids):
                    self.target[idx] = rng.integers(0, len(self.fields.ids), k)
                self.timer[idx] = t + p.walk_timeout
            elif code == FOLLOW:
                self.pa[idx] = rng.uniform(*p.follow, k)
                self.pb[idx] = rng.uniform(-0.4, 0.4, k)
            elif code == CROWD:
                self.pa[idx] = rng.uniform(*p.crowd, k)
                self.pb[idx] = 2 * math.pi * np.arange(k) / k + rng.uniform(-0.2, 0.2, k)
            elif code == BLOCK:
                self.pa[idx] = rng.uniform(*p.block, k)
                self.pb[idx] = slots * p.spacing
            elif code == WALL:
                self.pa[idx] = rng.uniform(*p.wall)      # one distance for the whole line
                self.pb[idx] = slots * p.spacing
            elif code == HERD:
                # Stations on the robot's far side from the staircase: a front row of three touching
                # it (0°, ±58°, i.e. shoulder to shoulder), behind them rows of two pushing the first.
                pattern = ((0.0, 0), (1.0, 0), (-1.0, 0), (0.5, 1), (-0.5, 1))
                for j, v in enumerate(idx):
                    a, row = pattern[j % 5]
                    self.pb[v] = a * math.radians(58.0)
                    self.pa[v] = (row + 2 * (j // 5)) * 0.5

    def behaviour_names(self) -> list[str]:
        """Each visitor's behaviour by name, in visitor order."""
        names = self._names
        if names is None or len(names) != len(self.behaviour):
            names = self._names = tuple(BEHAVIOURS[b] for b in self.behaviour)     # fixed per crowd
        return list(names)

    # ---------------------------------------------------------------------------------------------
    def steer(self, t: float, pos: np.ndarray, robot: tuple[float, float, float, float, float],
              robot_radius: float, stools: np.ndarray | None = None,
              stool_carrier: np.ndarray | None = None, stool_radius: float = 0.2) -> list[Action]:
        """Compute `self.v_des` (N, 2) for the crowd at time t; returns stool actions for the world.

        robot = (x, y, theta, vx, vy); stools (S, 2) positions with their carriers (-1 = on the floor).
        """
        if self.n == 0:
            return []
        stools = self._no_stools if stools is None else stools
        carrier = self._no_carried if stool_carrier is None else stool_carrier
        rx, ry, rth, rvx, rvy = robot
        self._update_wall(rx, ry, rth)
        hx, hy, has_h = self._hazard_near(rx, ry)
        rob_ok = self._update_robot_field(t, rx, ry)
        pending = _steer(pos, self.radius, self.vmax, self.behaviour, self.phase, self.target, self.timer,
               self.pa, self.pb, rx, ry, rth, rvx, rvy, robot_radius, hx, hy, has_h,
               self._wall_anchor[0], self._wall_anchor[1], self._wall_anchor[2],
               self.fields.dist, self.fields.flow, self._robot_dist, self._robot_flow, rob_ok,
               self.nav.clearance, self.nav.gradient, self._gp, stools, carrier, stool_radius,
               self.params.push_speed, t, self.v_des, self.events)
        if self.params.horn_heed > 0:
            self._make_room(t, pos)
        actions: list[Action] = []
        if pending:
            actions = self._handle_events(t, pos, stools, carrier)
        return actions

    def hear_horn(self, t: float, pos: np.ndarray, robot: tuple[float, float, float], robot_radius: float
                  ) -> int:
        """The robot blew its horn (§5.3): each visitor ahead of it within horn_reach (and 1.5 m of its line)
        heeds with chance horn_heed and steps sideways off the robot's line for horn_yield_s (not the
        CHALLENGERS, who block, line up or herd it on purpose); returns how many."""
        p = self.params
        if self.n == 0 or p.horn_heed <= 0:
            return 0
        rx, ry, th = robot
        c, s = math.cos(th), math.sin(th)
        dx, dy = pos[:, 0] - rx, pos[:, 1] - ry
        ahead, side = c * dx + s * dy, -s * dx + c * dy
        asked = (ahead > -robot_radius) & (ahead < p.horn_reach) & (np.abs(side) < 1.5)
        heed = asked & (self._horn_rng.random(self.n) < p.horn_heed) & (self.yield_until < t)
        heed &= ~np.isin(self.behaviour, CHALLENGERS)
        # off the line by the robot's radius, one's own and a step more, on the side one stands (a coin if on it)
        sign = np.where(np.abs(side) > 0.05, np.sign(side), np.where(self._horn_rng.random(self.n) < 0.5, -1, 1))
        off = sign * (robot_radius + self.radius + 0.45)
        out = np.maximum(np.abs(off), np.abs(side)) * sign
        self.yield_to[heed, 0] = (rx + c * ahead - s * out)[heed]
        self.yield_to[heed, 1] = (ry + s * ahead + c * out)[heed]
        self.yield_until[heed] = t + p.horn_yield_s
        return int(heed.sum())

    def _make_room(self, t: float, pos: np.ndarray) -> None:
        """Heeding visitors walk to their spot beside the robot's line and wait there (their own wish replaced)."""
        idx = np.flatnonzero(self.yield_until > t)
        if len(idx) == 0:
            return
        d = self.yield_to[idx] - pos[idx]
        v = K_ARRIVE * d
        sp = np.hypot(v[:, 0], v[:, 1])
        cap = np.minimum(self.vmax[idx], 0.8)
        k = np.where(sp > cap, cap / np.maximum(sp, 1e-9), 1.0)
        self.v_des[idx] = v * k[:, None]

    def _update_wall(self, rx: float, ry: float, rth: float) -> None:
        """A wall forms across the robot's heading and stays put until the robot has moved on (§5.3)."""
        ref = self._wall_ref
        if ref is not None:
            moved = math.hypot(rx - ref[0], ry - ref[1])
            turned = abs((rth - ref[2] + math.pi) % (2 * math.pi) - math.pi)
            if moved < self.params.wall_reform and turned < math.radians(30.0):
                return
        members = np.flatnonzero(self.behaviour == WALL)
        dist = float(self.pa[members[0]]) if len(members) else 2.0
        self._wall_anchor[:] = (rx + dist * math.cos(rth), ry + dist * math.sin(rth), rth)
        self._wall_ref = np.array([rx, ry, rth])

    def _hazard_near(self, rx: float, ry: float) -> tuple[float, float, bool]:
        if not self._hazards:
            return 0.0, 0.0, False
        c = min(self._hazards, key=lambda c: math.hypot(c[0] - rx, c[1] - ry))     # the first nearest
        return c[0], c[1], True

    def _update_robot_field(self, t: float, rx: float, ry: float, force: bool = False) -> bool:
        """Refresh the flow field toward the robot once it moved > 0.75 m (or 2 s passed); False if unused."""
        if not self._seekers:
            return False
        at = self._robot_field_at
        if force or at is None or math.hypot(rx - at[0], ry - at[1]) > 0.75 or (
                t - at[2] > 2.0 and math.hypot(rx - at[0], ry - at[1]) > 0.2):
            g = self.nav.grid
            xs, ys = g.cell_centers()
            src = (np.hypot(xs - rx, ys - ry) <= 1.0) & self.nav.walkable()
            d = distance_field(self.nav, src)
            self._robot_dist[:] = d
            self._robot_flow[:] = flow_field(d)
            self._robot_field_at = (rx, ry, t)
        return True

    # ---------------------------------------------------------------------------------------------
    def _handle_events(self, t: float, pos: np.ndarray, stools: np.ndarray, carrier: np.ndarray
                       ) -> list[Action]:
        """Arrivals, finished lingering and timeouts of wanderers; stools picked up and put down."""
        p, rng, f = self.params, self.rng, self.fields
        actions: list[Action] = []
        for i in np.flatnonzero(self.events):
            ev = int(self.events[i])
            self.events[i] = EV_NONE
            if ev == EV_ARRIVED:
                self.phase[i] = LINGERING
                self.timer[i] = t + rng.uniform(*p.linger)
                tgt = int(self.target[i])
                self.arrivals.append({"t": t, "visitor": int(i), "exhibit": f.ids[tgt],
                                      "x": float(pos[i, 0]), "y": float(pos[i, 1])})
                if self.carry[i] >= 0:
                    actions.append(Action("drop", int(i), int(self.carry[i]), tgt))
            else:
                if ev == EV_TIMEOUT and self.carry[i] >= 0:
                    actions.append(Action("drop", int(i), int(self.carry[i])))
                self._new_target(i, t)
                if ev == EV_LINGER_DONE and self.carry[i] < 0 and len(stools) and rng.random() < p.stool_pick:
                    free = np.flatnonzero(carrier < 0)
                    if len(free):
                        d = np.hypot(stools[free, 0] - pos[i, 0], stools[free, 1] - pos[i, 1])
                        k = int(np.argmin(d))
                        if d[k] <= p.stool_reach:
                            actions.append(Action("pick", int(i), int(free[k])))
        return actions

    def _new_target(self, i: int, t: float) -> None:
        n_t = len(self.fields.ids)
        if n_t > 1:
            # A different exhibit from the one just seen.
            k = int(self.rng.integers(0, n_t - 1))
            self.target[i] = k + (k >= self.target[i])
        self.phase[i] = WALKING
        self.timer[i] = t + self.params.walk_timeout

    def exhibit_distance(self, xy: np.ndarray, target: int) -> float:
        """Distance from a point to an exhibit object (0 inside it), for dropping stools near it."""
        polys = self.fields.objects[target]
        if not polys:
            cx, cy = self.fields.centres[target]
            return float(math.hypot(xy[0] - cx, xy[1] - cy))
        return float(min(distance_to_segments(np.asarray(xy, dtype=np.float64).reshape(1, 2),
                                              polygon_edges(q)).min() for q in polys))

    def spawn_points(self, avoid: np.ndarray, avoid_radius: np.ndarray, robot_xy: tuple[float, float]
                     ) -> np.ndarray:
        """Free spawn positions (N, 2) >= 2 m from the robot and clear of the bodies in `avoid`.

        Wanderers appear anywhere on the museum's floor; visitors who care about the robot appear
        within 8 m walking distance of it (they are the ones who noticed it).
        """
        nav, rng = self.nav, self.rng
        xs, ys = nav.grid.cell_centers()
        ok = nav.interior & (nav.clearance >= 0.45) & (np.hypot(xs - robot_xy[0], ys - robot_xy[1]) >= 2.0)
        everywhere = np.column_stack([xs[ok], ys[ok]])
        if len(everywhere) == 0:
            raise ValueError("set_visitors: no free floor left to place visitors on")
        nearby = everywhere
        if (self.behaviour != WANDER).any():
            self._update_robot_field(0.0, robot_xy[0], robot_xy[1], force=True)
            near = ok & (self._robot_dist <= 8.0)
            if near.any():
                nearby = np.column_stack([xs[near], ys[near]])
        placed = np.zeros((self.n, 2))
        bodies = [np.asarray(avoid, dtype=np.float64).reshape(-1, 2)]
        radii = [np.asarray(avoid_radius, dtype=np.float64).reshape(-1)]
        for i in range(self.n):
            cand = everywhere if self.behaviour[i] == WANDER else nearby
            all_xy, all_r = np.vstack(bodies), np.concatenate(radii)
            for _ in range(200):
                c = cand[rng.integers(0, len(cand))] + rng.uniform(-0.1, 0.1, 2)
                if len(all_xy) == 0 or (np.hypot(all_xy[:, 0] - c[0], all_xy[:, 1] - c[1])
                                        > all_r + self.radius[i] + 0.05).all():
                    break
            placed[i] = c
            bodies.append(c.reshape(1, 2))
            radii.append(np.array([self.radius[i]]))
        return placed


# --------------------------------------------------------------------------------------------------
# The steering kernel
# --------------------------------------------------------------------------------------------------

@numba.njit(cache=True)
def _pass_robot(gx, gy, qx, qy, rvx, rvy, need):
    """A walker's velocity bent to pass the robot at a gap: people who are not out to challenge it see it
    coming. (qx, qy) is the walker relative to the robot; if keeping to (gx, gy) would bring it closer
    than `need` to the robot's centre within LOOKAHEAD s, a sideways velocity is added that opens the miss
    distance to `need` by the time of closest approach."""
    ux, uy = gx - rvx, gy - rvy
    uu = ux * ux + uy * uy
    if uu < 1e-6:
        return gx, gy
    tc = -(qx * ux + qy * uy) / uu
    if tc <= 0.0 or tc > LOOKAHEAD:
        return gx, gy
    mx, my = qx + ux * tc, qy + uy * tc
    miss = math.hypot(mx, my)
    if miss >= need:
        return gx, gy
    if miss > 1e-6:
        nx, ny = mx / miss, my / miss
    else:                           # head-on: step to one's right
        nx, ny = uy / math.sqrt(uu), -ux / math.sqrt(uu)
    k = (need - miss) / max(tc, 0.3)
    return gx + nx * k, gy + ny * k


@numba.njit(cache=True)
def _steer(pos, radius, vmax, beh, phase, target, timer, pa, pb, rx, ry, rth, rvx, rvy, rr,
           hx, hy, has_h, ax, ay, ath, ex_dist, ex_flow, rob_dist, rob_flow, rob_ok,
           clear, grad, gp, stools, carrier, stool_r, push, t, out, events):
    """Desired velocity of every visitor: goal term + separation + wall and robot avoidance; returns how many
    visitors have an event waiting (events != EV_NONE)."""
    n = pos.shape[0]
    ch, sh = math.cos(rth), math.sin(rth)
    ach, ash = math.cos(ath), math.sin(ath)
    n_wall = 0
    for i in range(n):
        if beh[i] == WALL:
            n_wall += 1
    for i in range(n):
        px, py = pos[i, 0], pos[i, 1]
        b = beh[i]
        gx, gy = 0.0, 0.0
        avoid_robot = True
        sep_gain = 1.0
        if b == WANDER:
            if phase[i] == LINGERING:
                if t >= timer[i]:
                    events[i] = EV_LINGER_DONE
            elif ex_dist.shape[0] > 0:
                k = target[i]
                jx, jy = cell_of(px, py, gp)
                if ex_dist[k, jy, jx] <= 0.0:
                    events[i] = EV_ARRIVED
                else:
                    dx, dy = sample_vector(ex_flow[k], px, py, gp)
                    gx, gy = dx * vmax[i], dy * vmax[i]
                    gx, gy = _pass_robot(gx, gy, px - rx, py - ry, rvx, rvy, rr + radius[i] + PASS_GAP)
                    if t >= timer[i]:
                        events[i] = EV_TIMEOUT
        else:
            pressing = False
            ffx, ffy = rvx, rvy        # robot-relative spots move with the robot
            if b == FOLLOW:
                tx = rx - ch * pa[i] - sh * pb[i]
                ty = ry - sh * pa[i] + ch * pb[i]
            elif b == CROWD:
                tx = rx + pa[i] * math.cos(pb[i])
                ty = ry + pa[i] * math.sin(pb[i])
            elif b == BLOCK:
                tx = rx + ch * pa[i] - sh * pb[i]
                ty = ry + sh * pa[i] + ch * pb[i]
            elif b == WALL:
                tx = ax - ash * pb[i]
                ty = ay + ach * pb[i]
                ffx, ffy = 0.0, 0.0
            else:  # HERD
                if has_h:
                    ux, uy = rx - hx, ry - hy
                else:
                    ux, uy = -ch, -sh    # no staircase: push the robot forward from behind
                un = math.hypot(ux, uy)
                if un < 1e-6:
                    ux, uy, un = -ch, -sh, 1.0
                ux, uy = ux / un, uy / un
                c, s = math.cos(pb[i]), math.sin(pb[i])
                ux, uy = c * ux - s * uy, s * ux + c * uy
                reach = rr + radius[i] + 0.03 + pa[i]
                tx, ty = rx + ux * reach, ry + uy * reach
                d_st = math.hypot(tx - px, ty - py)
                if d_st < HERD_STATION_IN or (phase[i] == PRESSING and d_st < HERD_STATION_OUT):
                    phase[i] = PRESSING
                    pressing = True
                    # Press through the robot's centre at walking pace and slide back to one's
                    # own slot round it (pressing off-centre makes a hand slip sideways).
                    ex, ey = tx - px, ty - py
                    along = ex * ux + ey * uy
                    gx = -ux * push + 2.0 * K_ARRIVE * (ex - along * ux)
                    gy = -uy * push + 2.0 * K_ARRIVE * (ey - along * uy)
                    avoid_robot = False
                    sep_gain = 0.3
                else:
                    phase[i] = APPROACHING
            if not pressing:
                used_field = False
                if rob_ok:
                    jx, jy = cell_of(px, py, gp)
                    fd = rob_dist[jy, jx]
                    dr = math.hypot(rx - px, ry - py)
                    if math.isfinite(fd) and (fd > FAR_FROM_ROBOT or fd - dr > DETOUR):
                        dx, dy = sample_vector(rob_flow, px, py, gp)
                        if dx != 0.0 or dy != 0.0:
                            gx, gy = dx * vmax[i], dy * vmax[i]
                            used_field = True
                if not used_field:
                    ex, ey = tx - px, ty - py
                    gx, gy = ffx + K_ARRIVE * ex, ffy + K_ARRIVE * ey
                    # Is the robot in the way to the spot? Then walk round it, keeping a gap.
                    el = math.hypot(ex, ey)
                    qx, qy = rx - px, ry - py
                    ql = math.hypot(qx, qy)
                    if el > 1e-6 and ql > 1e-6:
                        s_along = (qx * ex + qy * ey) / el
                        perp = abs(qx * ey - qy * ex) / el
                        ring = rr + radius[i] + 0.15
                        if 0.0 < s_along < el and perp < ring:
                            side = 1.0 if (qx * ey - qy * ex) >= 0.0 else -1.0
                            tanx, tany = -side * qy / ql, side * qx / ql
                            radial = ql - ring
                            gx = tanx * vmax[i] + qx / ql * radial * K_ARRIVE
                            gy = tany * vmax[i] + qy / ql * radial * K_ARRIVE
        # Personal space from other visitors and from stools on the floor.
        sx, sy = 0.0, 0.0
        # (the squared distance first: hypot only for the few within reach, the same sums)
        for j in range(n):
            if j == i:
                continue
            dx, dy = px - pos[j, 0], py - pos[j, 1]
            lim = radius[i] + radius[j] + SEPARATION_GAP
            if dx * dx + dy * dy > lim * lim * (1.0 + 1e-9):
                continue
            d = math.hypot(dx, dy)
            if 1e-9 < d < lim:
                sx += dx / d * (lim - d)
                sy += dy / d * (lim - d)
        for j in range(stools.shape[0]):
            if carrier[j] >= 0:
                continue
            dx, dy = px - stools[j, 0], py - stools[j, 1]
            lim = radius[i] + stool_r + SEPARATION_GAP
            if dx * dx + dy * dy > lim * lim * (1.0 + 1e-9):
                continue
            d = math.hypot(dx, dy)
            if 1e-9 < d < lim:
                sx += dx / d * (lim - d)
                sy += dy / d * (lim - d)
        gx += K_SEPARATE * sep_gain * sx
        gy += K_SEPARATE * sep_gain * sy
        # Keep off walls, exhibits, cases and plates.
        c = sample_scalar(clear, px, py, gp) - radius[i]
        if c < WALL_GAP:
            wx, wy = sample_vector(grad, px, py, gp)
            gx += wx * K_WALL * (WALL_GAP - c)
            gy += wy * K_WALL * (WALL_GAP - c)
        if avoid_robot:
            dx, dy = px - rx, py - ry
            d = math.hypot(dx, dy)
            lim = rr + radius[i] + ROBOT_GAP
            if 1e-9 < d < lim:
                gx += dx / d * K_ROBOT * (lim - d)
                gy += dy / d * K_ROBOT * (lim - d)
        sp = math.hypot(gx, gy)
        if sp > vmax[i]:
            gx, gy = gx * vmax[i] / sp, gy * vmax[i] / sp
        out[i, 0] = gx
        out[i, 1] = gy
    pending = 0
    for i in range(n):
        if events[i] != EV_NONE:
            pending += 1
    return pending
