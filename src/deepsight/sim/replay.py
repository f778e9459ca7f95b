"""Replay closed-loop routes from their traces and render them as MP4 videos.

    python -m deepsight.sim.replay EVAL_DIR                 # every route of the folder
    python -m deepsight.sim.replay EVAL_DIR 1083 1094       # route ids (or RouteScenario_1083_rep0)
    python -m deepsight.sim.replay EVAL_DIR --worst 3       # the 3 lowest driving scores

From Python: `render_videos(eval_dir, which="worst" | "all" | "none", k=3)` (what the
evaluator calls) or `replay_route(eval_dir, route)` for one route; both return
`ReplayResult`s. Videos go to `EVAL_DIR/videos/<route_id>.mp4` unless told otherwise.

What it reads from an evaluation folder (`deepsight.evaluate`):

    results/RouteScenario_<id>_rep0.json   the record: status, driving score
    metric/<save_name>/route.json          the RouteSpec (id, scenario, seed, weather)
    metric/<save_name>/trace.jsonl         per step: the ego pose the agent saw, the control
                                           the world applied, the infractions the step added
    metric/<save_name>/predictions.jsonl   model agents only (optional): one line per replan

The world is deterministic, so resetting the route and applying the trace's controls drives
it again, this time with the sensors rendering `rgb_top_down` and `CAM_FRONT`. Each step's
replayed ego x/y, rounded as the trace rounds them (4 decimals), must equal the trace's to
1e-6 m; the first step that differs is `ReplayResult.diverged_at`, written on every later frame and warned
about, never hidden (a different world config than the evaluator's is the usual cause).

A frame is the BEV (upscaled `scale` times, ego heading up) beside the front camera scaled
to the same height, over a text panel:
- BEV overlays: the latest replan's planned waypoints (cyan; salmon when its decode
  failed), moved from the replan-time ego frame into the current one, and the driven
  trajectory from the trace (orange: the past 3 s thick, the next 2 s thin, dots 0.5 s apart);
- a red banner with each infraction, held 2 s from the step that added it;
- the panel: route id, scenario, status and driving score; t, speed, control; the latest
  replan and its chain-of-thought text (wrapped) when it has one.
"""

from __future__ import annotations

import argparse
import bisect
import json
import sys
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from tqdm import tqdm

from deepsight.config import from_dict
from deepsight.geometry import to_ego, to_world
from deepsight.sim.bev import BevConfig
from deepsight.sim.records import metric_info_path, result_path, route_id
from deepsight.sim.routes import RouteError, RouteSpec, load_routes
from deepsight.sim.sensors import SensorConfig, SensorSuite
from deepsight.sim.state import Control
from deepsight.sim.world import World, WorldConfig

CONF_DIR = Path(__file__).resolve().parents[3] / "conf"
BEV_NAME, CAMERA_NAME = "rgb_top_down", "CAM_FRONT"
# The trace rounds x/y to 4 decimals; the replayed pose, rounded the same way, must match it.
POSE_TOL_M = 1e-6
PAST_S, FUTURE_S, INFRACTION_HOLD_S = 3.0, 2.0, 2.0

# Overlay colours (RGB; frames are composed in RGB and converted once for the writer).
PLAN_RGB = (0, 235, 255)
PLAN_FAILED_RGB = (255, 120, 120)
DRIVEN_RGB = (255, 128, 0)  # not yellow: the BEV draws centre lines yellow
BANNER_RGB = (200, 20, 20)
WARN_RGB = (255, 140, 0)
PANEL_RGB = (18, 18, 22)
TEXT_RGB = (235, 235, 235)
FONT = cv2.FONT_HERSHEY_SIMPLEX
FONT_SCALE, LINE_H = 0.5, 20
PANEL_LINES = 7  # header, state, replan, up to 4 lines of CoT

Pose = tuple[float, float, float]  # world x, y, yaw


class ReplayError(RuntimeError):
    """A route that cannot be replayed; the message names the missing or bad file."""


@dataclass
class ReplayResult:
    """One rendered route."""

    path: Path  # the MP4
    frames: int  # frames written (one per trace step, unless the replay ended early)
    diverged_at: int | None  # first step whose replayed pose differs from the trace
    route_id: str
    max_error_m: float = 0.0  # largest replayed-vs-trace difference in x or y (rounded as the trace)


