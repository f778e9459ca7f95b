"""Speed of the embedded world, measured in one process (one core), same routes for each mode:

    (a) world: the world stepping with the expert and its trajectory follower in the loop
    (b) world + BEV: (a) plus both BEV outputs (rgb_top_down, bev_semantic) every step
    (c) world + cameras + BEV: (b) plus the six cameras, all at the default resolutions
    (d) with --write: (c) plus writing the clip (JPEGs, PNG, annotation), as collection does

    python -m deepsight.bench.sim [--routes dev10] [--n-routes 3] [--steps 300] [--repeat 1] [--write]

Prints steps/s per mode, the ratios to (a), and where the time goes (ms per step per
component; the world's step includes the follower). Modes run interleaved route by route
after a short warm-up. Target: >= 40 steps/s for (c).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from deepsight.sim.sensors import BEV_SENSORS, CAMERAS, SensorConfig, SensorSuite
from deepsight.sim.state import Control
from deepsight.sim.weather import make_weather

CONF_DIR = Path(__file__).resolve().parents[3] / "conf"
TARGET_STEPS_PER_S = 40.0
MODES = {
    "a": ("world", ()),
    "b": ("world + BEV", BEV_SENSORS),
    "c": ("world + 6 cameras + BEV", CAMERAS + BEV_SENSORS),
    "d": ("(c) + clip writing", CAMERAS + BEV_SENSORS),
}
COMPONENTS = ("expert", "world", "bev", "cameras", "write")


@dataclass
class Timing:
    steps: int = 0
    ms: dict[str, float] = field(default_factory=lambda: dict.fromkeys(COMPONENTS, 0.0))
    reset_ms: dict[str, float] = field(default_factory=lambda: {"world": 0.0, "sensors": 0.0})
    routes: int = 0

    @property
    def loop_ms(self) -> float:
        return sum(self.ms.values())

    @property
    def steps_per_s(self) -> float:
        return 1000.0 * self.steps / self.loop_ms if self.loop_ms else 0.0


def run_mode(mode: str, routes: list, steps: int, sensor_cfg: SensorConfig, tm: Timing | None = None) -> Timing:
    """Drive `routes` (up to `steps` each) in `mode`, adding the times to `tm`."""
    from deepsight.sim.agents import ExpertAgent
    from deepsight.sim.clip_writer import ClipInfo, ClipWriter
    from deepsight.sim.world import World, WorldConfig

    names = MODES[mode][1]
    cams = [n for n in names if n in CAMERAS]
    bevs = [n for n in names if n in BEV_SENSORS]
    tm = tm or Timing()
    clock = time.perf_counter
    with tempfile.TemporaryDirectory(prefix="bench_sim_") as tmp:
        for r in routes:
            t = clock()
            world, agent = World(WorldConfig()), ExpertAgent()
            obs = world.reset(r)
            agent.reset(r, world.geometry)
            tm.reset_ms["world"] += 1000 * (clock() - t)
            suite = writer = None
            if names:
                t = clock()
                suite = SensorSuite(sensor_cfg)
                weather = make_weather(r.weather)
                suite.reset(world.geometry, weather)
                tm.reset_ms["sensors"] += 1000 * (clock() - t)
                if mode == "d":
                    info = ClipInfo(r.scenario, r.id, r.seed, r.weather, r.town)
                    writer = ClipWriter(tmp, info, suite.calibration(), suite.cfg, weather)
            n = 0
            while not world.done and n < steps:
                t0 = clock()
                action = agent.act(obs)
                t1 = clock()
                images = suite.render(obs.snapshot, bevs) if bevs else {}
                t2 = clock()
                if cams:
                    images |= suite.render(obs.snapshot, cams)
                t3 = clock()
                nxt = world.step(action)
                t4 = clock()
                if writer is not None:
                    d = nxt.dynamics
                    writer.add(obs, images, Control(d.throttle, d.steer, d.brake), agent.last_action)
                t5 = clock()
                obs = nxt
                n += 1
                for k, v in zip(COMPONENTS, (t1 - t0, t4 - t3, t2 - t1, t3 - t2, t5 - t4), strict=True):
                    tm.ms[k] += 1000 * v
            if writer is not None:
                writer.abort()
            tm.steps += n
            tm.routes += 1
    return tm


def main(argv: list[str] | None = None) -> None:
    from deepsight.sim.collect import _round_robin
    from deepsight.sim.routes import load_routes

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--routes", default="dev10", help="route set under conf/routes/ (default dev10)")
    ap.add_argument("--n-routes", type=int, default=3, help="routes to drive, one per scenario type first")
    ap.add_argument("--steps", type=int, default=300, help="step cap per route")
    ap.add_argument("--write", action="store_true", help="also time (d): writing the clip")
    ap.add_argument("--repeat", type=int, default=1, help="passes over the routes")
    a = ap.parse_args(argv)
    routes = _round_robin(load_routes(CONF_DIR / "routes" / f"{a.routes}.yaml"))[: a.n_routes]
    cfg = SensorConfig()
    modes = ["a", "b", "c"] + (["d"] if a.write else [])
    print(f"sim benchmark: {len(routes)} routes of {a.routes} "
          f"({', '.join(f'{r.scenario} {r.id}' for r in routes)}), <= {a.steps} steps each, one process")
    print(f"  cameras {cfg.width}x{cfg.height} x {len(cfg.cameras)}, BEV {cfg.bev.size}x{cfg.bev.size} "
          f"at {cfg.bev.meters_per_pixel} m/px")
    run_mode("a", routes[:1], 5, cfg)  # warm-up: imports and first-call costs stay out of the figures
    res = {m: Timing() for m in modes}
    for _ in range(a.repeat):
        for r in routes:  # modes interleaved route by route, so load changes hit all alike
            for m in modes:
                run_mode(m, [r], a.steps, cfg, res[m])
    base = res["a"].steps_per_s
    print(f"\n  {'mode':<30} {'steps':>6} {'steps/s':>9} {'ms/step':>8} {'vs (a)':>7}")
    for m in modes:
        t = res[m]
        print(f"  ({m}) {MODES[m][0]:<26} {t.steps:>6} {t.steps_per_s:>9.1f} {t.loop_ms / t.steps:>8.2f} "
              f"{t.steps_per_s / base:>7.3f}")
    c = res["c"].steps_per_s
    verdict = "meets" if c >= TARGET_STEPS_PER_S else "MISSES"
    print(f"  (c) {verdict} the target of >= {TARGET_STEPS_PER_S:.0f} steps/s per core ({c:.1f})")
    print(f"\n  where the time goes, ms per step:\n  {'mode':<6}" + "".join(f"{k:>9}" for k in COMPONENTS))
    for m in modes:
        t = res[m]
        print(f"  ({m})  " + "".join(f"{t.ms[k] / t.steps:>9.3f}" for k in COMPONENTS))
    t = res["c"]
    print(f"\n  per route reset (not in steps/s): world + expert {t.reset_ms['world'] / t.routes:.1f} ms, "
          f"sensors (ground texture, BEV map) {t.reset_ms['sensors'] / t.routes:.1f} ms")


if __name__ == "__main__":
    main()
