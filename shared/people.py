"""The one definition of "is this a person" (§3.1.7, §5.3): laser endpoints the map does not explain,
clustered into people, and people followed over time (position, velocity, how long each has stood still).

The unexpected endpoints come from the inverse of the entropy gain filter (localize's label 2: a reading
that raises the belief's entropy by more than γ and is shorter than the map allows), so people are found
whether or not they move, and while the robot moves; a track survives a few scans without a reading
(occlusion, beams the localizer skipped), so a visitor who stands still stays found. Pure numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from shared.people_kernels import people_parts

_ADD = np.add.reduce

@dataclass(frozen=True)
class PeopleParams:
    """What a person looks like to the laser and how people move (m, s)."""

    gap: float = 0.35            # consecutive endpoints (scan order) farther apart: a different person
    min_points: int = 2          # fewer endpoints: noise, not a person
    max_width: float = 1.2       # a cluster wider than this is not people (a wall, a mislocalized scan)
    person_width: float = 0.65   # a narrower one is one person; a wider one is split (people side by side)
    body_radius: float = 0.2     # the centre lies about this far behind the seen surface
    gate: float = 0.7            # a detection this close to a track's prediction continues it
    max_speed: float = 2.0       # people walk no faster; faster looking motion is a mismatch
    alpha: float = 0.6           # position gain of the alpha-beta filter
    beta: float = 0.25           # velocity gain
    still_speed: float = 0.2     # slower than this counts as standing still
    keep_s: float = 1.5          # a track unseen this long is dropped
    confirm_hits: int = 2        # detections before a track is reported
    object_radius: float = 0.196  # a round thing whose near side fits a circle smaller than this on average is
    #                               furniture (a stool, 0.2 m, fits ~0.187 m), not a person (>= 0.22 m fits >= 0.205)
    size_points: int = 5         # endpoints a group needs for its circle fit to count
    size_fits: int = 6           # fits a track needs before its size decides


def cluster_endpoints(xy: np.ndarray, gap: float) -> np.ndarray:
    """Labels (N,) splitting endpoints given in scan order into groups: a new group wherever two consecutive
    points lie more than `gap` apart (the scan wraps round: the last group may continue the first)."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    step = np.hypot(*np.diff(p, axis=0).T)
    labels = np.concatenate([[0], np.cumsum(step > gap)]).astype(np.int64)
    if len(p) > 2 and labels[-1] > 0 and math.hypot(*(p[-1] - p[0])) <= gap:
        labels[labels == labels[-1]] = 0
        labels = np.unique(labels, return_inverse=True)[1].astype(np.int64)
    return labels


def fit_radius(pts: np.ndarray) -> float:
    """The radius of the circle that fits points on an arc best (algebraic least squares, Kasa)."""
    x, y = pts[:, 0], pts[:, 1]
    n = len(x)
    mx, my = _ADD(x) / n, _ADD(y) / n             # x.mean(), y.mean() bit for bit, without their overhead
    u, v = x - mx, y - my
    z = u * u + v * v
    # The normal equations of [u v 1] s = z: u and v sum to zero, so they split into a 2 x 2 system for the
    # centre and s2 = mean(z) (a tenth of lstsq's time: this runs for every group of every scan).
    suu, suv, svv = float(u @ u), float(u @ v), float(v @ v)
    det = suu * svv - suv * suv
    if det > 1e-9 * suu * svv and det > 0.0:
        suz, svz = float(u @ z), float(v @ z)
        sol = ((suz * svv - svz * suv) / det, (svz * suu - suz * suv) / det, float(_ADD(z) / n))
    else:       # (nearly) collinear points: the least-norm solution
        sol = np.linalg.lstsq(np.column_stack([u, v, np.ones(len(u))]), z, rcond=None)[0]
    cx, cy = sol[0] / 2.0, sol[1] / 2.0
    return float(math.sqrt(max(sol[2] + cx * cx + cy * cy, 0.0)))


