"""What the embedded world shows its sensors and annotators: plain records, no engine types.

The world wrapper (`world.py`) turns highway-env's road and vehicles into these records
once per step; the sensors (`sensors.py`), the clip writer and the annotations read only
these, so they never depend on highway-env internals.

Frames: world coordinates in metres with x along the map, y to the right of x, z up
(CARLA's left-handed convention, which is highway-env's own); `yaw` in radians, positive
when turning from +x toward +y. Ego frame: x forward, y right, z up.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from deepsight.geometry import box_corners

# Actor kinds. Bench2Drive annotation classes are derived from them (see `B2D_CLASS`).
EGO, CAR, TRUCK, EMERGENCY, WALKER, CONE, BARRIER, TRAFFIC_LIGHT, STOP_SIGN = (
    "ego", "car", "truck", "emergency", "walker", "cone", "barrier", "traffic_light", "stop_sign",
)
B2D_CLASS = {
    EGO: "ego_vehicle", CAR: "vehicle", TRUCK: "vehicle", EMERGENCY: "vehicle", WALKER: "walker",
    TRAFFIC_LIGHT: "traffic_light", STOP_SIGN: "traffic_sign",
}  # cones and barriers are static props: not a Bench2Drive box class (written under `static_props`)

# Blueprint names used in records and messages (CARLA's, so messages read like Bench2Drive's).
CAR_TYPES = ("vehicle.lincoln.mkz_2020", "vehicle.audi.tt", "vehicle.mini.cooper_s_2021",
             "vehicle.ford.mustang", "vehicle.nissan.patrol_2021", "vehicle.mercedes.coupe_2020",
             "vehicle.chevrolet.impala", "vehicle.dodge.charger_2020", "vehicle.tesla.model3")
TYPE_IDS = {
    EGO: "vehicle.lincoln.mkz_2020", TRUCK: "vehicle.carlamotors.carlacola",
    WALKER: "walker.pedestrian.0001", CONE: "static.prop.constructioncone",
    BARRIER: "static.prop.trafficwarning", TRAFFIC_LIGHT: "traffic.traffic_light", STOP_SIGN: "traffic.stop",
}
EMERGENCY_TYPES = {"ambulance": "vehicle.ford.ambulance", "firetruck": "vehicle.carlamotors.firetruck",
                   "police": "vehicle.dodge.charger_police_2020"}


@dataclass
class Actor:
    """One world object at one step."""

    id: int
    kind: str
    x: float
    y: float
    yaw: float
    length: float
    width: float
    height: float
    z: float = 0.0  # height of the box bottom above the road
    speed: float = 0.0  # m/s along yaw
    color: tuple[int, int, int] = (128, 128, 128)  # BGR, after the weather's tint
    # traffic_light: green/yellow/red; vehicles: dynamic/static; emergency: also siren on/off
    state: str = ""
    siren: bool = False
    affects_ego: bool = False  # a light or sign that governs the ego's route
    # Added by the world engine (defaults keep older readers working):
    type_id: str = ""  # Bench2Drive/CARLA blueprint name, e.g. vehicle.lincoln.mkz_2020
    lane_id: str = ""  # the lane the actor drives on (MapGeometry lane id), "" if none
    accel: float = 0.0  # m/s^2 along yaw over the last step
    # privileged: the path the actor intends to follow, [K, 2] world metres starting at its
    # position (vehicles: their lanes ahead; walkers: their walk); None when it will not move
    path: np.ndarray | None = None

    def corners(self) -> np.ndarray:
        """Footprint corners [4, 2] (front-left, front-right, rear-right, rear-left)."""
        return box_corners(self.x, self.y, self.yaw, self.length, self.width)


@dataclass
class Lane:
    """A lane as a centre polyline with its width and markings (static for a route)."""

    id: str
    centre: np.ndarray  # [N, 2] world metres, in the lane's driving direction
    width: float
    left_marking: str = "dashed"  # solid | dashed | double | none
    right_marking: str = "dashed"
    kind: str = "driving"  # driving | shoulder | sidewalk
    on_route: bool = False
    speed_limit: float = 0.0  # m/s (added by the world engine; 0 = unknown)
    junction: bool = False  # a lane inside a junction box (or the box itself)


@dataclass
class StopLine:
    """Where the ego must stop for a light or a sign; `light_id` names the governing light."""

    a: tuple[float, float]
    b: tuple[float, float]
    kind: str  # light | stop
    light_id: int | None = None


@dataclass
class Weather:
    """Visual variation only (colours and brightness); it never changes the physics."""

    id: int = 0
    sky: tuple[int, int, int] = (235, 206, 135)  # BGR
    ground: tuple[int, int, int] = (70, 110, 70)
    road: tuple[int, int, int] = (80, 80, 80)
    marking: tuple[int, int, int] = (230, 230, 230)
    brightness: float = 1.0


@dataclass
class MapGeometry:
    """The static layout of one route: lanes, stop lines, the route polyline."""

    lanes: list[Lane]
    stop_lines: list[StopLine] = field(default_factory=list)
    route: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # [M, 2] world metres
    town: str = "Embedded"
    # Added by the world engine, one value per route point:
    route_speed_limit: np.ndarray = field(default_factory=lambda: np.zeros(0))  # [M] m/s
    route_command: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))  # [M] RoadOption ids


@dataclass
class Snapshot:
    """Everything dynamic at one step. `actors` excludes the ego."""

    frame: int
    t: float
    ego: Actor
    actors: list[Actor]
    lights: dict[int, str] = field(default_factory=dict)  # light id -> green/yellow/red


@dataclass
class EgoDynamics:
    """The ego's motion at one step (world frame), as Bench2Drive annotates it."""

    acceleration: tuple[float, float, float] = (0.0, 0.0, 0.0)
    angular_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    throttle: float = 0.0
    steer: float = 0.0
    brake: float = 0.0


@dataclass
class RoutePoints:
    """Route guidance as the leaderboard gives it: near/far command points (world metres,
    CARLA RoadOption ids) and the target point the agent should head for."""

    target: tuple[float, float]
    near: tuple[float, float]
    command_near: int
    far: tuple[float, float]
    command_far: int
    next_command: int
    completion: float = 0.0  # fraction of the route done, 0..1


@dataclass
class Control:
    """Low-level control, CARLA style: throttle and brake in [0, 1], steer in [-1, 1]."""

    throttle: float = 0.0
    steer: float = 0.0
    brake: float = 0.0


@dataclass
class Trajectory:
    """Planned ego positions at 0.5 s steps in the ego frame (x forward, y right), [N, 2]."""

    waypoints: np.ndarray
    dt: float = 0.5


@dataclass
class Observation:
    """What an agent receives each step. `snapshot` and `scene_labels` are privileged:
    only the expert and the data collector may read them."""

    frame: int
    t: float
    ego: Actor
    dynamics: EgoDynamics
    route: RoutePoints
    snapshot: Snapshot
    images: dict[str, np.ndarray] = field(default_factory=dict)  # sensor name -> RGB / class map
    scene_labels: dict = field(default_factory=dict)