# ---------------------------------------------------------------- frames and transforms


def move_frame(points: np.ndarray, src: Pose, dst: Pose) -> np.ndarray:
    """Points [N, 2] in the ego frame at pose `src` -> the ego frame at pose `dst`
    (x forward, y right; e.g. a replan's waypoints into a later step's frame)."""
    return to_ego(to_world(np.asarray(points, float).reshape(-1, 2), *src), *dst)


def ego_to_bev_px(points: np.ndarray, cfg: BevConfig) -> np.ndarray:
    """Ego-frame points [N, 2] -> BEV pixel coordinates [N, 2] as (col, row), float:
    ego x up, ego y right, the ego at (row, col) = `cfg.ego_pixel` (deepsight.sim.bev)."""
    p = np.asarray(points, float).reshape(-1, 2)
    row0, col0 = cfg.ego_pixel
    r = 1.0 / cfg.meters_per_pixel
    return np.stack([col0 + p[:, 1] * r, row0 - p[:, 0] * r], axis=1)


# ---------------------------------------------------------------- the files of an eval folder


def default_configs() -> tuple[WorldConfig, SensorConfig]:
    """The world and sensor configs of conf/sim/default.yaml and conf/sensors/default.yaml
    (the code defaults where the conf folder is absent, e.g. an installed package)."""
    sim = CONF_DIR / "sim" / "default.yaml"
    sens = CONF_DIR / "sensors" / "default.yaml"
    # the sim file holds only overrides of WorldConfig's defaults (its `defaults` list names the schema)
    over = {k: v for k, v in (yaml.safe_load(sim.read_text()) or {}).items() if k != "defaults"} if sim.is_file() else {}
    world = from_dict(WorldConfig, over, str(sim))
    sensors = from_dict(SensorConfig, yaml.safe_load(sens.read_text()), "sensors") if sens.is_file() else SensorConfig()
    return world, sensors


def read_jsonl(path: Path) -> list[dict]:
    rows = []
    with path.open() as fh:
        for n, line in enumerate(fh, 1):
            if line.strip():
                try:
                    rows.append(json.loads(line))
                except json.JSONDecodeError as e:
                    raise ReplayError(f"{path}:{n}: not JSON ({e})") from e
    return rows


def _records(eval_dir: Path) -> list[dict]:
    res = eval_dir / "results"
    if not res.is_dir():
        raise ReplayError(f"{res}: no results folder (not an evaluation folder?)")
    out = []
    for f in sorted(res.glob("RouteScenario_*.json")):
        try:
            out += json.loads(f.read_text())["_checkpoint"]["records"]
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
            raise ReplayError(f"{f}: not a route result file ({type(e).__name__}: {e})") from e
    return out


def _route_from_sets(record: dict) -> RouteSpec | None:
    """The record's route in the conf/routes sets (for folders written before route.json):
    the record has id, scenario and weather but not the seed. The replay's pose check
    catches a wrong match."""
    scenario = str(record.get("scenario_name", "")).removesuffix("_1")
    for f in sorted(CONF_DIR.glob("routes/*.yaml")):
        try:
            routes = load_routes(f)
        except RouteError:
            continue
        for r in routes:
            if route_id(r) == record.get("route_id") and r.scenario == scenario \
                    and str(r.weather) == str(record.get("weather_id")):
                return r
    return None


def find_routes(eval_dir: str | Path) -> list[tuple[RouteSpec, dict]]:
    """Every route of an evaluation folder with its record, in route id order.

    The RouteSpec comes from `metric/<save_name>/route.json` (written by the evaluator);
    without it, from the conf/routes set that has the record's id, scenario and weather."""
    eval_dir = Path(eval_dir)
    out = []
    for rec in _records(eval_dir):
        f = eval_dir / "metric" / str(rec.get("save_name")) / "route.json"
        if f.is_file():
            try:
                d = json.loads(f.read_text())
                route = RouteSpec(**{k.name: d[k.name] for k in fields(RouteSpec) if k.name in d})
            except (json.JSONDecodeError, TypeError) as e:
                raise ReplayError(f"{f}: not a route ({type(e).__name__}: {e})") from e
            if route_id(route) != rec.get("route_id"):
                raise ReplayError(f"{f}: names {route_id(route)}, but its record is {rec.get('route_id')}")
        else:
            route = _route_from_sets(rec)
            if route is None:
                raise ReplayError(f"{f}: no route.json, and no route set in {CONF_DIR / 'routes'} has "
                                  f"{rec.get('route_id')} ({rec.get('scenario_name')}, weather {rec.get('weather_id')}); "
                                  "evaluate with this version or pass the RouteSpec to replay_route")
        out.append((route, rec))
    return sorted(out, key=lambda rr: rr[0].id)


