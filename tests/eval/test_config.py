from pathlib import Path

import pytest

from himemvln.errors import ConfigError
from himemvln.eval.config import VALID_KEYS, EvalConfig, load_config
from himemvln.memory import PAPER_SCHEDULE, ThresholdSchedule
from himemvln.perception.waypoints.depth import DepthWaypointConfig


def test_defaults_are_the_embedded_himemvln() -> None:
    config = load_config()
    assert config.env.kind == "house" and config.run.split == "house-val"
    assert config.navigator.kind == "heuristic" and config.encoder.name == "efficientnet-lite0"
    assert config.localer.enabled and config.globaler.enabled
    # the ring Localer's schedule (fitted on house-train) starts where ThresholdSchedule does;
    # the paper's 0.85 stays one flag away (README, "Localer")
    assert config.localer.initial_threshold == ThresholdSchedule().thresholds[0]
    assert config.localer.ring_matching and config.localer.momentum == 0.15
    assert PAPER_SCHEDULE.thresholds[0] == 0.85


def test_yaml_then_overrides(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("env:\n  rgb_size: 96\nnavigator:\n  kind: llm\n")
    config = load_config(path, ["env.rgb_size=64", "run.limit=3", "localer.enabled=false"])
    assert config.env.rgb_size == 64 and config.navigator.kind == "llm"
    assert config.run.limit == 3 and config.localer.enabled is False


def test_unknown_keys_list_the_valid_ones(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown key.*env.rgb_sise.*Valid keys: .*env.rgb_size"):
        load_config(None, ["env.rgb_sise=3"])
    path = tmp_path / "c.yaml"
    path.write_text("navigator:\n  w_distanse: 1\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(path) in str(info.value) and "navigator.w_distance" in str(info.value)


def test_bad_values_say_what_is_allowed() -> None:
    with pytest.raises(
        ConfigError, match="navigator.kind: 'gpt' is unknown; expected 'heuristic', 'llm'"
    ):
        load_config(None, ["navigator.kind=gpt"])
    with pytest.raises(ConfigError, match="expected section.key=value"):
        load_config(None, ["env.rgb_size"])


def test_fingerprint_ignores_how_many_and_how_fast() -> None:
    a = load_config(None, ["run.limit=3", "run.workers=2"])
    b = EvalConfig()
    assert a.fingerprint() == b.fingerprint()
    assert load_config(None, ["localer.enabled=false"]).fingerprint() != b.fingerprint()
    assert "run.seed" in VALID_KEYS


def _eval_flags(*argv: str) -> EvalConfig:
    from himemvln.cli.eval import flag_settings
    from himemvln.cli.main import build_parser

    args = build_parser().parse_args(["eval", *argv])
    return load_config(args.config, args.overrides, flags=flag_settings(args))


def test_typed_flags_are_taken_as_typed_not_read_as_yaml() -> None:
    config = _eval_flags(
        "--scenes-dir", "2024", "--navigator", "llm", "--model", "yes", "--limit", "2"
    )
    assert config.env.scenes_dir == "2024" and config.navigator.model == "yes"
    assert config.run.limit == 2


def test_set_keeps_the_text_where_the_key_takes_text() -> None:
    config = load_config(
        None,
        [
            "env.scenes_dir=2024",
            "navigator.kind=llm",
            "navigator.model=yes",
            "env.rgb_size=64",
            "localer.enabled=no",
            "waypoints.back_weight=1",
        ],
    )
    assert config.env.scenes_dir == "2024" and config.navigator.model == "yes"
    assert config.env.rgb_size == 64 and config.localer.enabled is False
    assert config.waypoints.back_weight == 1.0
    assert load_config(None, ["env.scenes_dir=null"]).env.scenes_dir is None


def test_errors_name_the_flag_the_set_item_or_the_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"--limit: run.limit: .*greater than or equal to 1"):
        _eval_flags("--limit", "0")
    with pytest.raises(ConfigError, match=r"--set env.rgb_size=8: env.rgb_size"):
        _eval_flags("--limit", "2", "--set", "env.rgb_size=8")
    path = tmp_path / "c.yaml"
    path.write_text("env:\n  rgb_size: 8\n")
    with pytest.raises(ConfigError, match=rf"{path}: env.rgb_size"):
        load_config(path)
    # a --set after the file wins, and so does the blame
    with pytest.raises(ConfigError, match=r"--set env.rgb_size=9: env.rgb_size") as info:
        load_config(path, ["env.rgb_size=9"])
    assert "defaults" not in str(info.value)


def test_the_schema_cache_file_is_in_the_config_not_in_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("HIMEMVLN_CACHE", str(tmp_path))
    llm = load_config(None, ["globaler.extractor=llm"])
    assert llm.globaler.schema_cache == str(tmp_path / "schema_cache.json")
    assert (
        load_config(
            None, ["globaler.extractor=llm", "globaler.schema_cache=''"]
        ).globaler.schema_cache
        == ""
    )
    assert load_config().globaler.schema_cache is None  # the rules extractor caches nothing
    # where the answers are cached does not change the fingerprint (a resume may move it)
    moved = load_config(None, ["globaler.extractor=llm", "globaler.schema_cache=/elsewhere.json"])
    assert moved.fingerprint() == llm.fingerprint()


def test_the_encoder_section_is_the_chosen_encoders_own_options(tmp_path: Path) -> None:
    clip = load_config(None, ["encoder.name=openclip", "encoder.checkpoint=/w"]).encoder
    assert clip.options() == {"model": "ViT-B-16-SigLIP", "checkpoint": "/w", "backend": "torch"}
    lite = load_config(None, ["encoder.projection_dim=64"]).encoder
    assert lite.name == "efficientnet-lite0" and set(lite.options()) == {
        "projection_dim",
        "backend",
    }
    # another encoder's option is refused by the section itself, naming the kind's options
    with pytest.raises(
        ConfigError,
        match=r"--set encoder.projection_dim=8: 'encoder."
        r"projection_dim' is not an option of encoder.name=openclip; its "
        r"options: encoder.name, encoder.model",
    ):
        load_config(None, ["encoder.name=openclip", "encoder.projection_dim=8"])
    path = tmp_path / "c.yaml"
    path.write_text("encoder:\n  checkpoint: /w\n")
    with pytest.raises(
        ConfigError,
        match=rf"{path}: 'encoder.checkpoint' is not an option of "
        r"encoder.name=efficientnet-lite0",
    ):
        load_config(path)


def test_a_config_yaml_written_before_the_encoder_kinds_still_reads(tmp_path: Path) -> None:
    # config.yaml listed every encoder key, the other kind's as null (a resumed run reads it)
    path = tmp_path / "config.yaml"
    path.write_text(
        "encoder:\n  name: efficientnet-lite0\n  checkpoint: null\n  model: null\n"
        "  projection_dim: null\n  backend: onnxruntime\n"
    )
    old = load_config(path)
    assert old.encoder == load_config(None, ["encoder.backend=onnxruntime"]).encoder
    assert (
        old.behaviour_dict() == load_config(None, ["encoder.backend=onnxruntime"]).behaviour_dict()
    )


def test_the_waypoints_section_is_the_chosen_predictors_own_options() -> None:
    depth = load_config(None, ["waypoints.back_weight=1"]).waypoints
    # every DepthWaypointConfig field, unset ones at the predictor's default
    assert DepthWaypointConfig(**depth.options()) == DepthWaypointConfig(back_weight=1.0)
    cwp = load_config(None, ["waypoints.predictor=cwp", "waypoints.checkpoint=/w.pth"]).waypoints
    assert cwp.options() == {"max_candidates": 5, "checkpoint": "/w.pth"}
    with pytest.raises(
        ConfigError,
        match=r"--set waypoints.predictor=cwp: waypoints.checkpoint "
        r"is required here",
    ):
        load_config(None, ["waypoints.predictor=cwp"])
    with pytest.raises(
        ConfigError,
        match=r"'waypoints.checkpoint' is not an option of "
        r"waypoints.predictor=depth",
    ):
        load_config(None, ["waypoints.checkpoint=/w.pth"])
    # config.yaml before the kinds: every key, the other kind's null
    old = EvalConfig.model_validate(
        {
            "waypoints": {
                "predictor": "depth",
                "max_candidates": 5,
                "checkpoint": None,
                "forward_bonus": None,
                "back_weight": None,
            }
        }
    )
    assert old.behaviour_dict() == EvalConfig().behaviour_dict()


def test_a_missing_data_file_is_a_config_error_naming_its_key(tmp_path: Path) -> None:
    from himemvln.eval.factory import resolve_dataset
    from himemvln.eval.provenance import build_provenance

    config = load_config(
        None, ["waypoints.predictor=cwp", f"waypoints.checkpoint={tmp_path / 'cwp.pth'}"]
    )
    with pytest.raises(ConfigError, match=r"waypoints.checkpoint: .*cwp.pth not found"):
        build_provenance(config, resolve_dataset(config.run))