def people_from_endpoints(xy: np.ndarray, sensor: tuple[float, float], params: PeopleParams = PeopleParams(),
                          with_size: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """People (M, 2) from unexpected endpoints (N, 2, scan order, world frame) seen from `sensor`: each group
    of at least min_points and at most max_width across, its centre body_radius behind the seen surface.
    with_size: also each one's fitted radius (M,), NaN with fewer than size_points endpoints."""
    p = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
    labels = cluster_endpoints(p, params.gap)
    if not len(labels):
        return (np.zeros((0, 2)), np.zeros(0)) if with_size else np.zeros((0, 2))
    # groups in label order, each split where consecutive points jump most, every part's mean: one numba pass
    q, means, starts, ends, ok = people_parts(p, labels, int(params.min_points), float(params.max_width),
                                              float(params.person_width))
    if not ok:       # a width too near its limit to be sure libm's hypot decides as Python's would
        return _people_numpy(p, labels, sensor, params, with_size)
    sx, sy = (float(v) for v in sensor)
    out, size = [], []
    for (cx, cy), a, b in zip(means.tolist(), starts.tolist(), ends.tolist(), strict=True):
        dx, dy = cx - sx, cy - sy
        n = math.hypot(dx, dy)
        out.append((cx + (dx / n) * params.body_radius, cy + (dy / n) * params.body_radius) if n > 1e-9
                   else (cx, cy))
        size.append(fit_radius(q[a:b]) if b - a >= params.size_points else math.nan)
    people = np.asarray(out, dtype=np.float64).reshape(-1, 2)
    return (people, np.asarray(size, dtype=np.float64)) if with_size else people


def _people_numpy(p: np.ndarray, labels: np.ndarray, sensor: tuple[float, float], params: PeopleParams,
                  with_size: bool) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """people_from_endpoints in numpy, group by group (what the numba pass does, with Python's hypot)."""
    order = np.argsort(labels, kind="stable")       # each group's points in scan order: p[labels == k]
    ends = np.flatnonzero(np.diff(labels[order])) + 1
    sx, sy = (float(v) for v in sensor)
    out, size = [], []
    for idx in np.split(order, ends):
        if len(idx) < params.min_points:
            continue
        pts = p[idx]
        if _width(pts) > params.max_width:
            continue
        for part in split_people(pts, params.person_width):
            if len(part) < params.min_points:
                continue
            c = _ADD(part, axis=0) / len(part)        # part.mean(axis=0), bit for bit
            cx, cy = float(c[0]), float(c[1])
            dx, dy = cx - sx, cy - sy
            n = math.hypot(dx, dy)
            out.append((cx + (dx / n) * params.body_radius, cy + (dy / n) * params.body_radius) if n > 1e-9
                       else (cx, cy))
            size.append(fit_radius(part) if len(part) >= params.size_points else math.nan)
    people = np.asarray(out, dtype=np.float64).reshape(-1, 2)
    return (people, np.asarray(size, dtype=np.float64)) if with_size else people


def _width(pts: np.ndarray) -> float:
    return math.hypot(float(pts[-1, 0] - pts[0, 0]), float(pts[-1, 1] - pts[0, 1])) if len(pts) > 1 else 0.0


def split_people(pts: np.ndarray, width: float) -> list[np.ndarray]:
    """A group of endpoints (scan order) wider than one person, split where consecutive points jump most
    (where one body ends and the next begins), until every part is at most `width` across."""
    if len(pts) < 4 or _width(pts) <= width:
        return [pts]
    step = np.hypot(*np.diff(pts, axis=0).T)
    inner = step[1:-1]
    i = int(np.argmax(inner)) + 2
    return split_people(pts[:i], width) + split_people(pts[i:], width)


def match_nearest(pred: np.ndarray, det: np.ndarray, gate: np.ndarray | float) -> np.ndarray:
    """For each detection (M, 2) the index of the prediction (P, 2) it continues, -1 for none: one to one,
    nearest pairs first, no pair farther apart than the prediction's gate."""
    a = np.asarray(pred, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(det, dtype=np.float64).reshape(-1, 2)
    out = np.full(len(b), -1, dtype=np.int64)
    if not len(a) or not len(b):
        return out
    g = np.broadcast_to(np.asarray(gate, dtype=np.float64), (len(a),))
    d = np.hypot(b[:, None, 0] - a[None, :, 0], b[:, None, 1] - a[None, :, 1])
    taken = np.zeros(len(a), dtype=bool)
    left = min(len(a), len(b))            # pairs that can still be made: none left, nothing changes
    ok = ~(d > g[None, :])               # a NaN distance is not out of the gate
    for flat in np.argsort(d, axis=None, kind="stable").tolist():
        i, j = divmod(flat, len(a))
        if not ok[i, j]:
            continue
        if out[i] < 0 and not taken[j]:
            out[i], taken[j] = j, True
            left -= 1
            if not left:
                break
    return out


def split_labels(xy: np.ndarray, labels: np.ndarray, width: float) -> np.ndarray:
    """Labels (N,) of cluster_endpoints with every group wider than one person split as split_people splits
    it (people standing side by side, or one walking past another, are two groups, not one whose centre
    jumps between them); each part keeps its points' scan order; the labels are renumbered 0..M-1."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    lab = np.asarray(labels, dtype=np.int64).ravel()
    if len(lab) < 4:
        return lab.copy()
    out = lab.copy()
    nxt = int(lab.max()) + 1
    # groups are runs in scan order (the wrapped one excepted): only those wider than a person are looked at
    start = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
    end = np.r_[start[1:], len(lab)] - 1
    wide = np.hypot(p[end, 0] - p[start, 0], p[end, 1] - p[start, 1]) > width
    wrapped = lab[-1] == lab[0] and len(start) > 1
    for k in np.unique(np.r_[lab[start[wide]], [lab[0]] if wrapped else []]).astype(np.int64).tolist():
        idx = np.flatnonzero(lab == k)
        if len(idx) < 4:
            continue
        cut = np.flatnonzero(np.diff(idx) > 1)
        if len(cut):                        # the group the scan's wrap joined: its tail comes first
            idx = np.roll(idx, -(int(cut[0]) + 1))
        parts = split_people(p[idx], width)
        if len(parts) < 2:
            continue
        start = len(parts[0])
        for part in parts[1:]:
            out[idx[start:start + len(part)]] = nxt
            nxt += 1
            start += len(part)
    return np.unique(out, return_inverse=True)[1].astype(np.int64) if nxt > int(lab.max()) + 1 else out


@dataclass
class PeopleTracker:
    """People followed from scan to scan (world frame): constant velocity prediction, nearest-neighbour
    association, an alpha-beta filter; unseen tracks coast for keep_s, then go."""

    params: PeopleParams = field(default_factory=PeopleParams)
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    state: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))       # x, y, vx, vy
    last_seen: np.ndarray = field(default_factory=lambda: np.zeros(0))
    still_since: np.ndarray = field(default_factory=lambda: np.zeros(0))
    hits: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    size_sum: np.ndarray = field(default_factory=lambda: np.zeros(0))
    size_n: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    t: float | None = None
    next_id: int = 1
    created: int = 0

    def update(self, t: float, detections: np.ndarray, sizes: np.ndarray | None = None) -> None:
        """Advance to time t and take in this scan's people (M, 2) with their fitted radii (M,; NaN unknown)."""
        p = self.params
        det = np.asarray(detections, dtype=np.float64).reshape(-1, 2)
        sz = np.full(len(det), np.nan) if sizes is None else np.asarray(sizes, dtype=np.float64).reshape(-1)
        dt = 0.0 if self.t is None else max(0.0, t - self.t)
        self.t = t
        s = self.state
        pred = s[:, :2] + s[:, 2:] * dt
        age = t - self.last_seen
        gate = p.gate + 0.5 * p.max_speed * np.minimum(age, p.keep_s)
        j = match_nearest(pred, det, gate)
        seen = np.zeros(len(s), dtype=bool)
        new_state = s.copy()
        new_state[:, :2] = pred
        ii = np.flatnonzero(j >= 0)
        if len(ii):               # one to one: every matched track at once
            kk = j[ii]
            seen[kk] = True
            fin = np.isfinite(sz[ii])
            self.size_sum[kk[fin]] += sz[ii][fin]
            self.size_n[kk[fin]] += 1
            gap_t = np.maximum(t - self.last_seen[kk], 1e-3)
            r = det[ii] - pred[kk]
            new_state[kk, :2] = pred[kk] + p.alpha * r
            v = s[kk, 2:] + p.beta * r / gap_t[:, None]
            sp = np.hypot(v[:, 0], v[:, 1])
            fast = sp > p.max_speed
            v[fast] = v[fast] * (p.max_speed / sp[fast])[:, None]
            new_state[kk, 2:] = v
        # coasting tracks slow down: an unseen person more likely stopped than walked on
        new_state[~seen, 2:] *= 0.5 ** dt if dt > 0 else 1.0
        self.state = new_state
        self.last_seen = np.where(seen, t, self.last_seen)
        self.hits = self.hits + seen
        speed = np.hypot(new_state[:, 2], new_state[:, 3])
        self.still_since = np.where(speed < p.still_speed, self.still_since, t)
        fresh = det[j < 0]
        if len(fresh):
            n = len(fresh)
            self.ids = np.concatenate([self.ids, np.arange(self.next_id, self.next_id + n, dtype=np.int64)])
            self.next_id += n
            self.created += n
            self.state = np.vstack([self.state, np.column_stack([fresh, np.zeros((n, 2))])])
            self.last_seen = np.concatenate([self.last_seen, np.full(n, t)])
            self.still_since = np.concatenate([self.still_since, np.full(n, t)])
            self.hits = np.concatenate([self.hits, np.ones(n, dtype=np.int64)])
            fs = sz[j < 0]
            self.size_sum = np.concatenate([self.size_sum, np.where(np.isfinite(fs), fs, 0.0)])
            self.size_n = np.concatenate([self.size_n, np.isfinite(fs).astype(np.int64)])
        keep = (t - self.last_seen) <= p.keep_s
        self.ids, self.state, self.last_seen = self.ids[keep], self.state[keep], self.last_seen[keep]
        self.still_since, self.hits = self.still_since[keep], self.hits[keep]
        self.size_sum, self.size_n = self.size_sum[keep], self.size_n[keep]

    def objects(self) -> np.ndarray:
        """Which tracks are too small to be people (furniture, such as a stool), by their mean fitted radius."""
        p = self.params
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self.size_sum / np.maximum(self.size_n, 1)
        return (self.size_n >= p.size_fits) & (mean < p.object_radius)

    def confirmed(self) -> np.ndarray:
        """Which tracks are reported as people (seen at least confirm_hits times and not furniture-sized)."""
        return (self.hits >= self.params.confirm_hits) & ~self.objects()

    def tracks(self) -> tuple[np.ndarray, np.ndarray]:
        """The reported people: (N, 6) x, y, vx, vy, still_s, confidence and their ids (N,)."""
        m = self.confirmed()
        t = self.t if self.t is not None else 0.0
        p = self.params
        unseen = t - self.last_seen[m]
        conf = (1.0 - 0.5 ** self.hits[m]) * np.clip(1.0 - unseen / p.keep_s, 0.0, 1.0)
        out = np.column_stack([self.state[m], t - self.still_since[m], conf]) if m.any() else np.zeros((0, 6))
        return out.astype(np.float64).reshape(-1, 6), self.ids[m].copy()
