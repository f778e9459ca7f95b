"""Golden figures: refactors keep behaviour exactly (same seed, same drive, same record).

The fingerprints in tests/golden/drives.json were recorded before code moved; a change
that alters any of them changes what the world does or how it is scored. Regenerate
only for an intended behaviour change, and say so in the commit:

    python -m tests.test_golden --write
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

from deepsight.evaluate import drive
from deepsight.sim.agents import ConstantSpeedAgent, ExpertAgent
from deepsight.sim.routes import load_routes
from deepsight.sim.world import World
from tests.conftest import ROOT

GOLDEN = Path(__file__).parent / "golden" / "drives.json"
AGENTS = {"expert": ExpertAgent, "constant_speed": ConstantSpeedAgent}
ROUTES = ("HardBreakRoute", "ParkedObstacleTwoWays", "SignalizedJunctionLeftTurn")
MAX_STEPS = 400


def fingerprints() -> dict[str, dict]:
    routes = {r.scenario: r for r in load_routes(ROOT / "conf" / "routes" / "dev10.yaml")}
    out = {}
    for name, agent in AGENTS.items():
        for scenario in ROUTES:
            record, steps, trace = drive(agent(), routes[scenario], World(), max_steps=MAX_STEPS)
            out[f"{name}/{scenario}"] = {
                "steps": steps, "status": record["status"],
                "score_composed": record["scores"]["score_composed"],
                "infractions": {k: len(v) for k, v in record["infractions"].items() if v},
                "trace_sha256": hashlib.sha256(json.dumps(trace, sort_keys=True).encode()).hexdigest()}
    return out


def test_drives_match_the_golden_fingerprints():
    assert GOLDEN.is_file(), f"{GOLDEN} is missing: python -m tests.test_golden --write"
    want = json.loads(GOLDEN.read_text())
    got = fingerprints()
    assert set(got) == set(want)
    for key in want:
        assert got[key] == want[key], key


if __name__ == "__main__" and "--write" in sys.argv:
    GOLDEN.write_text(json.dumps(fingerprints(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")
