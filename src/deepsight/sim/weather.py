"""Visual "weather": seeded colour and brightness variation of the rendered world.

It only changes how things look (sky, ground, road, markings, overall brightness), never
the physics, so a route's difficulty does not depend on its weather id.
"""

from __future__ import annotations

import numpy as np

from deepsight.sim.state import Weather

# A few named looks (BGR); a weather id picks one and jitters it deterministically.
_LOOKS = [
    dict(sky=(235, 206, 135), ground=(70, 110, 70), road=(80, 80, 80), brightness=1.0),  # clear noon
    dict(sky=(180, 180, 180), ground=(80, 100, 80), road=(90, 90, 90), brightness=0.85),  # cloudy
    dict(sky=(120, 110, 100), ground=(60, 80, 60), road=(60, 60, 65), brightness=0.7),  # wet, dark road
    dict(sky=(120, 170, 230), ground=(70, 100, 110), road=(85, 80, 80), brightness=0.9),  # sunset
    dict(sky=(60, 40, 30), ground=(30, 40, 30), road=(45, 45, 45), brightness=0.55),  # night
]


def make_weather(weather_id: int) -> Weather:
    """The look of weather `weather_id` (same id, same look)."""
    rng = np.random.default_rng(10_007 + int(weather_id))
    look = _LOOKS[int(weather_id) % len(_LOOKS)]

    def jitter(c: tuple[int, int, int]) -> tuple[int, int, int]:
        return tuple(int(np.clip(v + rng.integers(-12, 13), 0, 255)) for v in c)

    return Weather(
        id=int(weather_id),
        sky=jitter(look["sky"]),
        ground=jitter(look["ground"]),
        road=jitter(look["road"]),
        marking=jitter((230, 230, 230)),
        brightness=float(np.clip(look["brightness"] + rng.uniform(-0.05, 0.05), 0.4, 1.2)),
    )
