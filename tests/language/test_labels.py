"""The FinalTarget, the navigator's stop target and PrimaryDir against hand labels.

The labels (``data/*_labels.json``) were written by reading each instruction before the parser
was tuned: 219 drawn from R2R-CE train (developed on) and 100 from val_seen (held out, not
looked at while tuning), with ``random.Random(20).sample``; ``tests/memory/data`` holds the
100 val_unseen labels written earlier.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from himemvln.datasets.instruction_report import Label, load_labels
from himemvln.errors import DatasetError
from himemvln.language import NOT_SPECIFIED, parse_instruction
from himemvln.navigator.heuristic import stop_targets

DATA = Path(__file__).parent / "data"


def _scores(labels: dict[str, Label], texts: dict[str, str]) -> tuple[float, float, list[str]]:
    target = stop = 0
    wrong = []
    for eid, label in labels.items():
        parsed = parse_instruction(texts[eid])
        stop_at = stop_targets(parsed)
        t_ok = label.matches(parsed.final_target)
        s_ok = bool(stop_at) and label.matches(stop_at[0])
        target += t_ok
        stop += s_ok
        if not (t_ok and s_ok):
            wrong.append(f"{eid}: {parsed.final_target!r} / {stop_at} vs {label.target!r}")
    return target / len(labels), stop / len(labels), wrong


def test_label_files_are_complete_and_keyed_by_episode_id(
    train_labels, val_seen_labels, train_texts, val_seen_texts
) -> None:
    assert len(train_labels) + len(val_seen_labels) >= 300
    assert set(train_labels) <= set(train_texts) and set(val_seen_labels) <= set(val_seen_texts)
    for labels in (train_labels, val_seen_labels):
        assert all(lab.target.strip() and lab.directions for lab in labels.values())
    about = json.loads((DATA / "train_labels.json").read_text("utf-8"))["about"]
    assert "Random(20)" in about["drawn"]


def test_final_target_and_stop_target_on_the_new_labels(
    train_labels, val_seen_labels, train_texts, val_seen_texts
) -> None:
    texts = {**train_texts, **{f"vs{k}": v for k, v in val_seen_texts.items()}}
    labels = {**train_labels, **{f"vs{k}": v for k, v in val_seen_labels.items()}}
    target, stop, wrong = _scores(labels, texts)
    assert target >= 0.97 and stop >= 0.97, "\n".join(wrong)


def test_final_target_and_stop_target_on_the_100_val_unseen_labels(
    unseen_labels, unseen_texts
) -> None:
    target, stop, wrong = _scores(unseen_labels, unseen_texts)
    assert target >= 0.97 and stop >= 0.97, "\n".join(wrong)


def test_the_stop_target_is_the_final_targets_landmarks(train_texts) -> None:
    for text in list(train_texts.values())[:2000]:
        parsed = parse_instruction(text)
        assert stop_targets(parsed) == parsed.stop_terms
        if parsed.target is not None:
            assert parsed.stop_terms, text


def test_primary_dir_is_not_specified_only_where_no_direction_is_named(
    train_labels, val_seen_labels, train_texts, val_seen_texts
) -> None:
    named = right = labelled = 0
    missed = []
    for labels, texts in ((train_labels, train_texts), (val_seen_labels, val_seen_texts)):
        for eid, label in labels.items():
            directions = parse_instruction(texts[eid]).directions
            first = directions[0] if directions else NOT_SPECIFIED
            labelled += 1
            right += first in label.directions
            if NOT_SPECIFIED not in label.directions:
                named += 1
                if first == NOT_SPECIFIED:
                    missed.append(f"{eid}: {texts[eid][:120]}")
    assert len(missed) <= 0.02 * named, "\n".join(missed)
    assert right >= 0.95 * labelled


def test_labels_are_checked_for_their_fields(tmp_path: Path) -> None:
    bad = tmp_path / "labels.json"
    bad.write_text('{"labels": {"7": {"accept": []}}}', "utf-8")
    with pytest.raises(DatasetError, match=r"labels\.json.*'7'.*'target'"):
        load_labels(bad)
