"""``check_env``: the conformance test every ``NavEnv`` adapter must pass.

Modelled on Gymnasium's ``utils/env_checker.py``: it drives the env through a few scripted
episodes and raises :class:`himemvln.errors.EnvError` naming the first broken promise:

- types: ``reset`` returns an ``Observation`` whose panorama has the documented shapes and
  dtypes (rgb uint8 [12, H, W, 3], depth float32 [12, H, W] in [0, max_depth], semantic int32
  with every id in the label table), ``step`` returns a ``StepResult``;
- determinism: the same episode, seed and actions give the same observations (bytes) and the
  same trajectory;
- STOP ends the episode (``stopped``, not ``truncated``), and a step after the end raises;
- the decision-step limit truncates at exactly ``max_decision_steps``;
- the trajectory record is consistent: one geodesic distance per position, the start first,
  sub-steps no longer than a forward step, decision indices monotone and one per step.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

import numpy as np

from himemvln.core import (
    FORWARD_STEP,
    NUM_VIEWS,
    Episode,
    MoveTo,
    Observation,
    Panorama,
    Pose,
    StepResult,
    Stop,
    TrajectoryRecord,
)
from himemvln.envs.base import NavEnv
from himemvln.errors import EnvError, HiMemVLNError


def _fail(what: str) -> EnvError:
    return EnvError(f"check_env: {what}")


def _check(cond: bool, what: str) -> None:
    if not cond:
        raise _fail(what)


def check_panorama(pano: Panorama, *, where: str = "panorama") -> None:
    """Shapes, dtypes and value ranges of one panorama."""
    _check(isinstance(pano, Panorama), f"{where} is {type(pano).__name__}, not Panorama")
    rgb, depth = pano.rgb, pano.depth
    _check(
        rgb.dtype == np.uint8 and rgb.ndim == 4 and rgb.shape[0] == NUM_VIEWS and rgb.shape[3] == 3,
        f"{where}.rgb must be uint8 [12, H, W, 3], got {rgb.dtype} {rgb.shape}",
    )
    _check(
        depth.dtype == np.float32 and depth.ndim == 3 and depth.shape[0] == NUM_VIEWS,
        f"{where}.depth must be float32 [12, H, W], got {depth.dtype} {depth.shape}",
    )
    _check(bool(np.isfinite(depth).all()), f"{where}.depth has non-finite values")
    _check(
        float(depth.min()) >= 0.0 and float(depth.max()) <= pano.max_depth + 1e-4,
        f"{where}.depth must lie in [0, {pano.max_depth}], got "
        f"[{float(depth.min())}, {float(depth.max())}]",
    )
    if pano.semantic is not None:
        sem = pano.semantic
        _check(
            sem.dtype == np.int32 and sem.ndim == 3 and sem.shape[0] == NUM_VIEWS,
            f"{where}.semantic must be int32 [12, H, W], got {sem.dtype} {sem.shape}",
        )
        missing = set(np.unique(sem).tolist()) - set(pano.labels)
        _check(not missing, f"{where}.semantic has ids without a label: {sorted(missing)[:10]}")


def _check_observation(obs: object, episode: Episode, step: int, where: str) -> Observation:
    _check(isinstance(obs, Observation), f"{where} returned {type(obs).__name__}, not Observation")
    assert isinstance(obs, Observation)
    check_panorama(obs.panorama, where=f"{where}.panorama")
    _check(
        isinstance(obs.instruction, str) and obs.instruction == episode.instruction.text,
        f"{where}.instruction must be the episode's instruction text",
    )
    _check(isinstance(obs.pose, Pose), f"{where}.pose is {type(obs.pose).__name__}, not Pose")
    _check(
        len(obs.pose.position) == 3
        and all(math.isfinite(v) for v in obs.pose.position)
        and math.isfinite(obs.pose.heading),
        f"{where}.pose must be finite, got {obs.pose}",
    )
    _check(obs.step == step, f"{where}.step is {obs.step}, expected {step}")
    return obs


def _check_result(res: object, episode: Episode, step: int, where: str) -> StepResult:
    _check(isinstance(res, StepResult), f"{where} returned {type(res).__name__}, not StepResult")
    assert isinstance(res, StepResult)
    _check_observation(res.observation, episode, step, f"{where}.observation")
    _check(
        isinstance(res.stopped, bool)
        and isinstance(res.truncated, bool)
        and isinstance(res.collided, bool),
        f"{where}: stopped/truncated/collided must be bool",
    )
    _check(
        isinstance(res.forward_steps_taken, int) and res.forward_steps_taken >= 0,
        f"{where}.forward_steps_taken must be an int >= 0",
    )
    return res


def check_trajectory(
    rec: TrajectoryRecord, episode: Episode, *, forward_step: float = FORWARD_STEP
) -> None:
    """The record's internal consistency and its agreement with the episode."""
    _check(isinstance(rec, TrajectoryRecord), "trajectory() must return a TrajectoryRecord")
    _check(
        rec.episode_id == episode.episode_id,
        f"trajectory episode_id {rec.episode_id!r} != episode {episode.episode_id!r}",
    )
    _check(
        len(rec.positions) == len(rec.geodesic_distances),
        "one geodesic distance per recorded position",
    )
    start = episode.start_position
    _check(
        math.dist((rec.positions[0][0], rec.positions[0][2]), (start[0], start[2])) < 1e-3,
        f"the first recorded position {rec.positions[0]} is not the start {start}",
    )
    for i, d in enumerate(rec.geodesic_distances):
        _check(
            math.isfinite(d) and d >= 0,
            f"geodesic_distances[{i}] = {d} is not a finite distance >= 0",
        )
    for i in range(1, len(rec.positions)):
        a, b = rec.positions[i - 1], rec.positions[i]
        step = math.dist((a[0], a[2]), (b[0], b[2]))
        _check(
            step <= forward_step + 1e-4,
            f"positions[{i - 1}] -> [{i}] moved {step:.3f} m, "
            f"more than one forward step ({forward_step} m)",
        )
    di = rec.decision_indices
    _check(
        len(di) == rec.steps + 1 and (not di or di[0] == 0),
        f"decision_indices must start at 0 and have steps + 1 = {rec.steps + 1} entries, "
        f"got {list(di)}",
    )
    _check(
        all(b >= a for a, b in zip(di[:-1], di[1:], strict=True)),
        f"decision_indices must not decrease, got {list(di)}",
    )
    _check(
        not di or di[-1] == len(rec.positions) - 1,
        "the last decision index must point at the last position",
    )
    _check(
        not rec.headings or len(rec.headings) == rec.steps,
        f"headings: one per decision step ({rec.steps}), got {len(rec.headings)}",
    )
    _check(rec.collisions >= 0, "collisions must be >= 0")
    _check(not (rec.stopped and rec.truncated), "a trajectory cannot be stopped and truncated")


