"""Procedural street scenes made of analytic primitives (axis-aligned boxes, vertical cylinders, spheres).

A scene is laid out along a straight road in the world frame (x along the road, y left, z up, metres, road
surface at z = 0). Its cross-section (:class:`Street`, drawn per drive, the same on both sides, |y|):

- 0 .. ``road_half``: road (two lanes of 3.3 to 3.8 m, parking strips of 4.0 to 5.5 m), the ground plane,
  with the drive's markings (centre line dashed, solid, double or none; lane edge lines or none);
- ``road_half`` .. ``sidewalk_outer``: raised sidewalk, 2 to 4.5 m wide (a box 0.10 to 0.20 m high: its side is
  the curb);
- beyond, for 3 to 6 m: terrain (ground plane), hedges, trees, walls, fences; then buildings set back from it.

So where road ends in the image changes from drive to drive and the curb's height step is what tells road
from sidewalk. Look-alike pairs share their colour and texture statistics and differ only in geometry, so that
depth helps segmentation: road/sidewalk (asphalt grey), terrain/vegetation (grass green), truck/building
(facade tones). Buses have their own paints, height and a dark window band. Tall things stand near the car for
the upper scene: traffic lights and signs on arms over the road, street lamps, trees overhanging the sidewalk,
parked trucks and buses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Primitive kinds.
BOX, CYLINDER, SPHERE = 1, 2, 3

CAMERA_AHEAD = 0.27  # the cameras sit this far ahead of the Velodyne (KITTI), metres
ONCOMING_CLEAR = 5.0  # oncoming trucks and buses stay this far ahead of the cameras during a drive, metres
CURB_GAP = 0.15  # parked vehicles stand this far from the curb, metres

# Cityscapes label ids.
ROAD, SIDEWALK, BUILDING, WALL, FENCE, POLE = 7, 8, 11, 12, 13, 17
TRAFFIC_LIGHT, TRAFFIC_SIGN, VEGETATION, TERRAIN, SKY = 19, 20, 21, 22, 23
PERSON, RIDER, CAR, TRUCK, BUS, MOTORCYCLE, BICYCLE = 24, 25, 26, 27, 28, 32, 33
INSTANCE_CLASSES = (PERSON, RIDER, CAR, TRUCK, BUS, MOTORCYCLE, BICYCLE)

# Albedo (RGB 0..1), texture contrast and lidar reflectance of each material.
ASPHALT = ((0.42, 0.42, 0.44), 0.35, 0.25)
GRASS = ((0.36, 0.47, 0.22), 0.45, 0.45)
# vegetation is mostly seen on vertical, less lit faces: a slightly lighter albedo keeps it looking like grass
FOLIAGE = ((0.40, 0.52, 0.24), 0.45, 0.45)
FACADES = ((0.62, 0.58, 0.52), (0.55, 0.55, 0.57), (0.70, 0.64, 0.55), (0.50, 0.45, 0.42), (0.66, 0.66, 0.66))
CAR_PAINTS = ((0.15, 0.20, 0.45), (0.55, 0.10, 0.10), (0.80, 0.80, 0.82), (0.20, 0.20, 0.22), (0.35, 0.38, 0.40))
BUS_PAINTS = ((0.85, 0.65, 0.10), (0.70, 0.12, 0.12), (0.10, 0.45, 0.55), (0.20, 0.55, 0.25))
GLASS = ((0.10, 0.12, 0.16), 0.15, 0.2)
PAINT = ((0.80, 0.80, 0.78), 0.15, 0.6)  # road markings
METAL = ((0.55, 0.56, 0.58), 0.2, 0.6)


@dataclass(frozen=True)
class Street:
    """One drive's cross-section, metres (the same on both sides of the centre line).

    Attributes:
        lane_width: width of each traffic lane; the car drives in the middle of the right one.
        road_half: from the centre line to the curb (lane plus parking strip).
        sidewalk_outer: from the centre line to the back of the sidewalk.
        curb_height: height of the sidewalk above the road.
        building_y: from the centre line to the front of the buildings (the terrain strip lies before it).
        centre_line: ``"none"``, ``"dashed"``, ``"solid"`` or ``"double"``.
        edge_lines: a solid line between each lane and its parking strip.
    """

    lane_width: float
    road_half: float
    sidewalk_outer: float
    curb_height: float
    building_y: float
    centre_line: str
    edge_lines: bool

    @property
    def lane_y(self) -> float:
        """Distance of the lanes' centres from the centre line."""
        return self.lane_width / 2

    @property
    def oncoming_y(self) -> float:
        """Distance of the oncoming traffic's centre line from the centre line: the lane's centre, or a little
        beyond it in a narrow lane, so that a car passing alongside stays beyond 3.2 m of depth from the
        cameras (128 px of disparity at KITTI's focal length and baseline)."""
        return max(self.lane_y, 3.7 - self.lane_y)

    def parked_y(self, width: float) -> float:
        """Distance from the centre line of a parked vehicle's centre."""
        return self.road_half - CURB_GAP - width / 2


