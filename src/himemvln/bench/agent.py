"""``himemvln bench agent``: the whole agent on a real house walk — prompt size and own time.

The agent (depth waypoints, EfficientNet-Lite encoder, simulator-label tagger, Localer,
Globaler, heuristic navigator) walks 40 decision steps of a house-val episode in the house
simulator without stopping (a STOP is replaced by the highest-priority candidate, so the
memory fills up as in a long episode). Every step's real navigator context is kept, and the
LLM navigator's prompt is built from it, so the token counts are those a model would get.

Figures: prompt tokens at decision steps 1, 10 and 40 (they must not grow past the memory
windows), the share of the prompt that is an identical prefix across those steps (target
>= 40 %), and the agent's own time per step excluding the encoder and the LLM (target
<= 20 ms).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
from typing import Any

from himemvln.navigator.base import Decision, EpisodeContext, StepContext, fallback_choice

REPORT_STEPS = (1, 10, 40)
TARGET_PREFIX_SHARE = 0.40
TARGET_AGENT_MS = 20.0


def register(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "agent",
        help="the full agent on a 40-step house walk: prompt tokens, prefix share, own time",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--split", default="house-val")
    p.add_argument("--episode", type=int, default=0, help="index of the episode in the split")
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


class _Recorder:
    """Wraps a navigator: keeps every StepContext and never stops (a long walk)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.name = inner.name
        self.contexts: list[StepContext] = []
        self.episode: EpisodeContext | None = None

    @property
    def llm(self) -> Any:
        return self.inner.llm

    def reset(self, ctx: EpisodeContext) -> None:
        self.episode = ctx
        self.contexts.clear()
        self.inner.reset(ctx)

    def decide(self, step: StepContext) -> Decision:
        self.contexts.append(step)
        decision = self.inner.decide(step)
        if decision.choice is None and step.candidates:
            return Decision(fallback_choice(step), decision.reasoning, decision.record)
        return decision


def measure(split: str, episode_index: int, steps: int) -> dict[str, Any]:
    from himemvln.eval.config import load_config
    from himemvln.eval.episode_loop import run_episode
    from himemvln.eval.factory import build_agent, build_env, resolve_dataset
    from himemvln.navigator.prompting import PromptBuilder, prompt_text
    from himemvln.navigator.text_similarity import WordPieceTokenizer, model_dir

    config = load_config(None, [f"run.split={split}", f"env.max_decision_steps={steps + 1}"])
    dataset = resolve_dataset(config.run)
    env = build_env(config, dataset)
    agent = build_agent(config)
    recorder = _Recorder(agent.navigator)
    agent.navigator = recorder
    episode = dataset.episodes[episode_index]
    outcome = run_episode(env, agent, episode, seed=0)
    if outcome.error:
        raise RuntimeError(outcome.error["traceback"])
    assert outcome.log is not None
    step_logs = outcome.log.steps
    # the agent's own time: everything in act() but the encoder (and no LLM is called)
    own_ms = [1000 * sum(v for k, v in s.timings.items() if k != "encode_s") for s in step_logs]
    stage_ms = {
        key: statistics.median(1000 * s.timings[key] for s in step_logs)
        for key in step_logs[0].timings
    }
    tokenizer = WordPieceTokenizer(model_dir() / "vocab.txt")
    builder = PromptBuilder(vision=False)
    assert recorder.episode is not None
    report = [s for s in REPORT_STEPS if s <= len(recorder.contexts)]
    texts = {
        s: prompt_text(builder.messages(recorder.episode, recorder.contexts[s - 1])) for s in report
    }
    prefix_tokens = tokenizer.count(os.path.commonprefix(list(texts.values())))
    tokens = {s: tokenizer.count(t) for s, t in texts.items()}
    env.close()
    return {
        "episode": episode.episode_id,
        "decision_steps": len(step_logs),
        "localer_nodes": localer.graph["num_nodes"] if (localer := outcome.log.localer) else None,
        "prompt_tokens": {str(s): n for s, n in tokens.items()},
        "prefix_tokens": prefix_tokens,
        "prefix_share_min": min(prefix_tokens / n for n in tokens.values()),
        "agent_ms_excluding_encoder": {
            "median": statistics.median(own_ms),
            "p95": sorted(own_ms)[int(0.95 * (len(own_ms) - 1))],
        },
        "stage_median_ms": stage_ms,
        "tokenizer": "MiniLM WordPiece, message text only (as bench prompt)",
    }


def run(args: argparse.Namespace) -> int:
    result = measure(args.split, args.episode, args.steps)
    result["targets"] = {"prefix_share_min": TARGET_PREFIX_SHARE, "agent_ms": TARGET_AGENT_MS}
    result["meets_targets"] = {
        "prefix_share_min": result["prefix_share_min"] >= TARGET_PREFIX_SHARE,
        "agent_ms": result["agent_ms_excluding_encoder"]["median"] <= TARGET_AGENT_MS,
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"agent on {args.split} episode {result['episode']}, "
        f"{result['decision_steps']} steps, {result['localer_nodes']} Localer nodes"
    )
    for col in ("figure", "value", "target"):
        table.add_column(col)
    for step, n in result["prompt_tokens"].items():
        table.add_row(f"prompt tokens at step {step}", str(n), "bounded")
    table.add_row(
        "identical prefix (min share)",
        f"{result['prefix_share_min']:.1%}",
        f">= {TARGET_PREFIX_SHARE:.0%}",
    )
    own = result["agent_ms_excluding_encoder"]
    table.add_row(
        "agent ms/step w/o encoder (median, p95)",
        f"{own['median']:.1f}, {own['p95']:.1f}",
        f"<= {TARGET_AGENT_MS:.0f}",
    )
    for key, ms in result["stage_median_ms"].items():
        table.add_row(f"  {key.removesuffix('_s')} (median ms)", f"{ms:.1f}", "")
    Console().print(table)
    return 0