def worst_routes(eval_dir: str | Path, k: int = 3) -> list[tuple[RouteSpec, dict]]:
    """The `k` routes with the lowest driving score (score_composed); ties by route id."""
    routes = find_routes(eval_dir)
    return sorted(routes, key=lambda rr: (float(rr[1]["scores"]["score_composed"]), rr[0].id))[:k]


def _record_of(eval_dir: Path, route: RouteSpec) -> dict | None:
    f = result_path(eval_dir, route)
    if not f.is_file():
        return None
    recs = json.loads(f.read_text()).get("_checkpoint", {}).get("records", [])
    return next((r for r in recs if r.get("route_id") == route_id(route)), None)


# ---------------------------------------------------------------- drawing


def _fixed(px: np.ndarray, shift: int = 3) -> np.ndarray:
    return np.round(np.asarray(px) * (1 << shift)).astype(np.int32)


def _wrap(text: str, width_px: int, scale: float = FONT_SCALE) -> list[str]:
    """Greedy word wrap to a pixel width (over-long words are cut)."""
    lines: list[str] = []
    for para in str(text).splitlines() or [""]:
        line = ""
        for word in para.split():
            cand = f"{line} {word}".strip()
            if cv2.getTextSize(cand, FONT, scale, 1)[0][0] <= width_px:
                line = cand
                continue
            if line:
                lines.append(line)
            while cv2.getTextSize(word, FONT, scale, 1)[0][0] > width_px and len(word) > 1:
                n = max(1, int(len(word) * width_px / cv2.getTextSize(word, FONT, scale, 1)[0][0]) - 1)
                lines.append(word[:n])
                word = word[n:]
            line = word
        lines.append(line)
    return lines


def _fit(text: str, width_px: int, scale: float = FONT_SCALE) -> str:
    """One line cut with '...' to fit `width_px`."""
    if cv2.getTextSize(text, FONT, scale, 1)[0][0] <= width_px:
        return text
    while text and cv2.getTextSize(text + "...", FONT, scale, 1)[0][0] > width_px:
        text = text[:-1]
    return text + "..."


def _text(img: np.ndarray, s: str, x: int, y: int, color=TEXT_RGB, scale: float = FONT_SCALE) -> None:
    cv2.putText(img, s, (x, y), FONT, scale, color, 1, cv2.LINE_AA)


def _strip(img: np.ndarray, lines: list[str], y0: int, color: tuple[int, int, int]) -> None:
    """A filled banner with white text across the top of `img` from row y0."""
    h = 8 + LINE_H * len(lines)
    img[y0:y0 + h] = (0.25 * img[y0:y0 + h] + 0.75 * np.array(color)).astype(np.uint8)
    for i, s in enumerate(lines):
        _text(img, _fit(s, img.shape[1] - 16), 8, y0 + 4 + LINE_H * (i + 1) - 5, (255, 255, 255))


def _polyline(img: np.ndarray, px: np.ndarray, color, thickness: int, dots: int = 0) -> None:
    if len(px) >= 2 and thickness > 0:
        cv2.polylines(img, [_fixed(px)], False, color, thickness, cv2.LINE_AA, 3)
    for p in px if dots else ():
        cv2.circle(img, tuple(int(v) for v in _fixed(p)), dots << 3, color, -1, cv2.LINE_AA, 3)


# ---------------------------------------------------------------- replay


def _pose(row: dict) -> Pose:
    return float(row["x"]), float(row["y"]), float(row["yaw"])


def _as_world_cfg(cfg: WorldConfig | dict | None) -> WorldConfig:
    if isinstance(cfg, WorldConfig):
        return cfg
    return from_dict(WorldConfig, cfg, "sim config") if cfg is not None else default_configs()[0]


