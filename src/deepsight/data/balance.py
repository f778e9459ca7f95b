"""Sample weights against behaviour cloning's inertia (Codevilla et al., ICCV 2019).

At rest, the recorded data mostly shows waiting (red lights, queues, blocked lanes): on
the embedded world's clips about 85 % of standstill samples hold still and 15 % pull away,
so a cloned policy learns "at 0 m/s, stay at 0 m/s" and never leaves a route start.
`standstill_weights` gives the two kinds of standstill sample the same total weight
(their sum, and every moving sample's weight 1, unchanged), so the policy has to tell
from the scene whether to go; the training loader then draws samples with these weights.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from tqdm import tqdm

from deepsight.data.samples import SampleBuilder, SampleKey


@dataclass
class BalanceStats:
    samples: int
    standstill: int  # speed below `speed`
    go: int  # standstill samples whose label ends beyond `go_m` ahead
    wait: int
    go_weight: float
    wait_weight: float

    def to_dict(self) -> dict:
        return asdict(self)

    def format(self) -> str:
        return (f"standstill balance: {self.standstill} of {self.samples} samples at rest, {self.go} pull away "
                f"(weight {self.go_weight:.2f}), {self.wait} wait (weight {self.wait_weight:.2f})")


def standstill_weights(builder: SampleBuilder, keys: Sequence[SampleKey], speed: float = 0.5,
                       go_m: float = 2.0, progress: bool = True) -> tuple[np.ndarray, BalanceStats]:
    """Per-key weights [len(keys)] (see the module docstring). A class with no sample
    leaves the other's weights at 1 (nothing to balance against)."""
    go = np.zeros(len(keys), bool)
    rest = np.zeros(len(keys), bool)
    for i, k in enumerate(tqdm(keys, desc="standstill balance", unit="sample", disable=not progress,
                               dynamic_ncols=True, mininterval=2.0)):
        v, wp = builder.motion(k)
        rest[i] = v < speed
        go[i] = rest[i] and float(wp[-1, 0]) > go_m
    n_rest, n_go = int(rest.sum()), int(go.sum())
    n_wait = n_rest - n_go
    w_go = w_wait = 1.0
    if n_go and n_wait:
        w_go, w_wait = n_rest / (2 * n_go), n_rest / (2 * n_wait)
    w = np.ones(len(keys))
    w[go] = w_go
    w[rest & ~go] = w_wait
    return w, BalanceStats(len(keys), n_rest, n_go, n_wait, round(w_go, 4), round(w_wait, 4))
