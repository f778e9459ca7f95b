"""Agents for outside simulators: `bench2drive_agent` runs a trained run in the CARLA
leaderboard-2.0 (Bench2Drive's closed loop). Needs the `carla` client: pip install -e ".[carla]"."""
