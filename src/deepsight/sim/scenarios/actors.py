"""World objects on highway-env: the ego, traffic (IDM/MOBIL), walkers, props, a fast Road.

Small subclasses of highway-env's classes, each saying only what differs:

- `Ego`: a bicycle-model `Vehicle` driven by acceleration and wheel angle (set by the
  world from throttle/brake/steer); it never reverses and is never frozen by a crash
  (highway-env stops a crashed vehicle for good; CARLA lets the ego drive on).
- `Traffic`: an `IDMVehicle` that also stops for red lights and stop signs, can follow its
  lane with a lateral offset (vehicles invading a lane), may have the right of way
  (`priority`: it does not brake for traffic crossing its lane), may exceed the lane's
  limit (`ignore_limit`), and obeys scripted overrides (a hard brake, a cut-in that
  ignores its own lane).
- `Walker`, `Prop`: road objects; a walker follows a polyline once started.
- `FastRoad`: highway-env's `Road` with vectorised neighbour search (its lane, the next
  one on its route; a thing is in a lane when its footprint overlaps it by 0.2 m), a
  lane graph without the U-turns highway-env's two-way roads imply, a cached lane look-up
  and a bounding-circle broad phase before highway-env's polygon collision tests.

Every object carries `info: ActorInfo` (id, kind, Bench2Drive type id, colour, ...), which
is what the world writes into its `state.Actor` records.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import CircularLane, SineLane, StraightLane
from highway_env.road.road import LaneIndex, Road
from highway_env.utils import not_zero, wrap_to_pi
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Obstacle, RoadObject

from deepsight.sim.state import (
    BARRIER,
    CAR,
    CONE,
    EGO,
    EMERGENCY,
    STOP_SIGN,
    TRAFFIC_LIGHT,
    TRUCK,
    WALKER,
)

# Footprint (length, width, height) per kind, metres.
SIZES = {
    EGO: (4.9, 2.1, 1.5), CAR: (4.6, 1.9, 1.5), TRUCK: (7.5, 2.5, 3.0), EMERGENCY: (5.6, 2.1, 2.2),
    WALKER: (0.6, 0.6, 1.75), CONE: (0.4, 0.4, 0.7), BARRIER: (0.6, 2.0, 1.0),
    TRAFFIC_LIGHT: (0.4, 0.4, 4.5), STOP_SIGN: (0.3, 0.3, 2.2),
}


@dataclass
class ActorInfo:
    """Identity and look of one world object (static over a route, except `state`)."""

    id: int
    kind: str
    type_id: str
    color: tuple[int, int, int]  # BGR, before the weather's tint
    height: float
    state: str = ""  # vehicles: dynamic/static; lights: green/yellow/red
    siren: bool = False
    role: str = ""  # the scenario's name for it (lead, cut_in, ev, flow, parked, ...)
    tinted: tuple[int, int, int] = (128, 128, 128)  # `color` after the route's weather tint


def _clip(x: float, bound: float) -> float:
    """Scalar clip to [-bound, bound] (np.clip is slow on scalars)."""
    return float(min(max(x, -bound), bound))


def _set_size(obj: RoadObject, kind: str) -> None:
    obj.LENGTH, obj.WIDTH, _ = SIZES[kind]
    obj.diagonal = math.hypot(obj.LENGTH, obj.WIDTH)


class Ego(Vehicle):
    """The ego: acceleration and front-wheel angle come from the world each step."""

    MIN_SPEED = 0.0  # no reverse gear

    def __init__(self, road: Road, position, heading: float, speed: float, info: ActorInfo):
        super().__init__(road, position, heading, speed)
        self.info = info
        _set_size(self, EGO)
        self.touched: set[int] = set()  # ids of objects touched since the world last cleared it

    def act(self, action: dict | None = None) -> None:
        if action:
            self.action = action

    def step(self, dt: float) -> None:
        # highway-env's bicycle model, without its crash freeze; after a push-back by a
        # solid object the ego keeps only the speed it really made good.
        delta = float(self.action["steering"])
        acc = float(self.action["acceleration"])
        beta = math.atan(0.5 * math.tan(delta))
        start = self.position.copy()
        direction = np.array([math.cos(self.heading + beta), math.sin(self.heading + beta)])
        self.position = self.position + self.speed * direction * dt
        if self.impact is not None:
            self.position = self.position + self.impact
            self.impact = None
            made = float(np.dot(self.position - start, direction)) / dt
            self.speed = float(np.clip(made, 0.0, self.speed))
        self.heading += self.speed * math.sin(beta) / (self.LENGTH / 2) * dt
        self.speed = max(0.0, min(self.MAX_SPEED, self.speed + acc * dt))
        self.crashed = False  # the world's own collision test records what was hit
        self.on_state_update()

    def on_state_update(self) -> None:
        if self.road:
            self.lane_index = self.road.lane_of(self.position, self.heading, self.lane_index)
            self.lane = self.road.network.get_lane(self.lane_index)

    def handle_collisions(self, other: RoadObject, dt: float = 0) -> None:
        if other is self or not other.collidable:
            return
        intersecting, will_intersect, transition = self._is_colliding(other, dt)
        if intersecting or (will_intersect and other.solid):
            self.touched.add(other.info.id)  # a contact within a physics step (the monitor reads it)
        if isinstance(other, Traffic) and (other.crashed or other.speed < 0.1):
            # a crashed or standing vehicle is as immovable as an obstacle: the ego is
            # pushed back and does not shove it down the road (highway-env splits the push)
            if will_intersect and transition is not None:
                self.impact = transition
            if intersecting:
                other.crashed = True
            return
        super().handle_collisions(other, dt)


class Traffic(IDMVehicle):
    """IDM/MOBIL traffic that also stops for lights and stop signs, with scripted overrides."""

    def __init__(self, road: Road, position, heading: float, speed: float, info: ActorInfo,
                 target_speed: float | None = None, route: list[LaneIndex] | None = None,
                 enable_lane_change: bool = False, lateral_offset: float = 0.0):
        self.info = info
        self.lateral_offset = lateral_offset  # m, positive to the lane's right
        self.forced_accel: float | None = None  # a scripted acceleration (hard brake)
        self.cutting_in = False  # a scripted lane change: only the target lane counts
        self.finished = False  # reached the end of its route: the world removes it
        self.stopped_for: set[int] = set()  # stop signs it has served
        self.stop_timer = 0.0
        self.ignore_limit = False  # an emergency vehicle, a scripted car: above the lane's limit
        # right of way: it does not brake for vehicles crossing its lane, only for those
        # driving along it (flows that the ego must yield to)
        self.priority = False
        super().__init__(road, position, heading, speed, route=route, target_speed=target_speed,
                         enable_lane_change=enable_lane_change)
        _set_size(self, info.kind)
        self.TIME_WANTED = 1.2
        self.DISTANCE_WANTED = 3.0 + self.LENGTH

    def on_state_update(self) -> None:
        if self.road:
            self.lane_index = self.road.lane_of(self.position, self.heading, self.lane_index)
            self.lane = self.road.network.get_lane(self.lane_index)

    def steering_control(self, target_lane_index: LaneIndex) -> float:
        # highway-env's lane-keeping law, about a lateral offset from the lane centre
        lane = self.road.network.get_lane(target_lane_index)
        s, r = lane.local_coordinates(self.position)
        r -= self.lateral_offset
        future = lane.heading_at(s + self.speed * self.TAU_PURSUIT)
        lat_speed = -self.KP_LATERAL * r
        heading_ref = future + _clip(math.asin(_clip(lat_speed / not_zero(self.speed), 1.0)), math.pi / 4)
        rate = self.KP_HEADING * wrap_to_pi(heading_ref - self.heading)
        slip = math.asin(_clip(self.LENGTH / 2 / not_zero(self.speed) * rate, 1.0))
        return _clip(math.atan(2 * math.tan(slip)), self.MAX_STEERING_ANGLE)

    def follow_road(self) -> None:
        # highway-env's, restricted to lanes that continue forward (at the end of a
        # two-way road its successor graph also holds the U-turn onto the other side)
        if self.road.network.get_lane(self.target_lane_index).after_end(self.position):
            nxt = self.road.next_forward(self.target_lane_index, self.route)
            if nxt is not None:
                self.target_lane_index = nxt

    def act(self, action: dict | str | None = None) -> None:
        if self.crashed or self.finished:
            return
        if not self.road.successors(self.lane_index) and \
                self.lane.local_coordinates(self.position)[0] > self.lane.length - 1.0:
            self.finished = True  # drove off the end of the map: the world removes it
            return
        self.follow_road()
        if self.enable_lane_change:
            self.change_lane_policy()
        steering = self.steering_control(self.target_lane_index)
        front, _ = self.road.neighbour_vehicles(self, self.lane_index)
        acc = self.acceleration(self, front)
        if self.lane_index != self.target_lane_index:
            front2, _ = self.road.neighbour_vehicles(self, self.target_lane_index)
            acc2 = self.acceleration(self, front2)
            acc = acc2 if self.cutting_in else min(acc, acc2)
        stop = self.road.rule_stop(self)
        if stop is not None:
            acc = min(acc, self.stop_acceleration(stop))
        if self.forced_accel is not None:
            acc = self.forced_accel
        Vehicle.act(self, {"steering": steering, "acceleration": _clip(acc, self.ACC_MAX)})

    def acceleration(self, ego_vehicle, front_vehicle=None, rear_vehicle=None) -> float:
        if ego_vehicle is not self or not self.ignore_limit:
            return super().acceleration(ego_vehicle, front_vehicle, rear_vehicle)
        # highway-env's IDM without clipping the desired speed to the lane's limit
        acc = self.COMFORT_ACC_MAX * (1 - (max(self.speed, 0) / max(self.target_speed, 0.1)) ** self.DELTA)
        if front_vehicle:
            d = self.lane_distance_to(front_vehicle)
            acc -= self.COMFORT_ACC_MAX * (self.desired_gap(self, front_vehicle) / not_zero(d)) ** 2
        return acc

    def stop_acceleration(self, gap: float) -> float:
        """IDM toward a standstill point `gap` metres ahead of the front bumper."""
        v0 = max(self.target_speed, 0.1)
        ab = -self.COMFORT_ACC_MAX * self.COMFORT_ACC_MIN
        s_star = 1.5 + self.speed * self.TIME_WANTED + self.speed ** 2 / (2 * math.sqrt(ab))
        free = 1 - (max(self.speed, 0) / v0) ** self.DELTA
        return self.COMFORT_ACC_MAX * (free - (s_star / max(gap, 0.1)) ** 2)

    def step(self, dt: float) -> None:
        super().step(dt)
        if self.speed < 0:  # IDM never reverses
            self.speed = 0.0


class Walker(RoadObject):
    """A pedestrian: stands until started, then walks along `path` at `walk_speed`."""

    def __init__(self, road: Road, position, heading: float, info: ActorInfo,
                 path: np.ndarray | None = None, walk_speed: float = 1.4):
        super().__init__(road, position, heading, 0.0)
        self.info = info
        _set_size(self, WALKER)
        self.solid = False  # the ego is not stopped by a person: it hits them
        self.path = np.asarray(path if path is not None else [position], float)  # [K, 2]
        self.walk_speed = walk_speed
        self.target = 1
        self.walking = False
        self.knocked = False

    def start(self) -> None:
        self.walking = True

    def step(self, dt: float) -> None:
        if not self.walking or self.knocked or self.target >= len(self.path):
            self.speed = 0.0
            return
        to = self.path[self.target] - self.position
        dist = float(np.linalg.norm(to))
        move = self.walk_speed * dt
        if dist <= move:
            self.position = self.path[self.target].copy()
            self.target += 1
        else:
            self.position = self.position + to / dist * move
        self.heading = math.atan2(to[1], to[0])
        self.speed = self.walk_speed if self.target < len(self.path) else 0.0

    def remaining_path(self) -> np.ndarray:
        return np.vstack([self.position[None], self.path[self.target:]])


class Prop(Obstacle):
    """A static object: parked or crashed vehicle, cone, barrier, light pole, sign pole."""

    def __init__(self, road: Road, position, heading: float, info: ActorInfo, solid: bool = True):
        super().__init__(road, position, heading, 0.0)
        self.info = info
        _set_size(self, info.kind)
        self.solid = solid
        self.knocked = False


def local_coords_many(lane, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised `lane.local_coordinates` for [N, 2] points."""
    if isinstance(lane, SineLane):
        delta = pts - lane.start
        s = delta @ lane.direction
        r = delta @ lane.direction_lateral
        return s, r - lane.amplitude * np.sin(lane.pulsation * s + lane.phase)
    if isinstance(lane, StraightLane):
        delta = pts - lane.start
        return delta @ lane.direction, delta @ lane.direction_lateral
    if isinstance(lane, CircularLane):
        delta = pts - lane.center
        phi = np.arctan2(delta[:, 1], delta[:, 0])
        phi = lane.start_phase + (np.mod(phi - lane.start_phase + np.pi, 2 * np.pi) - np.pi)
        r = np.hypot(delta[:, 0], delta[:, 1])
        return lane.direction * (phi - lane.start_phase) * lane.radius, lane.direction * (lane.radius - r)
    out = np.array([lane.local_coordinates(p) for p in pts]).reshape(-1, 2)
    return out[:, 0], out[:, 1]


