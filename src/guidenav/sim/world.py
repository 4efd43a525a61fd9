"""A procedural town: a grid of city blocks with sidewalks, buildings, street furniture and cars.

The layout is plain data (``Prop`` footprints) so that collisions, route planning and the
"objects moved" condition work on it without MuJoCo; ``guidenav.sim.mjcf`` turns it into a
model to render. A seed fixes every choice, so a world can be rebuilt exactly for teach and
repeat, or by a colleague who wants to reproduce a figure.

Geometry: street centre lines run along x = i * pitch and y = j * pitch. From a centre line
outwards come the road (``road_half_m``), then the sidewalk (``sidewalk_m``), then the
buildings. Pedestrians (and the robot) walk on the sidewalk on the right-hand side of the
street, ``walk_offset_m`` from the centre line; furniture stands near the curb so the walking
corridor stays clear, and nothing is parked or placed next to intersections where routes cross.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from guidenav.errors import GuideNavError


@dataclass(frozen=True)
class TownConfig:
    seed: int = 0
    blocks: int = 6  # blocks per side; routes use the interior streets
    block_m: float = 24.0  # building footprint side of one block
    road_half_m: float = 4.5  # centre line to curb (two lanes + a parking lane)
    sidewalk_m: float = 5.0
    walk_offset_m: float = 6.7  # centre line to the walking line: 2.2 m in from the curb, 2.8 m from facades
    building_depth_m: tuple[float, float] = (6.0, 12.0)
    building_height_m: tuple[float, float] = (5.0, 22.0)
    building_width_m: tuple[float, float] = (6.0, 14.0)
    gap_probability: float = 0.12  # chance of a small plaza (trees, no building) instead of a building
    furniture_spacing_m: tuple[float, float] = (5.0, 11.0)
    car_probability: float = 0.55  # chance a parking slot is taken
    facade_textures: int = 24

    @property
    def pitch_m(self) -> float:
        return self.block_m + 2.0 * (self.road_half_m + self.sidewalk_m)


@dataclass(frozen=True)
class Prop:
    """One object of the town, by its axis-aligned footprint, height and look.

    ``solid`` props are obstacles for the robot's footprint; ``texture`` indexes the facade
    pool for buildings and is -1 otherwise.
    """

    kind: str  # building, tree, pole, bench, car, bin, plaza
    x: float
    y: float
    hx: float
    hy: float
    height: float
    rgba: tuple[float, float, float, float]
    texture: int = -1
    solid: bool = True


@dataclass(frozen=True)
class Town:
    config: TownConfig
    props: tuple[Prop, ...]
    _rects: np.ndarray = field(repr=False, compare=False, default=None)  # (N, 4) x0, y0, x1, y1 of solids

    @staticmethod
    def of(config: TownConfig, props: tuple[Prop, ...]) -> Town:
        solids = [p for p in props if p.solid]
        rects = np.array([[p.x - p.hx, p.y - p.hy, p.x + p.hx, p.y + p.hy] for p in solids], np.float64)
        return Town(config, props, rects.reshape(-1, 4))

    def with_props(self, props: tuple[Prop, ...]) -> Town:
        return Town.of(self.config, props)

    def collision(self, x: float, y: float, radius: float) -> Prop | None:
        """The first solid prop a disc of ``radius`` at (x, y) overlaps, or None."""
        r = self._rects
        dx = np.maximum(np.maximum(r[:, 0] - x, 0.0), x - r[:, 2])
        dy = np.maximum(np.maximum(r[:, 1] - y, 0.0), y - r[:, 3])
        hit = np.flatnonzero(dx * dx + dy * dy < radius * radius)
        if hit.size == 0:
            return None
        return [p for p in self.props if p.solid][int(hit[0])]

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each (x, y) point to the nearest solid footprint."""
        r = self._rects
        x, y = points[:, 0:1], points[:, 1:2]
        dx = np.maximum(np.maximum(r[None, :, 0] - x, 0.0), x - r[None, :, 2])
        dy = np.maximum(np.maximum(r[None, :, 1] - y, 0.0), y - r[None, :, 3])
        return np.sqrt(dx * dx + dy * dy).min(axis=1)

    @property
    def extent_m(self) -> float:
        return self.config.blocks * self.config.pitch_m