def _as_sensor_cfg(cfg: SensorConfig | dict | None) -> SensorConfig:
    sc = cfg if isinstance(cfg, SensorConfig) else (from_dict(SensorConfig, cfg, "sensors") if cfg is not None else default_configs()[1])
    # Only the front camera is needed: fewer cameras make reset faster and never touch physics.
    return replace(sc, cameras=(CAMERA_NAME,))


def replay_route(
    eval_dir: str | Path,
    route: RouteSpec,
    out_path: str | Path | None = None,
    world_cfg: WorldConfig | dict | None = None,
    sensors_cfg: SensorConfig | dict | None = None,
    fps: float = 10.0,
    scale: int = 3,
    record: dict | None = None,
) -> ReplayResult:
    """Re-simulate `route` of `eval_dir` with its trace's controls and write the video
    (module docstring) to `out_path` (default `eval_dir/videos/<route_id>.mp4`).

    `world_cfg` must be the evaluator's for an exact replay (default: conf/sim/default.yaml);
    `sensors_cfg` only sets the look (default: conf/sensors/default.yaml). `record` is the
    route's result record (read from `results/` when not given; it labels the video)."""
    eval_dir = Path(eval_dir)
    rid = route_id(route)
    metric_dir = metric_info_path(eval_dir, route).parent
    trace_file = metric_dir / "trace.jsonl"
    if not trace_file.is_file():
        raise ReplayError(f"{trace_file}: no trace (evaluate with this version)")
    trace = read_jsonl(trace_file)
    if not trace:
        raise ReplayError(f"{trace_file}: the trace is empty (the route drove no step)")
    pred_file = metric_dir / "predictions.jsonl"
    preds = sorted(read_jsonl(pred_file), key=lambda p: int(p["frame"])) if pred_file.is_file() else []
    pred_frames = [int(p["frame"]) for p in preds]
    record = record if record is not None else _record_of(eval_dir, route)
    out = Path(out_path) if out_path is not None else eval_dir / "videos" / f"{rid}.mp4"
    out.parent.mkdir(parents=True, exist_ok=True)

    wcfg, scfg = _as_world_cfg(world_cfg), _as_sensor_cfg(sensors_cfg)
    world = World(wcfg, sensors=SensorSuite(scfg))
    obs = world.reset(route, render=[BEV_NAME, CAMERA_NAME])
    bev_cfg = scfg.bev
    scale = max(1, int(scale))
    bev_px = bev_cfg.size * scale
    cam_h, cam_w = scfg.height, scfg.width
    cam_w_out = int(round(cam_w * bev_px / cam_h / 2)) * 2  # even sizes suit the codec
    width, top = bev_px + cam_w_out, bev_px
    height = top + PANEL_LINES * LINE_H + 10
    height += height % 2

    tmp = out.with_name(f".{out.stem}.tmp{out.suffix}")  # cv2 picks the container by suffix
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (width, height))
    if not writer.isOpened():
        raise ReplayError(f"{tmp}: cv2.VideoWriter (mp4v) could not open the file")
    dt = wcfg.dt
    n_past, n_future, n_hold = round(PAST_S / dt), round(FUTURE_S / dt), round(INFRACTION_HOLD_S / dt)
    n_dot = max(1, round(0.5 / dt))
    legend_w = cv2.getTextSize("planned (latest replan)", FONT, FONT_SCALE, 1)[0][0] + 12
    xy = np.array([[r["x"], r["y"]] for r in trace], float)
    events = [(k, e) for k, r in enumerate(trace) for e in r.get("infractions", [])]
    status = record.get("status", "?") if record else "no result record"
    ds = f"DS {float(record['scores']['score_composed']):.1f}" if record else ""
    header = f"{rid}  {route.scenario}  seed {route.seed}  weather {route.weather}  |  {status}  {ds}"
    diverged_at, max_err, frames = None, 0.0, 0

    def to_px(p: np.ndarray) -> np.ndarray:  # ego frame -> upscaled BEV pixels (nearest upscale)
        return ego_to_bev_px(p, bev_cfg) * scale + (scale - 1) / 2

    try:
        for k, row in enumerate(trace):
            ego = obs.ego
            err = max(abs(round(ego.x, 4) - row["x"]), abs(round(ego.y, 4) - row["y"]))
            max_err = max(max_err, err)
            if diverged_at is None and err > POSE_TOL_M:
                diverged_at = k
            here: Pose = (ego.x, ego.y, ego.yaw)  # the frame the BEV image is drawn in

            bev = cv2.resize(obs.images[BEV_NAME], (bev_px, bev_px), interpolation=cv2.INTER_NEAREST)
            past = xy[max(0, k - n_past):k + 1]
            future = xy[k:k + n_future + 1]
            _polyline(bev, to_px(to_ego(past, *here)), DRIVEN_RGB, 2)
            _polyline(bev, to_px(to_ego(future, *here)), DRIVEN_RGB, 1)
            _polyline(bev, to_px(to_ego(future[::n_dot], *here)), DRIVEN_RGB, 0, dots=2)  # every 0.5 s
            i = bisect.bisect_right(pred_frames, k) - 1
            plan = preds[i] if i >= 0 else None
            plan_line = "plan: none yet" if preds else "plan: no predictions.jsonl (privileged agent)"
            if plan is not None:
                pf = int(plan["frame"])
                ok = bool(plan.get("ok", True))
                wps = np.asarray(plan.get("waypoints") or [], float).reshape(-1, 2)
                if len(wps) and 0 <= pf < len(trace):
                    # from where the ego was at the replan, through its waypoints
                    px = to_px(move_frame(np.vstack([[0.0, 0.0], wps]), _pose(trace[pf]), here))
                    color = PLAN_RGB if ok else PLAN_FAILED_RGB
                    _polyline(bev, px, color, 2)
                    _polyline(bev, px[1:], color, 1, dots=3)
                plan_line = (f"plan: replan at frame {pf} (t {float(plan.get('t', pf * dt)):.1f} s), "
                             f"{len(wps)} waypoints{'' if ok else ', DECODE FAILED (fallback)'}")
            bev[bev_px - 44:, :legend_w] = (0.3 * bev[bev_px - 44:, :legend_w] + 0.7 * np.array(PANEL_RGB)).astype(np.uint8)
            _text(bev, "planned (latest replan)", 6, bev_px - 26, PLAN_RGB)
            _text(bev, "driven -3 s .. +2 s", 6, bev_px - 8, DRIVEN_RGB)

            cam = cv2.resize(obs.images[CAMERA_NAME], (cam_w_out, bev_px), interpolation=cv2.INTER_LINEAR)
            frame = np.empty((height, width, 3), np.uint8)
            frame[:] = PANEL_RGB
            frame[:top, :bev_px] = bev
            frame[:top, bev_px:] = cam
            active = [e for j, e in events if j <= k < j + n_hold]
            if active:
                _strip(frame, [f"INFRACTION {e['key']}: {e['message']}" for e in active[-3:]], 0, BANNER_RGB)
            if diverged_at is not None:
                _strip(frame, [f"REPLAY DIVERGED from the trace at step {diverged_at} "
                               f"(now {err:.3f} m off): the world config differs from the evaluator's?"],
                       top - 8 - LINE_H, WARN_RGB)
            y = top + LINE_H
            _text(frame, _fit(header, width - 16), 8, y)
            c = Control(row["throttle"], row["steer"], row["brake"])
            _text(frame, f"t {row['t']:6.1f} s   frame {k}/{len(trace) - 1}   speed {row['speed']:5.2f} m/s "
                         f"({3.6 * row['speed']:5.1f} km/h)   throttle {c.throttle:.2f}  steer {c.steer:+.2f}  "
                         f"brake {c.brake:.2f}", 8, y + LINE_H)
            plan_rgb = TEXT_RGB if plan is None else (PLAN_RGB if plan.get("ok", True) else PLAN_FAILED_RGB)
            _text(frame, _fit(plan_line, width - 16), 8, y + 2 * LINE_H, plan_rgb)
            if plan is not None and plan.get("cot"):
                cot = _wrap(f"CoT: {plan['cot']}", width - 16)
                if len(cot) > PANEL_LINES - 3:
                    cot = cot[:PANEL_LINES - 4] + [_fit(cot[PANEL_LINES - 4] + " ...", width - 16)]
                for j, s in enumerate(cot):
                    _text(frame, s, 8, y + (3 + j) * LINE_H)
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            frames += 1

            if k == len(trace) - 1:
                break
            if world.done:  # the replay ended before the trace did: it cannot be the same drive
                diverged_at = k if diverged_at is None else diverged_at
                break
            obs = world.step(c)
    except BaseException:
        tmp.unlink(missing_ok=True)  # no half-written video is left behind
        raise
    finally:
        writer.release()
    tmp.replace(out)
    if diverged_at is not None:
        print(f"replay: {rid}: the replay diverged from {trace_file} at step {diverged_at} "
              f"(max {max_err:.4f} m); the video shows the replayed world", file=sys.stderr)
    return ReplayResult(out, frames, diverged_at, rid, max_err)


