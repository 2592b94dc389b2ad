"""``himemvln bench prompt``: prompt size, cacheable prefix and the navigator's own time.

A synthetic 40-step episode is built as plain navigator contexts: 5 candidates a step with
descriptions, objects and Localer priorities drawn from a fixed vocabulary, and Localer and
Globaler texts shaped like the memory layer's (a header, the current place, the last 5
places, one line per candidate, a fixed advice line; two Globaler lines with the last 5
moves). Those texts are windowed, so the prompt must stop growing once the windows are full.

Token counts use MiniLM's uncased WordPiece vocabulary (30,522 pieces) over the messages'
text, without chat-template role tokens: an approximation of a chat model's BPE count, the
same for every step, which is what the growth and prefix-share figures need. The prefix share
is the token count of the longest common prefix of the step-1, step-10 and step-40 prompts
(system text + instruction + schema) over each step's total.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Any

import numpy as np

from himemvln.core.priority import PRIORITY_WORDS

REPORT_STEPS = (1, 10, 40)
TARGET_PREFIX_SHARE = 0.40
TARGET_STEP_MS = 20.0
MAX_GROWTH = 1.10  # tokens at step 40 over step 10: the windows are full by step 10
HISTORY_WINDOW = 5

INSTRUCTION = (
    "Walk out of the room and past the stairs. Walk through the second hallway to the left. "
    "Turn left and walk into the room. Stop in front of the dining room table."
)
SCHEMA = {
    "PrimaryDir": "ahead, then left",
    "FinalTarget": "dining room table",
    "NavPattern": "leave the room, pass the stairs, follow the hallway, turn left, enter the room",
}
OBJECTS = (
    "sofa", "armchair", "coffee table", "dining table", "chair", "bed", "nightstand", "lamp",
    "floor lamp", "painting", "mirror", "window", "door", "doorway", "staircase", "railing",
    "rug", "plant", "bookshelf", "cabinet", "dresser", "tv", "fireplace", "sink", "toilet",
    "bathtub", "shower", "counter", "stove", "refrigerator", "oven", "microwave", "stool",
    "desk", "clock", "vase", "curtain", "picture frame", "column", "archway",
)  # fmt: skip
ROOMS = ("hallway", "bedroom", "living room", "kitchen", "dining room", "bathroom", "office")
DIRECTIONS = (
    "front",
    "front-left",
    "left",
    "back-left",
    "back",
    "back-right",
    "right",
    "front-right",
)


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "prompt",
        help="navigator prompt tokens at steps 1/10/40, cacheable prefix share, time per step",
        description="Prompt tokens at decision steps 1, 10 and 40 (must not grow once the "
        "memory windows are full), the share of the prompt that is an identical prefix across "
        f"steps (target >= {TARGET_PREFIX_SHARE:.0%}), and the navigator's own time per step "
        f"without the LLM (target <= {TARGET_STEP_MS:.0f} ms).",
    )
    parser.add_argument("--steps", type=int, default=40, help="episode length (default 40)")
    parser.add_argument("--repeats", type=int, default=3, help="timed passes over the episode")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--similarity",
        choices=("minilm", "lexical"),
        default="minilm",
        help="HeuristicNavigator text similarity (default minilm)",
    )
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.set_defaults(func=run)


# --------------------------------------------------------------------------- synthetic episode


def _localer_text(rng: np.random.Generator, step: int, places: list[int], cands: list[Any]) -> str:
    recent = " -> ".join(str(p) for p in places[-HISTORY_WINDOW:])
    lines = [
        f"Visual memory: {len(set(places))} places explored in {step + 1} steps, "
        f"{len(places) - len(set(places))} revisits so far.",
        f"Current place: {places[-1]}, new (not seen before).",
        f"Last {min(len(places), HISTORY_WINDOW)} places: {recent}.",
    ]
    for c in cands:
        seen = (
            f"closest place {int(rng.integers(0, max(1, step)))} "
            f"(similarity {rng.uniform(0.3, 0.9):.2f})"
        )
        lines.append(
            f"Candidate {c.id}: {c.priority_word} priority (novelty {c.novelty:.2f}; {seen})."
        )
    lines.append(
        "Prefer high-priority candidates (unexplored directions) and avoid low-priority "
        "ones (places already visited several times), but never at the cost of "
        "violating the instruction."
    )
    return "\n".join(lines)


def _globaler_text(moves: list[str], came_from: str | None, back: int | None) -> str:
    came = (
        "none yet: this is the start"
        if came_from is None
        else came_from + (f"; candidate {back} leads back" if back is not None else "")
    )
    first = (
        f"Review the direction you came from ({came}), and check whether the current "
        "direction aligns with the global state."
    )
    recent = ", ".join(moves[-HISTORY_WINDOW:]) or "none"
    second = (
        f"Origin: {2.0 + 0.7 * len(moves):.1f} m away, back-left. "
        f"Last {min(len(moves), HISTORY_WINDOW)} moves: {recent}."
    )
    return first + "\n" + second


def synthetic_episode(num_steps: int, seed: int = 0) -> list[Any]:
    """Deterministic StepContexts of a plausible episode (see the module docstring)."""
    from himemvln.core import direction_word
    from himemvln.navigator import CandidateInfo, StepContext

    rng = np.random.default_rng(seed)
    steps: list[Any] = []
    places: list[int] = []
    moves: list[str] = []
    came_from: str | None = None
    for k in range(num_steps):
        places.append(int(rng.integers(0, k + 1)) if k and rng.random() < 0.2 else k)
        angles = np.sort(rng.choice(12, size=5, replace=False)) * (np.pi / 6)
        image = rng.integers(0, 255, size=(224, 224, 3), dtype=np.uint8)
        cands = []
        back = int(rng.integers(0, 5)) if k else None
        for i, angle in enumerate(angles):
            objs = tuple(
                (str(o), round(float(rng.uniform(0.5, 4.0)), 1))
                for o in rng.choice(OBJECTS, size=int(rng.integers(2, 6)), replace=False)
            )
            room = str(rng.choice(ROOMS))
            word = str(rng.choice(PRIORITY_WORDS))
            text = f"a {room} with a {objs[0][0]}" + (
                f" and a {objs[1][0]}" if len(objs) > 1 else ""
            )
            cands.append(
                CandidateInfo(
                    id=i,
                    angle=float(angle),
                    distance=round(float(rng.uniform(0.75, 3.0)), 2),
                    direction=direction_word(float(angle)),
                    text=text,
                    objects=objs,
                    room=room,
                    image=image,
                    novelty=round(float(rng.uniform()), 2),
                    priority={"high": 0.9, "normal": 0.5, "low": 0.1}[word],
                    priority_word=word,
                    points_back=i == back,
                )
            )
        steps.append(
            StepContext(
                step=k,
                candidates=tuple(cands),
                max_steps=num_steps,
                localer_text=_localer_text(rng, k, places, cands),
                globaler_text=_globaler_text(moves, came_from, back),
                last_moves=tuple(moves[-HISTORY_WINDOW:]),
                came_from=came_from,
                consistency={c.id: round(float(rng.uniform()), 2) for c in cands},
                current_room=str(rng.choice(ROOMS)),
                visible_objects=tuple(
                    (str(o), round(float(rng.uniform(0.5, 5.0)), 1))
                    for o in rng.choice(OBJECTS, size=6, replace=False)
                ),
            )
        )
        chosen = cands[int(rng.integers(0, 5))]
        moves.append(f"{chosen.direction} {chosen.distance:.2f} m")
        came_from = DIRECTIONS[(DIRECTIONS.index(chosen.direction) + 4) % 8]
    return steps


# --------------------------------------------------------------------------- measurements


def _common_prefix(texts: list[str]) -> str:
    return os.path.commonprefix(texts)


def measure_prompt(num_steps: int = 40, seed: int = 0) -> dict[str, Any]:
    """Token counts at the report steps and the identical-prefix share."""
    from himemvln.navigator import EpisodeContext
    from himemvln.navigator.prompting import PromptBuilder, prompt_text
    from himemvln.navigator.text_similarity import WordPieceTokenizer, model_dir

    tokenizer = WordPieceTokenizer(model_dir() / "vocab.txt")
    steps = synthetic_episode(num_steps, seed)
    ctx = EpisodeContext("bench", INSTRUCTION, SCHEMA)
    builder = PromptBuilder(vision=False)
    report = [s for s in REPORT_STEPS if s <= num_steps]
    texts = {s: prompt_text(builder.messages(ctx, steps[s - 1])) for s in report}
    prefix = _common_prefix(list(texts.values()))
    prefix_tokens = tokenizer.count(prefix)
    tokens = {s: tokenizer.count(t) for s, t in texts.items()}
    growth = tokens[report[-1]] / tokens[report[1]] if len(report) > 1 else 1.0
    return {
        "tokenizer": "MiniLM WordPiece (uncased, 30,522 pieces), message text only",
        "tokens": {str(s): n for s, n in tokens.items()},
        "prefix_tokens": prefix_tokens,
        "prefix_share_min": min(prefix_tokens / n for n in tokens.values()),
        "growth_last_over_10": growth,
        "bounded": growth <= MAX_GROWTH,
    }


def _time_ms(fn: Any, items: list[Any], repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        for item in items:
            t0 = time.perf_counter()
            fn(item)
            times.append((time.perf_counter() - t0) * 1000.0)
    return times


def _summary(times: list[float]) -> dict[str, float]:
    times = sorted(times)
    return {"median_ms": statistics.median(times), "p95_ms": times[int(0.95 * (len(times) - 1))]}


def measure_time(
    num_steps: int = 40, seed: int = 0, repeats: int = 3, similarity: str = "minilm"
) -> dict[str, Any]:
    """Milliseconds per step: HeuristicNavigator.decide, prompt build (text/vision), parsing."""
    from himemvln.navigator import EpisodeContext, HeuristicNavigator
    from himemvln.navigator.parsing import parse_answer
    from himemvln.navigator.prompting import PromptBuilder

    steps = synthetic_episode(num_steps, seed)
    ctx = EpisodeContext("bench", INSTRUCTION, SCHEMA)
    nav = HeuristicNavigator(similarity)
    nav.reset(ctx)
    t0 = time.perf_counter()
    for s in steps:  # first pass: loads MiniLM and fills the embedding cache
        nav.decide(s)
    cold_s = time.perf_counter() - t0

    def decide(s: Any) -> None:
        if s.step == 0:
            nav.reset(ctx)
        nav.decide(s)

    text_builder, vision_builder = PromptBuilder(vision=False), PromptBuilder(vision=True)
    answer = (
        '{"subgoals": ["leave the room", "pass the stairs", "turn left"], '
        '"current_subgoal": 1, "progress": 0.3, "thought": "The stairs are ahead.", '
        '"decision": 2}'
    )
    return {
        "heuristic_decide": _summary(_time_ms(decide, steps, repeats)),
        "heuristic_first_pass_s": cold_s,
        "llm_prompt_build_text": _summary(
            _time_ms(lambda s: text_builder.messages(ctx, s), steps, repeats)
        ),
        "llm_prompt_build_vision_5_jpeg": _summary(
            _time_ms(lambda s: vision_builder.messages(ctx, s), steps, repeats)
        ),
        "llm_parse": _summary(
            _time_ms(lambda s: parse_answer(answer, s.candidate_ids), steps, repeats)
        ),
        "similarity": similarity,
    }


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from himemvln.bench.output import print_json
    from himemvln.errors import ConfigError

    if args.steps < max(REPORT_STEPS[:2]) or args.repeats < 1:
        raise ConfigError("bench prompt: --steps must be >= 10 and --repeats >= 1")
    console = Console(stderr=True)
    with console.status("prompt sizes"):
        prompt = measure_prompt(args.steps, args.seed)
    with console.status("navigator time per step (loads MiniLM)"):
        timing = measure_time(args.steps, args.seed, args.repeats, args.similarity)
    worst_ms = max(
        timing["heuristic_decide"]["median_ms"],
        timing["llm_prompt_build_text"]["median_ms"] + timing["llm_parse"]["median_ms"],
    )
    result = {
        "bench": "prompt",
        "steps": args.steps,
        "prompt": prompt,
        "time": timing,
        "targets": {
            "prefix_share": TARGET_PREFIX_SHARE,
            "step_ms": TARGET_STEP_MS,
            "max_growth_last_over_10": MAX_GROWTH,
        },
        "meets_targets": {
            "prefix_share": prompt["prefix_share_min"] >= TARGET_PREFIX_SHARE,
            "step_ms": worst_ms <= TARGET_STEP_MS,
            "bounded": prompt["bounded"],
        },
    }
    if args.json:
        print_json(result)
        return 0
    _print_tables(result)
    return 0


def _print_tables(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    p, t, ok = result["prompt"], result["time"], result["meets_targets"]
    yes = {True: "yes", False: "NO"}
    table = Table(title=f"Navigator prompt ({p['tokenizer']})")
    for col in ("figure", "value", "target", "ok"):
        table.add_column(col, justify="right")
    for step, n in p["tokens"].items():
        table.add_row(f"prompt tokens, step {step}", str(n), "", "")
    table.add_row(
        "growth step 40 / step 10",
        f"{p['growth_last_over_10']:.3f}",
        f"<= {MAX_GROWTH:.2f}",
        yes[ok["bounded"]],
    )
    table.add_row("identical prefix tokens", str(p["prefix_tokens"]), "", "")
    table.add_row(
        "identical prefix share (min)",
        f"{p['prefix_share_min']:.1%}",
        f">= {TARGET_PREFIX_SHARE:.0%}",
        yes[ok["prefix_share"]],
    )
    for key, label in (
        ("heuristic_decide", "HeuristicNavigator.decide"),
        ("llm_prompt_build_text", "LLM prompt build (text)"),
        ("llm_prompt_build_vision_5_jpeg", "LLM prompt build (vision, 5 JPEG)"),
        ("llm_parse", "LLM answer parse"),
    ):
        row = t[key]
        timed = key in ("heuristic_decide", "llm_prompt_build_text")
        table.add_row(
            f"{label}, median / p95 ms",
            f"{row['median_ms']:.2f} / {row['p95_ms']:.2f}",
            f"<= {TARGET_STEP_MS:.0f}" if timed else "",
            yes[row["median_ms"] <= TARGET_STEP_MS] if timed else "",
        )
    table.add_row(
        "HeuristicNavigator first pass (loads MiniLM), s",
        f"{t['heuristic_first_pass_s']:.2f}",
        "",
        "",
    )
    Console().print(table)