@dataclass(frozen=True)
class Route:
    """A walking route: a polyline on the sidewalks with right-angle turns.

    ``corners`` are the indices of the polyline vertices where the route turns.
    """

    name: str
    points: np.ndarray  # (N, 2) vertices
    corners: tuple[int, ...]

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())

    @property
    def turns(self) -> int:
        return len(self.corners)

    def corner_distances_m(self) -> np.ndarray:
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.points, axis=0), axis=1))])
        return cum[list(self.corners)]

    def corner_directions(self) -> list[str]:
        """left | right for each corner (counter-clockwise is left)."""
        out = []
        for c in self.corners:
            before, after = self.points[c] - self.points[c - 1], self.points[c + 1] - self.points[c]
            out.append("left" if before[0] * after[1] - before[1] * after[0] > 0 else "right")
        return out

    def sample(self, step_m: float) -> np.ndarray:
        """Points every ``step_m`` along the polyline."""
        seg = np.diff(self.points, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        cum = np.concatenate([[0.0], np.cumsum(lengths)])
        s = np.arange(0.0, cum[-1], step_m)
        k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        t = (s - cum[k]) / np.maximum(lengths[k], 1e-9)
        return self.points[k] + seg[k] * t[:, None]


def _street_furniture(cfg: TownConfig, rng: np.random.Generator) -> list[Prop]:
    """Poles, trees, benches near the curb and cars in the parking lanes, away from intersections."""
    props: list[Prop] = []
    pitch, r = cfg.pitch_m, cfg.road_half_m
    keep_clear = r + cfg.sidewalk_m + 2.5  # from an intersection centre, along the street
    n = cfg.blocks
    for axis in (0, 1):  # 0: streets along x (y = j * pitch), 1: streets along y
        for line in range(n + 1):
            for side in (-1.0, 1.0):
                for seg in range(n):
                    a0, a1 = seg * pitch + keep_clear, (seg + 1) * pitch - keep_clear
                    along = a0 + rng.uniform(0, 2)
                    while along < a1:
                        kind = rng.choice(["pole", "tree", "tree", "bench", "bin_fixed"])
                        off = side * (r + 0.45)
                        props.append(_furniture_prop(str(kind), axis, line * pitch + off, along, rng))
                        along += rng.uniform(*cfg.furniture_spacing_m)
                    along = a0 + 1.0
                    while along + 4.6 < a1:
                        if rng.random() < cfg.car_probability:
                            props.append(car_prop(axis, line * pitch + side * (r - 1.1), along + 2.2, rng))
                        along += 5.6
    return props


def _furniture_prop(kind: str, axis: int, across: float, along: float, rng: np.random.Generator) -> Prop:
    x, y = (along, across) if axis == 0 else (across, along)
    if kind == "pole":
        return Prop("pole", x, y, 0.08, 0.08, rng.uniform(4.5, 6.5), (0.25, 0.27, 0.3, 1.0))
    if kind == "tree":
        return Prop("tree", x, y, 0.18, 0.18, rng.uniform(4.0, 7.5), (0.35, 0.25, 0.15, 1.0))
    if kind == "bench":
        hx, hy = (0.8, 0.25) if axis == 0 else (0.25, 0.8)
        col = tuple(rng.uniform(0.2, 0.6, 3)) + (1.0,)
        return Prop("bench", x, y, hx, hy, 0.85, col)  # type: ignore[arg-type]
    return Prop("bin", x, y, 0.25, 0.25, 0.9, (0.15, 0.35, 0.2, 1.0))


def car_prop(axis: int, across: float, along: float, rng: np.random.Generator) -> Prop:
    """A parked car centred at ``along`` on a street of the given axis."""
    x, y = (along, across) if axis == 0 else (across, along)
    hx, hy = (2.1, 0.9) if axis == 0 else (0.9, 2.1)
    col = tuple(float(c) for c in rng.uniform(0.05, 0.95, 3)) + (1.0,)
    return Prop("car", x, y, hx, hy, rng.uniform(1.4, 1.8), col)  # type: ignore[arg-type]


def _buildings(cfg: TownConfig, rng: np.random.Generator) -> list[Prop]:
    """Buildings lining the four sides of every block, with occasional plazas."""
    props: list[Prop] = []
    pitch = cfg.pitch_m
    inset = cfg.road_half_m + cfg.sidewalk_m
    for bi in range(cfg.blocks):
        for bj in range(cfg.blocks):
            x0, y0 = bi * pitch + inset, bj * pitch + inset
            x1, y1 = x0 + cfg.block_m, y0 + cfg.block_m
            # One low filler in the middle so no gaps show the sky through a block.
            props.append(
                Prop(
                    "core",
                    (x0 + x1) / 2,
                    (y0 + y1) / 2,
                    cfg.block_m / 2 - 3,
                    cfg.block_m / 2 - 3,
                    4.0,
                    (0.45, 0.42, 0.4, 1.0),
                    int(rng.integers(cfg.facade_textures)),
                )
            )
            for side in range(4):
                along = 0.0
                while along < cfg.block_m - 2.0:
                    width = min(rng.uniform(*cfg.building_width_m), cfg.block_m - along)
                    depth = rng.uniform(*cfg.building_depth_m)
                    c = along + width / 2
                    if side == 0:  # south face, along x at y0
                        cx, cy, hx, hy = x0 + c, y0 + depth / 2, width / 2, depth / 2
                    elif side == 1:  # north face
                        cx, cy, hx, hy = x1 - c, y1 - depth / 2, width / 2, depth / 2
                    elif side == 2:  # west face, along y at x0
                        cx, cy, hx, hy = x0 + depth / 2, y1 - c, depth / 2, width / 2
                    else:  # east face
                        cx, cy, hx, hy = x1 - depth / 2, y0 + c, depth / 2, width / 2
                    if rng.random() < cfg.gap_probability:
                        props.append(Prop("plaza", cx, cy, hx, hy, 0.4, (0.35, 0.5, 0.3, 1.0), solid=True))
                    else:
                        tint = tuple(float(v) for v in rng.uniform(0.75, 1.0, 3)) + (1.0,)
                        props.append(
                            Prop(
                                "building",
                                cx,
                                cy,
                                hx,
                                hy,
                                rng.uniform(*cfg.building_height_m),
                                tint,
                                int(rng.integers(cfg.facade_textures)),
                            )
                        )  # type: ignore[arg-type]
                    along += width
    return props


def generate_town(config: TownConfig | None = None) -> Town:
    """The town for ``config.seed``: the same seed gives the same props, in the same order."""
    cfg = config or TownConfig()
    if cfg.blocks < 3:
        raise GuideNavError("a town needs at least 3 blocks per side for routes on interior streets")
    rng = np.random.default_rng(cfg.seed)
    props = _buildings(cfg, rng) + _street_furniture(cfg, rng)
    return Town.of(cfg, tuple(props))


_DIRS = ((1, 0), (0, 1), (-1, 0), (0, -1))


def plan_route(
    town: Town, name: str, length_m: float, min_turns: int, seed: int, min_lead_m: float = 4.0
) -> Route:
    """A self-avoiding walk over the interior street grid, offset onto the right-hand sidewalk.

    It starts and ends between intersections (the lead-in and lead-out, at most half a block),
    turns at right angles, and is retried with fresh random choices until it is within half a
    block of ``length_m`` with at least ``min_turns`` turns.
    """
    cfg = town.config
    pitch = cfg.pitch_m
    lo, hi = 1, cfg.blocks - 1
    rng = np.random.default_rng(seed)
    for _ in range(4000):
        node = (int(rng.integers(lo, hi + 1)), int(rng.integers(lo, hi + 1)))
        d_in = int(rng.integers(4))
        nodes, dirs, visited, heading = [node], [d_in], {node}, d_in
        while len(nodes) * pitch < length_m:  # (edges + 1) * pitch: room for two leads of half a block
            options = []
            for t in [0, 1, 3] if rng.random() < 0.75 else [0]:
                d = (heading + t) % 4
                nxt = (node[0] + _DIRS[d][0], node[1] + _DIRS[d][1])
                if lo <= nxt[0] <= hi and lo <= nxt[1] <= hi and nxt not in visited:
                    options.append((d, nxt))
            if not options:
                break
            heading, node = options[int(rng.integers(len(options)))]
            nodes.append(node)
            dirs.append(heading)
            visited.add(node)
        dirs.append((heading + int(rng.choice([0, 1, 3]))) % 4)  # lead-out direction
        edges = len(nodes) - 1
        lead = float(np.clip((length_m - edges * pitch) / 2.0, min_lead_m, pitch / 2.0))
        turns = sum(1 for a, b in zip(dirs[:-1], dirs[1:], strict=True) if a != b)
        if turns < min_turns:
            continue
        route = _offset_route(town, name, nodes, dirs, lead)  # turns shift the length by the offset
        if abs(route.length_m - length_m) <= pitch / 2.0 + 1e-6:
            return route
    raise GuideNavError(
        f"could not plan a route of {length_m:.0f} m with {min_turns} turns in this town; "
        "use more blocks or fewer turns"
    )


def _offset_route(town: Town, name: str, nodes: list[tuple[int, int]], dirs: list[int], lead: float) -> Route:
    """Vertices on the right-hand walking line; ``dirs[k]`` is the direction arriving at ``nodes[k]``
    and ``dirs[k + 1]`` the one leaving it."""
    o, pitch = town.config.walk_offset_m, town.config.pitch_m

    def unit(d: int) -> np.ndarray:
        return np.array(_DIRS[d], float)

    def right(d: int) -> np.ndarray:
        dx, dy = _DIRS[d]
        return np.array([dy, -dx], float)

    pts = [np.array(nodes[0], float) * pitch - lead * unit(dirs[0]) + o * right(dirs[0])]
    corners = []
    for k, node in enumerate(nodes):
        d_in, d_out = dirs[k], dirs[k + 1]
        if d_in != d_out:
            corners.append(len(pts))
            pts.append(np.array(node, float) * pitch + o * right(d_in) + o * right(d_out))
    pts.append(np.array(nodes[-1], float) * pitch + lead * unit(dirs[-1]) + o * right(dirs[-1]))
    return Route(name, np.array(pts), tuple(corners))


def without_props_near(town: Town, route: Route, kinds: tuple[str, ...], clearance_m: float) -> Town:
    """The town with removable props (cars, bins, furniture) that stand too close to the route dropped.

    Routes cross streets at intersections; this guarantees a walkable corridor however the
    random furniture fell, the way a real route is chosen where a person can walk.
    """
    pts = route.sample(0.5)
    keep = []
    for p in town.props:
        if p.kind in kinds:
            dx = np.maximum(np.abs(pts[:, 0] - p.x) - p.hx, 0.0)
            dy = np.maximum(np.abs(pts[:, 1] - p.y) - p.hy, 0.0)
            if float(np.sqrt(dx * dx + dy * dy).min()) < clearance_m:
                continue
        keep.append(p)
    return town.with_props(tuple(keep))


def moved(prop: Prop, dx: float, dy: float) -> Prop:
    return replace(prop, x=prop.x + dx, y=prop.y + dy)