def make_street(rng: np.random.Generator) -> Street:
    """Draw a drive's cross-section."""
    lane = float(rng.uniform(3.3, 3.8))
    road_half = lane + float(rng.uniform(4.0, 5.5))
    outer = road_half + float(rng.uniform(2.0, 4.5))
    return Street(lane_width=lane, road_half=road_half, sidewalk_outer=outer,
                  curb_height=float(rng.uniform(0.10, 0.20)), building_y=outer + float(rng.uniform(3.0, 6.0)),
                  centre_line=str(rng.choice(["none", "dashed", "solid", "double"])),
                  edge_lines=bool(rng.random() < 0.5))


@dataclass
class Primitives:
    """A table of ``N`` primitives (one row each).

    Attributes:
        kind: ``[N] int8`` BOX, CYLINDER or SPHERE.
        params: ``[N, 6] float64``: BOX ``(xmin, ymin, zmin, xmax, ymax, zmax)``; CYLINDER (vertical)
            ``(cx, cy, r, zmin, zmax, 0)``; SPHERE ``(cx, cy, cz, r, 0, 0)``; metres, world frame at time 0.
        speed: ``[N] float64`` velocity along x, m/s (0 = static).
        label: ``[N] uint8`` Cityscapes label id.
        instance: ``[N] uint8`` instance number within its class (0 = none).
        albedo: ``[N, 3] float32`` RGB reflectance 0..1.
        contrast: ``[N] float32`` texture contrast 0..1.
        reflectance: ``[N] float32`` lidar reflectance 0..1.
    """

    kind: np.ndarray
    params: np.ndarray
    speed: np.ndarray
    label: np.ndarray
    instance: np.ndarray
    albedo: np.ndarray
    contrast: np.ndarray
    reflectance: np.ndarray

    def __len__(self) -> int:
        return int(self.kind.shape[0])

    def at(self, time_s: float) -> np.ndarray:
        """``[N, 6]`` parameters at ``time_s`` seconds (moving primitives shifted along x)."""
        p = self.params.copy()
        dx = self.speed * time_s
        p[:, 0] += dx
        p[self.kind == BOX, 3] += dx[self.kind == BOX]
        return p

    def bounds(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds ``(lo [N, 3], hi [N, 3])`` of every primitive for the given parameters."""
        lo = np.empty((len(self), 3))
        hi = np.empty((len(self), 3))
        b, c, s = self.kind == BOX, self.kind == CYLINDER, self.kind == SPHERE
        lo[b], hi[b] = params[b, :3], params[b, 3:]
        r = params[c, 2]
        lo[c] = np.stack([params[c, 0] - r, params[c, 1] - r, params[c, 3]], axis=1)
        hi[c] = np.stack([params[c, 0] + r, params[c, 1] + r, params[c, 4]], axis=1)
        r = params[s, 3:4]
        lo[s], hi[s] = params[s, :3] - r, params[s, :3] + r
        return lo, hi


class _Builder:
    def __init__(self) -> None:
        self.rows: list[tuple] = []
        self.counts: dict[int, int] = {}

    def add(self, kind, params, label, material, speed=0.0, instance=False, part=False) -> None:
        """One primitive; ``instance`` starts a new instance of its class, ``part`` joins the class's last one."""
        albedo, contrast, refl = material
        inst = 0
        if instance:
            inst = self.counts.get(label, 0) % 255 + 1
            self.counts[label] = inst
        elif part:
            inst = self.counts[label]
        p = tuple(params) + (0.0,) * (6 - len(params))
        self.rows.append((kind, p, speed, label, inst, albedo, contrast, refl))

    def box(self, x0, y0, z0, x1, y1, z1, label, material, **kw) -> None:
        self.add(BOX, (min(x0, x1), min(y0, y1), z0, max(x0, x1), max(y0, y1), z1), label, material, **kw)

    def long_box(self, x0, y0, z0, x1, y1, z1, label, material, piece: float = 15.0) -> None:
        """A box along the street cut into pieces of about ``piece`` metres, so that each piece's window on the
        ray grids stays small (a single 300 m box would be tested against every ray below the horizon)."""
        n = max(1, int(np.ceil((x1 - x0) / piece)))
        edges = np.linspace(x0, x1, n + 1)
        for a, b in zip(edges[:-1], edges[1:]):
            self.box(a, y0, z0, b, y1, z1, label, material)

    def build(self) -> Primitives:
        r = self.rows
        return Primitives(
            kind=np.array([x[0] for x in r], dtype=np.int8),
            params=np.array([x[1] for x in r], dtype=np.float64).reshape(-1, 6),
            speed=np.array([x[2] for x in r], dtype=np.float64),
            label=np.array([x[3] for x in r], dtype=np.uint8),
            instance=np.array([x[4] for x in r], dtype=np.uint8),
            albedo=np.array([x[5] for x in r], dtype=np.float32).reshape(-1, 3),
            contrast=np.array([x[6] for x in r], dtype=np.float32),
            reflectance=np.array([x[7] for x in r], dtype=np.float32),
        )


@dataclass
class Scene:
    """One drive's street: primitives plus the ground plane and the ego trajectory.

    Attributes:
        prims: the primitives.
        street: the cross-section.
        ego_speed: forward speed of the car, m/s.
        ego_y: lateral position of the car (right lane), metres.
        x_start: x of the Velodyne at time 0, metres.
        length: length of the laid-out street, metres.
    """

    prims: Primitives
    street: Street
    ego_speed: float
    ego_y: float
    x_start: float
    length: float

    def velo_position(self, time_s: float, velo_height: float) -> np.ndarray:
        """``[3]`` world position of the Velodyne at ``time_s``, metres."""
        return np.array([self.x_start + self.ego_speed * time_s, self.ego_y, velo_height])


def _vary(rng: np.random.Generator, colour, amount: float = 0.06) -> tuple[float, float, float]:
    c = np.clip(np.asarray(colour) * (1 + rng.uniform(-amount, amount)) + rng.uniform(-0.02, 0.02, 3), 0, 1)
    return tuple(float(v) for v in c)


def _pick(rng: np.random.Generator, colours, contrast: float, reflectance: float, amount: float = 0.06):
    return (_vary(rng, colours[rng.integers(len(colours))], amount), contrast, reflectance)


VEHICLE_WIDTH = {CAR: 1.8, TRUCK: 2.5, BUS: 2.55, MOTORCYCLE: 0.8}


def _vehicle(b: _Builder, rng, x, y, length, kind, speed=0.0) -> None:
    """A car (body + cabin), truck (cab + tall box), bus or motorcycle centred at ``(x, y)``."""
    hw = VEHICLE_WIDTH[kind] / 2
    if kind == CAR:
        paint = _pick(rng, CAR_PAINTS, 0.4, 0.6)
        b.box(x - length / 2, y - hw, 0.2, x + length / 2, y + hw, 0.95, CAR, paint, speed=speed, instance=True)
        b.box(x - length * 0.3, y - hw + 0.12, 0.95, x + length * 0.2, y + hw - 0.12, 1.45, CAR, paint,
              speed=speed, part=True)
    elif kind == TRUCK:
        height = rng.uniform(3.4, 4.0)
        # the cargo box looks like a facade; the cab faces the direction of travel (+x for speed >= 0)
        sign = 1.0 if speed >= 0 else -1.0
        cab = 2.2
        b.box(x - sign * length / 2, y - hw, 0.5, x + sign * (length / 2 - cab - 0.2), y + hw, height, TRUCK,
              _pick(rng, FACADES, 0.4, 0.5), speed=speed, instance=True)
        b.box(x + sign * (length / 2 - cab), y - hw + 0.05, 0.4, x + sign * length / 2, y + hw - 0.05, 2.9, TRUCK,
              _pick(rng, FACADES, 0.4, 0.5), speed=speed, part=True)
    elif kind == BUS:
        # lower than a truck, its own paints, and a dark window band all round a little proud of the body
        height = rng.uniform(2.9, 3.25)
        b.box(x - length / 2, y - hw, 0.35, x + length / 2, y + hw, height, BUS, _pick(rng, BUS_PAINTS, 0.3, 0.5),
              speed=speed, instance=True)
        b.box(x - length / 2 - 0.03, y - hw - 0.03, 1.2, x + length / 2 + 0.03, y + hw + 0.03, height - 0.45, BUS,
              GLASS, speed=speed, part=True)
    else:
        _two_wheeler(b, rng, x, y, MOTORCYCLE, speed, rider=False)


def _two_wheeler(b: _Builder, rng, x: float, y: float, kind: int, speed: float, rider: bool,
                 z0: float = 0.0) -> None:
    """A bicycle or a motorcycle along x (two wheels and a frame), with a rider on it or parked."""
    bike = kind == BICYCLE
    wheel, hw, base = (0.66, 0.03, 0.52) if bike else (0.62, 0.07, 0.72)
    frame = _pick(rng, CAR_PAINTS, 0.3, 0.5)
    tyre = ((0.12, 0.12, 0.12), 0.2, 0.2)
    for i, dx in enumerate((-base, base)):
        b.box(x + dx - wheel / 2, y - hw, z0, x + dx + wheel / 2, y + hw, z0 + wheel, kind, tyre, speed=speed,
              instance=i == 0, part=i > 0)
    top = z0 + (0.95 if bike else 1.0)
    b.box(x - base * 0.8, y - (0.03 if bike else 0.22), z0 + 0.4, x + base * 0.8, y + (0.03 if bike else 0.22), top,
          kind, frame, speed=speed, part=True)
    if rider:
        cloth = _pick(rng, ((0.3, 0.25, 0.35), (0.6, 0.2, 0.2), (0.2, 0.3, 0.5), (0.15, 0.15, 0.15)), 0.3, 0.4, 0.2)
        b.add(CYLINDER, (x - 0.1, y, 0.2, top - 0.25, top + 0.6), RIDER, cloth, speed=speed, instance=True)
        b.add(SPHERE, (x - 0.05, y, top + 0.73, 0.12 if bike else 0.15), RIDER,
              ((0.75, 0.60, 0.50), 0.2, 0.4) if bike else ((0.2, 0.2, 0.22), 0.2, 0.5), speed=speed, part=True)


def _pole(b: _Builder, rng, st: Street, x: float, side: int, kind: str) -> None:
    """At the kerb: a pole with a traffic sign (``"sign"``), a tall one whose arm holds a traffic light
    (``"light"``) or a sign (``"gantry"``) over the road, or a street lamp (``"lamp"``)."""
    y = side * (st.road_half + 0.5)
    z0 = st.curb_height
    if kind == "sign":
        b.add(CYLINDER, (x, y, 0.05, z0, 2.9), POLE, METAL)
        b.box(x - 0.04, y - 0.4, 2.2, x + 0.04, y + 0.4, 2.9, TRAFFIC_SIGN,
              ((0.80, 0.78, 0.20), 0.3, 0.9) if rng.random() < 0.5 else ((0.75, 0.20, 0.15), 0.3, 0.9))
        return
    if kind == "lamp":
        top = rng.uniform(7.0, 8.5)
        b.add(CYLINDER, (x, y, 0.1, z0, top), POLE, METAL)
        ya = y - side * 1.8
        b.box(x - 0.06, min(y, ya), top - 0.15, x + 0.06, max(y, ya), top, POLE, METAL)
        b.box(x - 0.3, ya - 0.15, top - 0.35, x + 0.3, ya + 0.15, top - 0.1, POLE, METAL)
        return
    top = rng.uniform(5.8, 6.6)
    b.add(CYLINDER, (x, y, 0.12, z0, top + 0.2), POLE, METAL)
    # the arm reaches over the road; the light or the sign hangs high above the lane
    ya = y - side * rng.uniform(3.5, st.road_half - 0.5)
    b.box(x - 0.08, min(y, ya), top - 0.1, x + 0.08, max(y, ya), top + 0.1, POLE, METAL)
    if kind == "light":
        for yl in (ya, (y + ya) / 2, (3 * y + ya) / 4):
            b.box(x - 0.2, yl - 0.25, top - 1.1, x + 0.2, yl + 0.25, top - 0.1, TRAFFIC_LIGHT,
                  ((0.15, 0.15, 0.12), 0.2, 0.3))
    else:
        w = rng.uniform(1.2, 2.4)
        b.box(x - 0.05, ya - w / 2, top - 1.3, x + 0.05, ya + w / 2, top - 0.1, TRAFFIC_SIGN,
              ((0.15, 0.40, 0.70), 0.3, 0.9) if rng.random() < 0.6 else ((0.85, 0.85, 0.85), 0.3, 0.9))


def _person(b: _Builder, rng, x: float, y: float, speed: float, z0: float) -> None:
    """A person (body cylinder and head sphere, one instance) standing at ``(x, y)`` on ground at ``z0``."""
    height = rng.uniform(1.55, 1.9)
    cloth = (_vary(rng, ((0.3, 0.25, 0.35), (0.6, 0.2, 0.2), (0.2, 0.3, 0.5))[rng.integers(3)], 0.2), 0.3, 0.4)
    b.add(CYLINDER, (x, y, 0.22, z0, z0 + height - 0.25), PERSON, cloth, speed=speed, instance=True)
    b.add(SPHERE, (x, y, z0 + height - 0.12, 0.12), PERSON, ((0.75, 0.60, 0.50), 0.2, 0.4), speed=speed, part=True)


def _tree(b: _Builder, rng, x: float, y: float, z0: float, trunk: float, crown: float) -> None:
    green = (_vary(rng, FOLIAGE[0]), FOLIAGE[1], FOLIAGE[2])
    b.add(CYLINDER, (x, y, rng.uniform(0.12, 0.25), z0, trunk + crown * 0.5), VEGETATION,
          ((0.35, 0.28, 0.20), 0.4, 0.4))
    b.add(SPHERE, (x, y, trunk + crown, crown), VEGETATION, green)


def _markings(b: _Builder, rng, st: Street, x0: float, x1: float) -> None:
    """The drive's road markings: flat paint boxes 1 cm high (labelled road)."""
    w = rng.uniform(0.10, 0.16)
    if st.centre_line == "dashed":
        dash, gap = rng.uniform(2.5, 4.0), rng.uniform(4.0, 9.0)
        x = x0 + rng.uniform(0, gap)
        while x < x1:
            b.box(x, -w / 2, 0.0, x + dash, w / 2, 0.01, ROAD, PAINT)
            x += dash + gap
    elif st.centre_line == "solid":
        b.long_box(x0, -w / 2, 0.0, x1, w / 2, 0.01, ROAD, PAINT)
    elif st.centre_line == "double":
        for side in (-1, 1):
            b.long_box(x0, side * 0.1, 0.0, x1, side * (0.1 + w), 0.01, ROAD, PAINT)
    if st.edge_lines:
        for side in (-1, 1):
            y = side * st.lane_width
            b.long_box(x0, y - w / 2, 0.0, x1, y + w / 2, 0.01, ROAD, PAINT)


def _meets_after(x_start: float, length: float, closing: float, duration_s: float) -> float:
    """Nearest centre x (at time 0) of an oncoming vehicle that stays ``ONCOMING_CLEAR`` ahead of the cameras
    until ``duration_s``, closing at ``closing`` m/s."""
    return x_start + CAMERA_AHEAD + ONCOMING_CLEAR + length / 2 + closing * duration_s


def _ahead_after(x_start: float, ego_speed: float, speed: float, duration_s: float, gap: float) -> float:
    """Nearest x (at time 0) of something moving at ``speed`` that stays ``gap`` ahead of the cameras until
    ``duration_s`` while the car catches up with it."""
    return x_start + CAMERA_AHEAD + gap + max(ego_speed - speed, 0.0) * duration_s


def make_scene(rng: np.random.Generator, duration_s: float) -> Scene:
    """Lay out a random street long enough for a drive of ``duration_s`` seconds plus 250 m of view.

    Args:
        rng: the drive's random generator (the whole layout follows from it).
        duration_s: time the car drives, seconds.
    """
    st = make_street(rng)
    ego_speed = float(rng.uniform(7.0, 11.0))
    x_start = 0.0
    x0, x1 = -30.0, x_start + ego_speed * duration_s + 260.0
    b = _Builder()
    asphalt, grass = ASPHALT, FOLIAGE
    curb = st.curb_height
    # places of the items every drive gets (added below); parking stays clear of them so they stay visible
    wall_x, wall_len = x_start + 6 + rng.uniform(0, 6), rng.uniform(12, 20)
    # the bus stands beyond the wall as seen from the start, which it would hide (its near side is over half-way
    # from the car to the wall's line)
    bus_x = 0.8 * (wall_x + wall_len) + 6 + rng.uniform(0, 3)
    fence_x = x_start + 6 + rng.uniform(0, 6)
    moto_x = x_start + rng.uniform(6, 14)
    truck_x = x_start + ego_speed * duration_s + rng.uniform(12, 20)
    taken = {1: ((bus_x - 7, bus_x + 7),), -1: ((moto_x - 2, moto_x + 2), (truck_x - 9, truck_x + 9))}
    low_only = {1: (wall_x - 4, wall_x + 22), -1: (fence_x - 3, fence_x + 21)}  # cars keep the wall, fence in view
    _markings(b, rng, st, x0, x1)
    for side in (-1, 1):
        b.long_box(x0, side * st.road_half, -1.0, x1, side * st.sidewalk_outer, curb, SIDEWALK,
              (_vary(rng, asphalt[0], 0.03), asphalt[1], asphalt[2]))
        # buildings, with gaps filled by walls or fences
        x = x0 + rng.uniform(0, 8)
        while x < x1:
            length = rng.uniform(8, 25)
            if rng.random() < 0.8:
                setback = st.building_y + rng.uniform(0, 4)
                depth, height = rng.uniform(8, 15), rng.uniform(6, 18)
                b.box(x, side * setback, 0.0, x + length, side * (setback + depth), height, BUILDING,
                      _pick(rng, FACADES, 0.4, 0.5))
            else:
                kind = WALL if rng.random() < 0.5 else FENCE
                height = rng.uniform(1.0, 2.0) if kind == WALL else rng.uniform(1.2, 1.8)
                thick = 0.3 if kind == WALL else 0.06
                colour = (0.60, 0.58, 0.55) if kind == WALL else (0.50, 0.42, 0.36)
                b.box(x, side * st.building_y, 0.0, x + length, side * (st.building_y + thick), height, kind,
                      (_vary(rng, colour), 0.35, 0.4))
            x += length + rng.uniform(1.0, 6.0)
        # hedges (vegetation that looks like the terrain it stands on) and trees on the terrain strip
        x = x0 + rng.uniform(0, 20)
        while x < x1:
            length = rng.uniform(4, 12)
            y = side * rng.uniform(st.sidewalk_outer + 0.5, st.building_y - 2.0)
            b.box(x, y - 0.6, 0.0, x + length, y + 0.6, rng.uniform(0.8, 1.6), VEGETATION, (_vary(rng, grass[0]),
                  grass[1], grass[2]))
            x += length + rng.uniform(15, 40)
        x = x0 + rng.uniform(0, 10)
        while x < x1:
            y = side * rng.uniform(st.sidewalk_outer + 1.0, st.building_y - 1.0)
            _tree(b, rng, x, y, 0.0, rng.uniform(2.0, 3.5), rng.uniform(1.5, 2.8))
            x += rng.uniform(12, 30)
        # street trees at the back of the sidewalk whose crowns overhang it and the parking strip
        x = x0 + rng.uniform(0, 20)
        while x < x1:
            _tree(b, rng, x, side * (st.sidewalk_outer - 0.6), curb, rng.uniform(3.4, 4.4), rng.uniform(2.2, 3.2))
            x += rng.uniform(20, 45)
        # kerb-side poles: signs, lamps, and traffic lights and signs on arms over the road
        x = x0 + rng.uniform(0, 12)
        while x < x1:
            _pole(b, rng, st, x, side, str(rng.choice(["sign", "lamp", "light", "gantry"], p=[0.25, 0.25, 0.3, 0.2])))
            x += rng.uniform(8, 20)
        # people on the sidewalk, some walking; bicycles parked there
        for _ in range(int((x1 - x0) / 25)):
            y = side * rng.uniform(st.road_half + 1.0, st.sidewalk_outer - 0.5)
            _person(b, rng, rng.uniform(x0, x1), y, float(rng.choice([0.0, rng.uniform(-1.5, 1.5)])), curb)
        for _ in range(int((x1 - x0) / 60)):
            y = side * rng.uniform(st.road_half + 0.6, st.sidewalk_outer - 0.4)
            _two_wheeler(b, rng, rng.uniform(x0, x1), y, BICYCLE, 0.0, rider=False, z0=curb)
        # parked vehicles in the parking strips
        x = x0 + rng.uniform(0, 10)
        while x < x1:
            r = rng.random()
            kind = CAR if r < 0.6 else TRUCK if r < 0.76 else BUS if r < 0.9 else MOTORCYCLE
            length = {CAR: rng.uniform(3.8, 4.8), TRUCK: rng.uniform(7, 10), BUS: rng.uniform(11, 13),
                      MOTORCYCLE: 2.0}[kind]
            c0, c1 = low_only[side]
            if kind in (TRUCK, BUS) and not (x + length < c0 or x > c1):
                kind, length = CAR, rng.uniform(3.8, 4.8)
            if all(x + length < c0 or x > c1 for c0, c1 in taken[side]):
                _vehicle(b, rng, x + length / 2, side * st.parked_y(VEHICLE_WIDTH[kind]), length, kind)
            x += length + rng.uniform(1.5, 10)
    # near the start, whatever the dice said: a traffic light, a traffic sign, a lamp, a person, an oncoming bus,
    # a parked bus, a cyclist and a motorcyclist ahead and a parked bicycle, so every drive shows every class
    _pole(b, rng, st, x_start + rng.uniform(25, 40), -1, "light")
    _pole(b, rng, st, x_start + rng.uniform(40, 60), 1, "gantry")
    _pole(b, rng, st, x_start + rng.uniform(12, 25), 1, "sign")
    _person(b, rng, x_start + rng.uniform(15, 30), st.road_half + 1.2, 0.0, curb)
    _two_wheeler(b, rng, x_start + rng.uniform(10, 25), -(st.road_half + 0.8), BICYCLE, 0.0, rider=False, z0=curb)
    x, speed = x_start + rng.uniform(60, 90), rng.uniform(6, 10)
    _vehicle(b, rng, max(x, _meets_after(x_start, 11.5, speed + ego_speed, duration_s)), st.oncoming_y, 11.5, BUS,
             speed=-speed)
    _vehicle(b, rng, bus_x, st.parked_y(VEHICLE_WIDTH[BUS]), 12.0, BUS)  # parked across the road
    speed = rng.uniform(3.5, 6.0)  # a cyclist between the lane and the parked cars, caught up only slowly
    _two_wheeler(b, rng, _ahead_after(x_start, ego_speed, speed, duration_s, 10.0) + rng.uniform(0, 15),
                 -(st.lane_width + 0.45), BICYCLE, speed, rider=True)
    _two_wheeler(b, rng, x_start + rng.uniform(12, 40), -st.lane_y, MOTORCYCLE, ego_speed + rng.uniform(0.5, 3.0),
                 rider=True)
    _vehicle(b, rng, moto_x, -st.parked_y(VEHICLE_WIDTH[MOTORCYCLE]), 2.0, MOTORCYCLE)  # parked on the right
    # a fence a little ahead on the right and a wall on the left, at the back of the sidewalk
    for kind, colour, thick, x, length, side in ((FENCE, (0.50, 0.42, 0.36), 0.06, fence_x, rng.uniform(12, 20), -1),
                                                 (WALL, (0.60, 0.58, 0.55), 0.3, wall_x, wall_len, 1)):
        y = side * (st.sidewalk_outer + 0.2)
        b.box(x, y, 0.0, x + length, y + side * thick, rng.uniform(2.2, 2.6), kind, (_vary(rng, colour), 0.35, 0.4))
    # a truck parked ahead on the right, which the car approaches: taller than the top lidar beam reaches
    _vehicle(b, rng, truck_x, -st.parked_y(VEHICLE_WIDTH[TRUCK]), 9.0, TRUCK)
    # traffic: same direction ahead (never slower than the car), oncoming on the left lane
    for _ in range(3):
        kind = CAR if rng.random() < 0.7 else TRUCK
        _vehicle(b, rng, x_start + rng.uniform(15, 120), -st.lane_y, 4.5 if kind == CAR else 8.5, kind,
                 speed=ego_speed + rng.uniform(0.5, 4.0))
    for _ in range(4):
        r = rng.random()
        kind = CAR if r < 0.6 else (BUS if r < 0.8 else TRUCK)
        length = {CAR: 4.4, TRUCK: 8.5, BUS: 11.5}[kind]
        x, speed = x_start + rng.uniform(20, 250), rng.uniform(6, 12)
        if kind != CAR:
            # oncoming cars may pass the car during the drive; trucks and buses meet it only after the drive,
            # the nearest of them some 8 to 10 m ahead at its last frame. Alongside, their side would fill the first
            # image columns, which the right camera does not see (no stereo there), with disparities over 128 px
            near = _meets_after(x_start, length, speed + ego_speed, duration_s)
            x = near + (x - x_start - 20) / 230 * max(x_start + 250 - near, 100.0)
        _vehicle(b, rng, x, st.oncoming_y, length, kind, speed=-speed)
    return Scene(b.build(), st, ego_speed, -st.lane_y, x_start, x1 - x0)
