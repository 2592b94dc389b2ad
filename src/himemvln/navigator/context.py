"""Plain-text renderings of the navigator's contexts, shared by the prompt and the records.

Everything here is deterministic (fixed number formats, fixed order) because the prompt's
episode part must be byte-identical across steps for the server's prefix cache, and because
records are compared across runs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from himemvln.navigator.base import CandidateInfo, EpisodeContext, StepContext

MAX_OBJECTS_PER_CANDIDATE = 6  # keeps a candidate line short; perception sorts by distance
MAX_VISIBLE_OBJECTS = 8


def format_objects(objects: Sequence[tuple[str, float]], limit: int) -> str:
    """``sofa 1.2 m, lamp 2.5 m`` for the nearest ``limit`` objects."""
    items = sorted(objects, key=lambda o: (o[1], o[0]))[:limit]
    return ", ".join(f"{label} {dist:.1f} m" for label, dist in items)


def format_schema(schema: Mapping[str, str] | None) -> str:
    if not schema:
        return "(none)"
    return "\n".join(f"- {key}: {value}" for key, value in schema.items())


def format_episode(ctx: EpisodeContext) -> dict[str, str]:
    """Template fields of the episode block."""
    return {"instruction": " ".join(ctx.instruction.split()), "schema": format_schema(ctx.schema)}


def format_candidate(
    c: CandidateInfo,
    consistency: float | None,
    image_index: int | None,
    with_localer: bool = True,
) -> str:
    """One candidate line: perception's ``[2] left 90°, 1.75 m: kitchen; fridge 1.2 m ahead``
    when it has one, else ``[2] left, 1.75 m: objects: ... room: ...``; then ``memory: ...``.

    ``with_localer=False`` leaves out novelty and priority when the Localer's own text (which
    already gives them per candidate) is in the prompt, so they are not paid for twice.
    """
    text = c.text.strip().rstrip(".") if c.text else ""
    body: list[str] = []
    own_line = text.startswith(f"[{c.id}]")
    if own_line:
        # perception's own line already names the id, direction, degrees, distance, room and
        # nearest objects: repeating them cost ~40 % of the candidate block
        head = text
    else:
        head = f"[{c.id}] {c.direction}, {c.distance:.2f} m"
        if text:
            body.append(text)
        if c.objects:
            body.append("objects: " + format_objects(c.objects, MAX_OBJECTS_PER_CANDIDATE))
        if c.room:
            body.append(f"room: {c.room}")
    memory = []
    if with_localer and c.novelty is not None and math.isfinite(c.novelty):
        memory.append(f"novelty {c.novelty:.2f}")
    if with_localer and (c.priority_word or c.priority is not None):
        num = f"({c.priority:.2f})" if c.priority is not None else None
        memory.append("priority " + " ".join(p for p in (c.priority_word, num) if p))
    if consistency is not None:
        memory.append(f"schema consistency {consistency:.2f}")
    if c.points_back:
        memory.append("leads back where you came from")
    if memory:
        body.append("memory: " + ", ".join(memory))
    if image_index is not None:
        body.append(f"view image {image_index}")
    if not body:
        return head
    return head + (". " if own_line else ": ") + ". ".join(body)


def format_here(step: StepContext) -> str:
    room = step.current_room or "unknown room"
    if step.visible_objects:
        return f"{room}; around you: {format_objects(step.visible_objects, MAX_VISIBLE_OBJECTS)}"
    return room


def format_step(step: StepContext, with_images: bool) -> dict[str, str]:
    """Template fields of the per-step block."""
    lines = []
    image_index = 0
    for c in step.candidates:
        index = None
        if with_images and c.image is not None:
            image_index += 1
            index = image_index
        cons = step.consistency.get(c.id) if step.consistency else None
        lines.append(format_candidate(c, cons, index, with_localer=not step.localer_text))
    return {
        "step_number": str(step.step + 1),
        "max_steps": str(step.max_steps),
        "here": format_here(step),
        "localer": (step.localer_text or "(off)").strip(),
        "globaler": (step.globaler_text or "(off)").strip(),
        "moves": _moves_block(step),
        "candidates": "\n".join(lines) if lines else "(no candidates: you can only STOP)",
        "ids": "[" + ", ".join(str(i) for i in step.candidate_ids) + "]",
    }


def _moves_block(step: StepContext) -> str:
    """Recent moves and the way back, when the caller gives them outside the Globaler text
    (the agent does not: the Globaler's lines already carry both, and saying it twice costs
    tokens every step)."""
    lines = []
    if step.last_moves:
        lines.append("Your last moves: " + "; ".join(step.last_moves))
    if step.came_from:
        lines.append(f"You came from: {step.came_from}")
    return "\n".join(lines) + ("\n" if lines else "")