def _script(seed: int, n: int) -> list[MoveTo]:
    rng = random.Random(seed)
    return [
        MoveTo(rng.random() * 2 * math.pi, 0.25 * (1 + int(rng.random() * 8))) for _ in range(n)
    ]


def _run(
    env: NavEnv, episode: Episode, seed: int, actions: Sequence[MoveTo], stop: bool
) -> tuple[list[Observation], TrajectoryRecord, list[StepResult]]:
    obs = _check_observation(env.reset(episode, seed=seed), episode, 0, "reset")
    seen, results = [obs], []
    for k, action in enumerate(actions):
        res = _check_result(env.step(action), episode, k + 1, f"step {k + 1}")
        results.append(res)
        seen.append(res.observation)
        _check(not res.stopped, f"step {k + 1}: a MoveTo must not report stopped")
        if res.truncated:
            break
        _check(
            res.forward_steps_taken <= action.forward_steps,
            f"step {k + 1}: took {res.forward_steps_taken} sub-steps, the move allows "
            f"{action.forward_steps}",
        )
    if stop and not (results and results[-1].done):
        res = _check_result(env.step(Stop()), episode, len(results) + 1, "STOP")
        results.append(res)
        seen.append(res.observation)
    return seen, env.trajectory(), results


def _same_pano(a: Panorama, b: Panorama) -> bool:
    same = a.rgb.tobytes() == b.rgb.tobytes() and a.depth.tobytes() == b.depth.tobytes()
    if a.semantic is not None or b.semantic is not None:
        same = (
            same
            and a.semantic is not None
            and b.semantic is not None
            and a.semantic.tobytes() == b.semantic.tobytes()
        )
    return same


