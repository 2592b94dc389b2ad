"""Builders of navigator contexts shared by the navigator tests."""

from __future__ import annotations

import math

import numpy as np

from himemvln.core import direction_word
from himemvln.navigator import CandidateInfo, EpisodeContext, StepContext

API_KEY_ENV = "HIMEMVLN_TEST_NAV_KEY"
API_KEY = "sk-test-7f3a9c-do-not-log"


def candidate(
    cid: int,
    deg: float,
    objects: tuple[tuple[str, float], ...] = (),
    room: str | None = None,
    priority: float | None = None,
    image: np.ndarray | None = None,
    points_back: bool = False,
    text: str = "",
    distance: float = 2.0,
) -> CandidateInfo:
    angle = math.radians(deg) % (2 * math.pi)
    return CandidateInfo(
        id=cid,
        angle=angle,
        distance=distance,
        direction=direction_word(angle),
        text=text,
        objects=objects,
        room=room,
        image=image,
        priority=priority,
        points_back=points_back,
    )


def step_context(
    step: int = 0, candidates: tuple[CandidateInfo, ...] | None = None, **kwargs: object
) -> StepContext:
    if candidates is None:
        candidates = (
            candidate(0, 0, (("door", 2.5),), "hallway", priority=0.2),
            candidate(1, 90, (("sofa", 1.5), ("lamp", 2.0)), "living room", priority=0.9),
            candidate(2, 270, (("bed", 2.0),), "bedroom", priority=0.5),
        )
    kwargs.setdefault("max_steps", 20)
    return StepContext(step=step, candidates=candidates, **kwargs)  # type: ignore[arg-type]


EPISODE = EpisodeContext(
    "ep-1",
    "Turn left and walk past the couch. Stop at the lamp.",
    {"PrimaryDir": "left", "FinalTarget": "lamp", "NavPattern": "turn, pass, stop"},
)
