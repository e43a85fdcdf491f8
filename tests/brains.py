"""A small harness for brain tests: brains at given positions, frames passed by hand."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from firmware_py.search import BrainConfig, BrainInput, SearchParams, SignalModel, make_brain
from protocol.acoustic import FrameKeys
from protocol.mission_key import default_key

KEY = default_key()
KEYS = FrameKeys(KEY)  # epoch 0, as a brain's until its host sets one
PAPER_SIGNAL = SignalModel(
    i_max=100.0, i_min=0.0, dis_min_m=1.0, dis_max_m=30.0, notice=3.4, lock=50.0
)


def config(robot_id, roster, **params) -> BrainConfig:
    return BrainConfig(
        robot_id=robot_id,
        roster=tuple(roster),
        world_size_m=(100.0, 100.0, 100.0),
        signal=PAPER_SIGNAL,
        key=KEY,
        params=SearchParams(**params),
        seed=1,
    )


class Net:
    """Brains that hear each other's frames one step later, unless ``drop`` says not."""

    def __init__(self, positions: dict[int, tuple[float, float, float]], method="iabc", **params):
        ids = sorted(positions)
        self.brains = {i: make_brain(method, config(i, ids, **params)) for i in ids}
        self.pos = {i: np.array(p, dtype=float) for i, p in positions.items()}
        self.inbox: dict[int, list[bytes]] = {i: [] for i in ids}
        self.sent: list[tuple[float, int, object]] = []  # (t, src, decoded message)
        self.t = 0.0

    def step(
        self,
        intensity: dict[int, float] | None = None,
        drop: Callable[[int, int, object], bool] = lambda src, dst, msg: False,
        dt: float = 0.5,
        duplicate: bool = False,
    ) -> None:
        intensity = intensity or {}
        outboxes = {}
        for i, b in self.brains.items():
            out = b.step(
                BrainInput(
                    t=self.t,
                    position=self.pos[i].copy(),
                    yaw_rad=0.0,
                    intensity=intensity.get(i, 0.0),
                    sonar=None,
                    sonar_max_m=10.0,
                    frames=tuple(self.inbox[i]),
                )
            )
            outboxes[i] = out.frames
        self.inbox = {i: [] for i in self.brains}
        for src, frames in outboxes.items():
            for f in frames:
                msg = KEYS.decode(f, self.t)
                self.sent.append((self.t, src, msg))
                for dst in self.brains:
                    if dst != src and not drop(src, dst, msg):
                        self.inbox[dst].extend([f, f] if duplicate else [f])
        self.t += dt

    def run(self, seconds: float, **kw) -> None:
        for _ in range(int(seconds / kw.get("dt", 0.5))):
            self.step(**kw)

    def of_type(self, cls) -> list[tuple[float, int, object]]:
        return [e for e in self.sent if isinstance(e[2], cls)]