def render_videos(
    eval_dir: str | Path,
    which: str = "worst",
    k: int = 3,
    out_dir: str | Path | None = None,
    world_cfg: WorldConfig | dict | None = None,
    sensors_cfg: SensorConfig | dict | None = None,
    fps: float = 10.0,
    scale: int = 3,
    progress: bool = True,
    strict: bool = False,
) -> list[ReplayResult]:
    """Videos of an evaluation folder's routes: `which` = "worst" (the `k` lowest driving
    scores), "all" or "none". A route that cannot be replayed is reported on stderr and
    skipped (raises with `strict`). Videos go to `out_dir` (default `eval_dir/videos`)."""
    if which not in ("worst", "all", "none"):
        raise ValueError(f"render_videos: which must be worst, all or none, got {which!r}")
    if which == "none":
        return []
    eval_dir = Path(eval_dir)
    routes = worst_routes(eval_dir, k) if which == "worst" else find_routes(eval_dir)
    return _render(eval_dir, routes, out_dir, world_cfg, sensors_cfg, fps, scale, progress, strict)


def _render(eval_dir: Path, routes: list[tuple[RouteSpec, dict]], out_dir: str | Path | None,
            world_cfg: Any, sensors_cfg: Any, fps: float, scale: int, progress: bool,
            strict: bool) -> list[ReplayResult]:
    out_dir = Path(out_dir) if out_dir is not None else eval_dir / "videos"
    results = []
    for route, rec in tqdm(routes, desc="videos", unit="route", disable=not progress, file=sys.stderr):
        try:
            results.append(replay_route(eval_dir, route, out_dir / f"{route_id(route)}.mp4", world_cfg,
                                        sensors_cfg, fps, scale, record=rec))
        except ReplayError as e:
            if strict:
                raise
            print(f"replay: {route_id(route)}: {e}", file=sys.stderr)
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deepsight.sim.replay",
                                 description="Replay evaluated routes from their traces into MP4 videos.")
    ap.add_argument("eval_dir", type=Path, help="an evaluation folder (python -m deepsight.evaluate out=...)")
    ap.add_argument("routes", nargs="*", help="route ids (1083) or route_ids (RouteScenario_1083_rep0); none: all")
    ap.add_argument("--worst", type=int, metavar="K", help="only the K lowest driving scores")
    ap.add_argument("--out", type=Path, help="video folder (default EVAL_DIR/videos)")
    ap.add_argument("--fps", type=float, default=10.0)
    ap.add_argument("--scale", type=int, default=3, help="BEV upscale factor (3: 384 px)")
    args = ap.parse_args(argv)
    try:
        found = worst_routes(args.eval_dir, args.worst) if args.worst else find_routes(args.eval_dir)
    except ReplayError as e:
        print(f"replay: {e}", file=sys.stderr)
        return 2
    if args.routes:
        by_name = {route_id(r): (r, rec) for r, rec in found}
        by_name.update({str(r.id): (r, rec) for r, rec in found})
        missing = [x for x in args.routes if x not in by_name]
        if missing:
            print(f"replay: {args.eval_dir}: no route {missing}; it has "
                  f"{', '.join(str(r.id) for r, _ in found) or 'none'}", file=sys.stderr)
            return 2
        found = [by_name[x] for x in dict.fromkeys(args.routes)]
    results = _render(args.eval_dir, found, args.out, None, None, args.fps, args.scale, True, False)
    for r in results:
        note = "" if r.diverged_at is None else f"  (DIVERGED at step {r.diverged_at})"
        print(f"{r.path}  {r.frames} frames{note}")
    return 0 if len(results) == len(found) and all(r.diverged_at is None for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