class FastRoad(Road):
    """highway-env's Road with vectorised queries; `rules` is set by the world."""

    def __init__(self, network, np_random, lane_map, rules=None):
        super().__init__(network, [], [], np_random=np_random, record_history=False,
                         neighbour_vehicles_connected_lanes=True)
        self.lane_map = lane_map  # LaneMap over the network lanes only (keys: LaneIndex)
        self.rules = rules
        self._pos = np.zeros((0, 2))
        self._things: list[RoadObject] = []
        self._succ: dict[LaneIndex, list[LaneIndex]] = {}
        self._pred: dict[LaneIndex, list[LaneIndex]] = {}

    # --- lane look-up: keep the current lane while on it, else search nearby lanes
    def lane_of(self, position: np.ndarray, heading: float, hint: LaneIndex | None) -> LaneIndex:
        if hint is not None:
            lane = self.network.get_lane(hint)
            s, r = lane.local_coordinates(position)
            if 0.0 <= s <= lane.length and abs(r) <= lane.width_at(s) / 2 and \
                    abs(wrap_to_pi(heading - lane.heading_at(s))) < math.pi / 2:
                return hint
        nos = self.lane_map.query(position, margin=1.0)[0]
        if len(nos):
            keys = [self.lane_map.keys[i] for i in nos]
            return min(keys, key=lambda k: self.network.get_lane(k).distance_with_heading(position, heading))
        return self.network.get_closest_lane_index(position, heading)

    # --- lane graph without U-turns
    def successors(self, index: LaneIndex) -> list[LaneIndex]:
        """Lanes continuing `index` forward (heading change under 60 deg at the joint)."""
        if index not in self._succ:
            lane = self.network.get_lane(index)
            h_end = lane.heading_at(lane.length)
            out = []
            for to, lanes in self.network.graph.get(index[1], {}).items():
                for k, nxt in enumerate(lanes):
                    if math.cos(nxt.heading_at(0.0) - h_end) > 0.5:
                        out.append((index[1], to, k))
            self._succ[index] = out
        return self._succ[index]

    def predecessors(self, index: LaneIndex) -> list[LaneIndex]:
        if index not in self._pred:
            self._pred[index] = [k for k in self.network.lanes_dict() if index in self.successors(k)]
        return self._pred[index]

    def next_forward(self, index: LaneIndex, route: list | None) -> LaneIndex | None:
        """The lane after `index`: the route's choice when it has one, else the forward
        successor keeping the lane id (None at a dead end)."""
        succ = self.successors(index)
        if not succ:
            return None
        for r in route or []:
            if r[0] == index[1]:
                ids = [k for k in succ if k[1] == r[1]]
                if ids:
                    want = r[2] if r[2] is not None else index[2]
                    return min(ids, key=lambda k: abs(k[2] - want))
        roads = sorted({k[1] for k in succ})
        ids = [k for k in succ if k[1] == roads[0]]
        return min(ids, key=lambda k: abs(k[2] - index[2]))

    # --- neighbour search over cached positions
    def act(self) -> None:
        self._things = [v for v in self.vehicles] + [o for o in self.objects if o.collidable]
        self._pos = np.array([t.position for t in self._things]).reshape(-1, 2)
        self._half_w = np.array([t.WIDTH / 2 for t in self._things])
        self._slot = {id(t): i for i, t in enumerate(self._things)}
        self._heading = np.array([t.heading for t in self._things])
        self._moving = np.array([isinstance(t, Vehicle) and t.speed > 0.5 for t in self._things])
        for vehicle in self.vehicles:
            vehicle.act()

    def neighbour_vehicles(self, vehicle, lane_index: LaneIndex = None):
        lane_index = lane_index or vehicle.lane_index
        if not lane_index or not len(self._things):
            return None, None
        lane = self.network.get_lane(lane_index)
        s = lane.local_coordinates(vehicle.position)[0]
        # this lane, the one after it on the vehicle's route, and (for lane changes, which
        # need the vehicle behind) the lanes before it
        searches = [(lane, 0.0)]
        nxt = self.next_forward(lane_index, getattr(vehicle, "route", None))
        if nxt is not None:
            searches.append((self.network.get_lane(nxt), lane.length))
        if getattr(vehicle, "enable_lane_change", False):
            for prv in self.predecessors(lane_index):
                p = self.network.get_lane(prv)
                searches.append((p, -p.length))
        free = np.ones(len(self._things), bool)
        if id(vehicle) in self._slot:
            free[self._slot[id(vehicle)]] = False
        if getattr(vehicle, "priority", False):
            along = np.cos(self._heading - vehicle.heading) > 0.95  # within 18 deg of its own
            free &= along | ~self._moving  # crossing traffic is ignored, standing things are not
        best_front = best_rear = None
        s_front = s_rear = None
        for search, offset in searches:
            sv, rv = local_coords_many(search, self._pos)
            # in the lane when its footprint overlaps the lane by 0.2 m or more (highway-env
            # takes centres within half a lane + 1 m, which stops traffic for cones that
            # stand on the neighbouring lane's line)
            on = free & (np.abs(rv) <= search.width_at(0) / 2 + self._half_w - 0.2) & \
                (sv >= -search.VEHICLE_LENGTH) & (sv < search.length + search.VEHICLE_LENGTH)
            if not on.any():
                continue
            idx = np.nonzero(on)[0]
            sv = sv[idx] + offset
            free[idx] = False
            ahead = sv >= s
            if ahead.any():
                k = int(np.argmin(np.where(ahead, sv, np.inf)))
                if s_front is None or sv[k] < s_front:
                    s_front, best_front = sv[k], self._things[idx[k]]
            if (~ahead).any():
                k = int(np.argmax(np.where(~ahead, sv, -np.inf)))
                if s_rear is None or sv[k] > s_rear:
                    s_rear, best_rear = sv[k], self._things[idx[k]]
        return best_front, best_rear

    def rule_stop(self, vehicle) -> float | None:
        return self.rules.stop_gap(vehicle) if self.rules is not None else None

    # --- physics: highway-env's dynamics and collision response, with a broad phase
    def step(self, dt: float) -> None:
        for vehicle in self.vehicles:
            vehicle.step(dt)
        for obj in self.objects:
            if isinstance(obj, Walker):
                obj.step(dt)
        movers = self.vehicles
        statics = [o for o in self.objects if o.collidable]
        if not movers:
            return
        pm = np.array([v.position for v in movers])
        rm = np.array([v.diagonal / 2 + v.speed * dt for v in movers])
        d = np.linalg.norm(pm[:, None] - pm[None], axis=-1)
        close = d <= rm[:, None] + rm[None]
        for i, j in zip(*np.nonzero(np.triu(close, 1)), strict=True):
            movers[i].handle_collisions(movers[j], dt)
        if statics:
            ps = np.array([o.position for o in statics])
            rs = np.array([o.diagonal / 2 for o in statics])
            d = np.linalg.norm(pm[:, None] - ps[None], axis=-1)
            for i, j in zip(*np.nonzero(d <= rm[:, None] + rs[None]), strict=True):
                movers[i].handle_collisions(statics[j], dt)
