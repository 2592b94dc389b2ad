"""Build the environment, the agent and the dataset of a run from its typed configuration.

The one place that turns configuration names into components, so the runner, the robot
server and the benchmarks build exactly the same agent from the same settings.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

from himemvln.agent import AgentConfig, HiMemVLNAgent
from himemvln.envs.base import NavEnv
from himemvln.errors import ConfigError
from himemvln.eval.config import EvalConfig, RunSettings
from himemvln.eval.dataset import EvalDataset
from himemvln.memory import ThresholdSchedule
from himemvln.memory.feature_space import FeatureSpace, resolve_feature_space
from himemvln.navigator.base import Navigator

log = logging.getLogger(__name__)


def resolve_dataset(run: RunSettings, scenes_dir: str | None = None) -> EvalDataset:
    """Episodes and gt of a run: a built-in split, or R2R-CE files given by path."""
    from himemvln.datasets.r2r import is_scored, load_episodes, load_ground_truth

    if run.episodes is not None:
        episodes_path = Path(run.episodes)
        if run.gt is None:
            episodes = tuple(load_episodes(episodes_path))
            if episodes and not is_scored(episodes[0]):  # a leaderboard split: no gt exists
                houses = Path(scenes_dir) if scenes_dir else episodes_path.parent / "houses"
                name = episodes_path.name.split(".")[0]
                return EvalDataset(name, episodes, {}, episodes_path, episodes_path, houses)
            raise ConfigError(
                f"--episodes {episodes_path} needs its ground truth: pass --gt FILE "
                "(the matching *_gt.json.gz)"
            )
        gt_path = Path(run.gt)
        name = episodes_path.name.split(".")[0]
        houses = Path(scenes_dir) if scenes_dir else episodes_path.parent / "houses"
    else:
        from himemvln.datasets.splits import resolve_split

        files = resolve_split(run.split)
        episodes_path, gt_path, houses = files.episodes_path, files.gt_path, files.houses_dir
        name = run.split
        if scenes_dir:
            houses = Path(scenes_dir)
    episodes = tuple(load_episodes(episodes_path))
    gt = load_ground_truth(gt_path, episodes=episodes)
    return EvalDataset(name, episodes, gt, episodes_path, gt_path, houses)


def build_env(config: EvalConfig, dataset: EvalDataset) -> NavEnv:
    """The run's environment: ``env.kind`` built from its own options."""
    from himemvln.envs import make_env

    env = config.env
    options = env.options()
    if env.kind == "house":
        scenes = dataset.scenes_dir
        if scenes is None or not scenes.is_dir():
            raise ConfigError(
                f"the house env needs the house specs of {dataset.episodes_path}: expected a "
                f"folder {scenes} (pass --scenes-dir DIR)"
            )
    else:
        scenes = _scenes_dir(config, dataset)
    if env.kind == "habitat":
        if options.get("habitat_server") and config.run.workers > 1:
            raise ConfigError(
                f"env.habitat_server serves one client at a time, run.workers is "
                f"{config.run.workers}: set env.habitat_python instead (a sidecar per worker)"
            )
        # semantic cameras only for the tagger that reads them: 24 cameras, as VLN-CE
        options["semantic"] = config.describer.tagger == "sim"
    else:
        options["render_threads"] = 1  # one worker per core: the runner parallelises episodes
    return make_env(env.kind, scenes, **options)


def _scenes_dir(config: EvalConfig, dataset: EvalDataset) -> Path:
    path = config.env.scenes_dir or (str(dataset.scenes_dir) if dataset.scenes_dir else None)
    if path is None:
        raise ConfigError(f"--env {config.env.kind} needs --scenes-dir DIR (the scene meshes)")
    return Path(path)


def build_navigator(config: EvalConfig) -> Navigator:
    """The run's navigator: ``navigator.kind`` built from its own options."""
    from himemvln.navigator import make_navigator

    nav = config.navigator
    if nav.kind == "llm":
        return make_navigator("llm", **dataclasses.asdict(nav.llm_config()))
    return make_navigator(nav.kind, **nav.options())


def build_agent(config: EvalConfig) -> HiMemVLNAgent:
    from himemvln.memory import Globaler, GlobalerConfig, Localer, LocalerConfig, SchemaLLM
    from himemvln.perception import make_encoder, make_tagger, make_waypoint_predictor

    predictor = make_waypoint_predictor(config.waypoints.predictor, **config.waypoints.options())
    loc = config.localer
    localer_config = LocalerConfig(
        **loc.options(),
        schedule=_shift_schedule(LocalerConfig().schedule, loc.initial_threshold),
        feature_space=_feature_space(loc.feature_space, config.encoder.name),
    )

    encoder = None
    if localer_config.enabled:
        import torch

        enc = config.encoder
        # The runner sets one torch thread per worker process before building the agent.
        encoder = make_encoder(enc.name, threads=torch.get_num_threads(), **enc.options())

    navigator = build_navigator(config)
    tagger = None
    describer = config.describer
    if describer.tagger == "vlm":
        llm = navigator.llm
        if llm is None:
            raise ConfigError("describer.tagger=vlm needs navigator.kind=llm with a vision model")
        tagger = make_tagger("vlm", chat=llm.complete, **describer.options())
    elif describer.tagger != "none":
        tagger = make_tagger(describer.tagger, **describer.options())

    glob = GlobalerConfig(**config.globaler.options())
    extractor: SchemaLLM | None = None
    if glob.extractor == "llm":
        schema_llm = navigator.llm
        if not isinstance(schema_llm, SchemaLLM):
            raise ConfigError(
                "globaler.extractor=llm needs navigator.kind=llm (the schema is that LLM's "
                "answer); set globaler.extractor=rules for the heuristic navigator"
            )
        extractor = schema_llm
    globaler = Globaler(glob, extractor=extractor)
    agent = AgentConfig(**config.agent.options(), max_decision_steps=_decision_steps(config))
    return HiMemVLNAgent(
        predictor, encoder, tagger, Localer(localer_config), globaler, navigator, agent
    )


def _decision_steps(config: EvalConfig) -> int:
    """The env's step limit, which the agent keeps too (one key: env.max_decision_steps)."""
    return int(config.env.options()["max_decision_steps"])


def _feature_space(option: str | None, encoder_name: str) -> FeatureSpace | None:
    """The space the Localer compares views in (see ``memory.feature_space``)."""
    space = resolve_feature_space(option, encoder_name)
    if space is None and option is None:
        log.warning(
            "no feature space ships for encoder %s: the Localer compares raw features, and "
            "the 0.85 schedule may merge distinct places; write one with 'himemvln "
            "calibrate-localer --encoder %s --save-feature-space FILE.npz' and set "
            "localer.feature_space",
            encoder_name,
            encoder_name,
        )
    return space


def _shift_schedule(schedule: ThresholdSchedule, initial: float) -> ThresholdSchedule:
    """The default schedule moved so that it starts at ``initial`` (its shape kept)."""
    delta = initial - schedule.thresholds[0]
    return ThresholdSchedule(
        thresholds=tuple(min(1.0, max(-1.0, t + delta)) for t in schedule.thresholds),
        sizes=schedule.sizes,
    )