def check_env(env: NavEnv, episode: Episode, *, seed: int = 0, moves: int = 3) -> None:
    """Drive ``env`` through ``episode`` and raise EnvError at the first broken promise."""
    _check(isinstance(env, NavEnv), f"{type(env).__name__} does not implement NavEnv")
    limit = env.max_decision_steps
    _check(
        isinstance(limit, int) and limit >= 1,
        f"max_decision_steps must be an int >= 1, got {limit!r}",
    )
    actions = _script(seed, min(moves, max(limit - 1, 0)))

    # 1. types, STOP, and the record
    seen, rec, results = _run(env, episode, seed, actions, stop=True)
    final = results[-1] if results else None
    if final is not None and len(actions) < limit:
        _check(
            final.stopped and not final.truncated,
            "STOP must end the episode with stopped=True, truncated=False",
        )
        _check(rec.stopped and not rec.truncated, "after STOP the record must say stopped")
        _check(
            rec.steps == len(actions) + 1,
            f"record steps {rec.steps} != moves + STOP ({len(actions) + 1})",
        )
    forward_step = float(getattr(getattr(env, "config", None), "forward_step", FORWARD_STEP))
    check_trajectory(rec, episode, forward_step=forward_step)
    try:
        env.step(Stop())
    except HiMemVLNError:
        pass
    else:
        raise _fail("a step after the episode ended must raise (an error of himemvln.errors)")

    # 2. determinism under the same seed
    seen2, rec2, _ = _run(env, episode, seed, actions, stop=True)
    _check(len(seen) == len(seen2), "the same actions gave a different number of observations")
    for k, (a, b) in enumerate(zip(seen, seen2, strict=True)):
        _check(
            _same_pano(a.panorama, b.panorama),
            f"not deterministic: observation {k} differs between two runs with seed {seed}",
        )
        _check(a.pose == b.pose, f"not deterministic: pose {k} differs ({a.pose} vs {b.pose})")
    _check(rec.to_json() == rec2.to_json(), "not deterministic: the trajectory records differ")

    # 3. the decision-step limit truncates
    obs = env.reset(episode, seed=seed)
    _check_observation(obs, episode, 0, "reset")
    rng = random.Random(seed + 1)
    for k in range(1, limit + 1):
        res = env.step(MoveTo(rng.random() * 2 * math.pi, 0.25))
        _check(isinstance(res, StepResult), f"step {k} returned {type(res).__name__}")
        if k < limit:
            _check(
                not res.done,
                f"step {k} of {limit} ended the episode early "
                f"(stopped={res.stopped}, truncated={res.truncated})",
            )
        else:
            _check(
                res.truncated and not res.stopped,
                f"the step reaching max_decision_steps={limit} must be truncated",
            )
    rec = env.trajectory()
    _check(
        rec.truncated and not rec.stopped and rec.steps == limit,
        f"after the limit the record must be truncated with steps={limit}, got "
        f"truncated={rec.truncated} stopped={rec.stopped} steps={rec.steps}",
    )
    check_trajectory(rec, episode, forward_step=forward_step)
    try:
        env.step(MoveTo(0.0, 0.25))
    except HiMemVLNError:
        pass
    else:
        raise _fail("a step after truncation must raise (an error of himemvln.errors)")
