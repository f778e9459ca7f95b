"""BEV class maps drawn from a frame's annotation boxes (`world.source=annotations`).

World targets for clips whose top-down images cannot serve: a downloaded Bench2Drive set
has `rgb_top_down` renders at an unstated scale and in CARLA's changing look; its
annotations give every box within 100 m, so the frame can be drawn in the BEV classes of
docs/data_format.md ("BEV conventions", deepsight.conventions) at a known scale, directly
in the ego frame the target is wanted in (no warp).

Drawn: the ego, vehicles (emergency vehicles by their CARLA blueprint), walkers, traffic
lights by state (on their box: Bench2Drive's light box), stop signs, and obstacles (the
embedded clips' `static_props`, cones and barriers; nuScenes' `movable_object.*` boxes),
in the embedded renderer's priority order (later wins): traffic lights, stop signs,
static obstacles, walkers, vehicles, emergency vehicles, the ego. Not drawn, because the annotations do not hold them: the road,
sidewalks, lane markings, stop lines and the route (a Bench2Drive frame has only its next
route point and the far command point), which stay `unlabeled`.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from deepsight.conventions import (
    EGO_CLASS,
    EMERGENCY_CLASS,
    LIGHT_GREEN,
    LIGHT_RED,
    LIGHT_YELLOW,
    OBSTACLE,
    STOP,
    UNLABELED,
    VEHICLE,
    WALKER_CLASS,
)
from deepsight.geometry import box_corners, to_ego

LIGHT_CLASS = {"red": LIGHT_RED, "yellow": LIGHT_YELLOW, "green": LIGHT_GREEN}  # other states: STOP, as the embedded BEV
ORDER = (LIGHT_RED, LIGHT_YELLOW, LIGHT_GREEN, STOP, OBSTACLE, WALKER_CLASS, VEHICLE, EMERGENCY_CLASS, EGO_CLASS)
EMERGENCY_TYPES = ("ambulance", "firetruck", "police")  # CARLA blueprints of Bench2Drive's emergency vehicles
POLE_M = 1.0  # lights and signs are thin poles: a footprint of at least 1 m so they show
SHIFT = 3  # sub-pixel bits for OpenCV drawing


def box_class(box: dict[str, Any], first: bool = False) -> int | None:
    """The BEV class of an annotation box (None: not drawn); `first`: the ego's box."""
    cls = box.get("class")
    if first or cls == "ego_vehicle":
        return EGO_CLASS
    if cls == "vehicle":
        kind = str(box.get("type_id", ""))
        return EMERGENCY_CLASS if box.get("siren") or any(k in kind for k in EMERGENCY_TYPES) else VEHICLE
    if cls == "walker":
        return WALKER_CLASS
    if cls == "traffic_light":
        return LIGHT_CLASS.get(str(box.get("state", "")).lower(), STOP)
    if cls == "traffic_sign":
        return STOP if "stop" in str(box.get("type_id", "")).lower() else None
    if cls == "static_prop" or str(cls).startswith("movable_object."):  # nuScenes: barriers, cones, debris
        return OBSTACLE
    return None


def render_annotation_bev(anno: dict[str, Any], pose: tuple[float, float, float], size: tuple[int, int],
                          meters_per_pixel: float, ego_pixel: tuple[float, float]) -> np.ndarray:
    """uint8 [H, W] class ids of the frame's boxes, seen from the ego pose `pose` (world
    x, y, yaw: the frame's own, or another frame's for a warped target), ego x up and
    ego y right, `ego_pixel` (row, col) the pixel of the ego's position."""
    h, w = size
    ids = np.full((h, w), UNLABELED, np.uint8)
    boxes = anno.get("bounding_boxes") or []
    items = []
    for i, b in enumerate([*boxes, *(anno.get("static_props") or [])]):
        cls = box_class(b, first=i == 0 and bool(boxes))
        if cls is None:
            continue
        where = b.get("center") or b["location"]  # the box's middle (an actor's location is its base)
        length, width = 2 * float(b["extent"][0]), 2 * float(b["extent"][1])
        if cls not in (EGO_CLASS, VEHICLE, EMERGENCY_CLASS, WALKER_CLASS, OBSTACLE):
            length, width = max(length, POLE_M), max(width, POLE_M)
        corners = box_corners(float(where[0]), float(where[1]), np.radians(float(b["rotation"][2])),
                              max(length, meters_per_pixel), max(width, meters_per_pixel))
        items.append((ORDER.index(cls), i, cls, corners))
    row0, col0 = ego_pixel
    for _, _, cls, corners in sorted(items, key=lambda it: it[:2]):  # priority, then the annotation's order
        e = to_ego(corners, *pose)  # [4, 2] ego x forward, y right
        px = np.stack([col0 + e[:, 1] / meters_per_pixel, row0 - e[:, 0] / meters_per_pixel], axis=1)
        cv2.fillConvexPoly(ids, np.round(px * (1 << SHIFT)).astype(np.int32), int(cls), cv2.LINE_8, SHIFT)
    return ids
