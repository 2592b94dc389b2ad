"""HeuristicNavigator on constructed step contexts."""

from __future__ import annotations

import gzip
import json

import pytest
from navtest_helpers import candidate, step_context

from himemvln.navigator import EpisodeContext, HeuristicNavigator
from himemvln.navigator.heuristic import HeuristicConfig
from himemvln.navigator.text_similarity import LexicalSimilarity


def nav_for(instruction: str, similarity, schema=None) -> HeuristicNavigator:
    nav = HeuristicNavigator(similarity)
    nav.reset(EpisodeContext("t", instruction, schema))
    return nav


def three_ways(front=(), left=(), right=(), **kw):
    return (
        candidate(0, 0, front, **kw),
        candidate(1, 90, left, **kw),
        candidate(2, 270, right, **kw),
    )


def test_turn_left_picks_the_left_candidate():
    nav = nav_for("Turn left and walk down the hallway.", LexicalSimilarity())
    d = nav.decide(step_context(candidates=three_ways()))
    assert d.choice == 1
    assert d.record.parse_status == "no_llm" and d.reasoning.current_subgoal == 0
    nav = nav_for("Turn right and walk down the hallway.", LexicalSimilarity())
    assert nav.decide(step_context(candidates=three_ways())).choice == 2


def test_turn_beats_a_side_remark():
    # "the door on your left" is where a landmark is, "turn right" is what to do.
    nav = nav_for("Turn right at the door on your left.", LexicalSimilarity())
    assert nav.decide(step_context(candidates=three_ways())).choice == 2


def test_landmark_synonyms_need_minilm(minilm):
    # cupboard / cabinet is in no object table: MiniLM (0.74) finds it
    cands = three_ways(front=(("bed", 2.0),), left=(("cabinet", 2.0),), right=(("table", 2.0),))
    nav = nav_for("Walk to the cupboard and wait there.", minilm)
    d = nav.decide(step_context(candidates=cands))
    assert d.choice == 1, d.reasoning.thought
    # Without synonyms the cupboard is nowhere: the forward prior wins.
    lexical = nav_for("Walk to the cupboard and wait there.", LexicalSimilarity())
    assert lexical.decide(step_context(candidates=cands)).choice == 0
    # the object table's names (couch = sofa) need no model
    sofa = three_ways(front=(("bed", 2.0),), left=(("sofa", 2.0),), right=(("table", 2.0),))
    couch = nav_for("Walk to the couch and wait there.", LexicalSimilarity())
    assert couch.decide(step_context(candidates=sofa)).choice == 1


def test_stops_near_the_target_only(minilm):
    cands = three_ways(front=(("lamp", 3.0),))
    nav = nav_for("Walk past the sofa and stop at the lamp.", minilm)
    far = nav.decide(step_context(0, cands, visible_objects=(("couch", 1.0), ("lamp", 4.0))))
    assert far.choice == 0  # passed the sofa (couch, 1 m), lamp still 4 m away
    assert far.reasoning.current_subgoal == 1
    near = nav.decide(step_context(1, cands, visible_objects=(("floor lamp", 1.2),)))
    assert near.is_stop, near.reasoning.thought
    assert near.reasoning.progress == 1.0


def test_does_not_stop_at_the_target_before_the_route_is_done(minilm):
    nav = nav_for("Walk past the sofa, turn left and stop at the lamp.", minilm)
    d = nav.decide(step_context(0, three_ways(), visible_objects=(("lamp", 1.0),)))
    assert not d.is_stop and d.reasoning.current_subgoal == 0


def test_tracks_a_turn_then_the_landmark():
    nav = nav_for("Turn left. Walk to the bed.", LexicalSimilarity())
    cands = three_ways(right=(("bed", 2.5),))
    assert nav.decide(step_context(0, three_ways())).choice == 1
    d = nav.decide(step_context(1, cands))
    assert d.reasoning.current_subgoal == 1 and "turn made" in d.reasoning.thought
    assert d.choice == 2


def test_leave_then_stop_in_a_room(minilm):
    nav = nav_for("Exit the kitchen and stop in the bathroom.", minilm)
    assert not nav.decide(step_context(0, three_ways(), current_room="kitchen")).is_stop
    d = nav.decide(step_context(1, three_ways(), current_room="hallway"))
    assert not d.is_stop and d.reasoning.current_subgoal == 1
    assert nav.decide(step_context(2, three_ways(), current_room="bathroom")).is_stop


def test_step_limit_and_no_candidates_stop():
    nav = nav_for("Walk down the hallway.", LexicalSimilarity())
    assert nav.decide(step_context(19, three_ways(), max_steps=20)).is_stop
    assert nav.decide(step_context(0, ())).is_stop


def test_pointing_back_is_penalised_and_priority_breaks_ties():
    nav = nav_for("Walk into the next room.", LexicalSimilarity())
    cands = (candidate(0, 60, points_back=True), candidate(1, 300))
    assert nav.decide(step_context(candidates=cands)).choice == 1
    cands = (candidate(0, 90, priority=0.1), candidate(1, 270, priority=0.8))
    assert nav.decide(step_context(candidates=cands)).choice == 1
    # the old relative priority, where configured, still breaks ties the same way
    old = HeuristicNavigator(LexicalSimilarity(), HeuristicConfig(w_priority=0.3, w_revisit=0.0))
    old.reset(EpisodeContext("t", "Walk into the next room.", None))
    assert old.decide(step_context(candidates=cands)).choice == 1
    cons = nav.decide(
        step_context(
            candidates=cands[:1] + (candidate(1, 270, priority=0.1),), consistency={0: 0.9, 1: 0.1}
        )
    )
    assert cons.choice == 0


def test_a_longer_move_wins_where_nothing_else_tells_them_apart():
    # Two candidates equally far off ahead: a one-step shuffle and a 2.5 m move. Decision
    # steps are few (15), so the move that gets further is taken; with the distance weight
    # off the tie goes to the first.
    cands = (candidate(0, 20, distance=0.25), candidate(1, 340, distance=2.5))
    nav = nav_for("Walk into the next room.", LexicalSimilarity())
    d = nav.decide(step_context(candidates=cands))
    assert d.choice == 1 and "distance" in d.reasoning.thought
    off = HeuristicNavigator(LexicalSimilarity(), HeuristicConfig(w_distance=0.0))
    off.reset(EpisodeContext("t", "Walk into the next room.", None))
    assert off.decide(step_context(candidates=cands)).choice == 0


def test_schema_final_target_is_used(minilm):
    nav = nav_for("Go forward a bit and wait.", minilm, schema={"FinalTarget": "the piano"})
    nav.decide(step_context(0, three_ways()))
    d = nav.decide(step_context(1, three_ways(), visible_objects=(("piano", 1.0),)))
    assert d.is_stop, d.reasoning.thought


def test_deterministic(minilm, r2r_episodes_path):
    with gzip.open(r2r_episodes_path, "rt") as f:
        texts = [e["instruction"]["instruction_text"] for e in json.load(f)["episodes"][:25]]
    cands = three_ways(
        front=(("door", 2.0), ("hallway", 3.0)),
        left=(("sofa", 1.5),),
        right=(("bed", 2.0), ("lamp", 2.5)),
        room="bedroom",
    )
    for text in texts:
        runs = []
        for _ in range(2):
            nav = nav_for(text, minilm)
            runs.append(
                [
                    nav.decide(step_context(k, cands, visible_objects=(("chair", 1.0),)))
                    for k in range(6)
                ]
            )
        a, b = ([(d.choice, d.reasoning.thought) for d in run] for run in runs)
        assert a == b
        assert all(d.choice in (None, 0, 1, 2) for d in runs[0])
        assert runs[0][0].reasoning.subgoals == tuple(s.text for s in nav.parsed.subs)


@pytest.mark.parametrize("similarity", ["lexical"])
def test_from_options(similarity):
    nav = HeuristicNavigator.from_options(similarity=similarity, stop_distance=1.5)
    assert nav.config.stop_distance == 1.5 and nav.llm is None


def test_no_stop_at_the_target_outside_the_last_room(minilm):
    # a plant in the hallway is not the plant of "enter the bedroom ... stop by the plant"
    nav = nav_for("Enter the bedroom. Stop by the plant.", minilm)
    nav._sub = len(nav.parsed.subs) - 1  # the route is done; only the room is wrong
    near = (("plant", 1.0),)
    d = nav.decide(step_context(0, three_ways(), visible_objects=near, current_room="hallway"))
    assert not d.is_stop, d.reasoning.thought
    d = nav.decide(step_context(1, three_ways(), visible_objects=near, current_room="bedroom"))
    assert d.is_stop, d.reasoning.thought
    # an env without rooms, or the gate off: the old rule
    for kw, cfg in (
        ({}, HeuristicConfig()),
        ({"current_room": "hallway"}, HeuristicConfig(room_gate=False)),
    ):
        free = HeuristicNavigator(minilm, cfg)
        free.reset(EpisodeContext("t", "Enter the bedroom. Stop by the plant.", None))
        free._sub = len(free.parsed.subs) - 1
        assert free.decide(step_context(0, three_ways(), visible_objects=near, **kw)).is_stop


def test_room_synonyms_are_the_same_room(minilm):
    # MiniLM alone puts lounge / living room at 0.36: the room table says they are one kind
    nav = nav_for("Walk into the lounge and stop by the plant.", minilm)
    nav._sub = len(nav.parsed.subs) - 1
    d = nav.decide(
        step_context(0, three_ways(), visible_objects=(("plant", 1.0),), current_room="living room")
    )
    assert d.is_stop, d.reasoning.thought


def test_stops_after_moving_up_to_a_target_it_then_cannot_see(minilm):
    cands = three_ways(front=(("plant", 3.5),), distance=2.5)
    for approach, expected in ((True, True), (False, False)):
        nav = HeuristicNavigator(minilm, HeuristicConfig(approach_stop=approach))
        nav.reset(EpisodeContext("t", "Walk to the plant and stop there.", None))
        nav._sub = len(nav.parsed.subs) - 1
        first = nav.decide(step_context(0, cands))
        assert first.choice == 0  # towards the plant, 3.5 m ahead: ends ~1 m from it
        # the plant is now beside it, out of every view's list
        second = nav.decide(step_context(1, three_ways()))
        assert second.is_stop is expected, second.reasoning.thought
    # a target far beyond the move is no approach
    nav = nav_for("Walk to the plant and stop there.", minilm)
    nav._sub = len(nav.parsed.subs) - 1
    nav.decide(step_context(0, three_ways(front=(("plant", 6.0),), distance=2.5)))
    assert not nav.decide(step_context(1, three_ways())).is_stop


def test_object_synonyms_are_the_same_object(minilm):
    # MiniLM alone puts cooker / stove at 0.66, under reach_similarity: the object table says
    # they are one kind, so the navigator stops by the stove it sees
    assert minilm.matrix(["cooker"], ["stove"])[0, 0] < HeuristicConfig().reach_similarity
    nav = nav_for("Walk into the kitchen and stop by the cooker.", minilm)
    nav._sub = len(nav.parsed.subs) - 1
    d = nav.decide(step_context(0, three_ways(), visible_objects=(("stove", 1.0),)))
    assert d.is_stop, d.reasoning.thought
    far = nav_for("Walk into the kitchen and stop by the cooker.", minilm)
    far._sub = len(far.parsed.subs) - 1
    assert not far.decide(step_context(0, three_ways(), visible_objects=(("stove", 4.0),))).is_stop


def test_a_candidate_that_looks_visited_is_penalised_by_its_own_priority():
    # w_revisit reads the Localer's priority as it is (0.9 and 0.95 are both new places), not
    # rescaled over the step's candidates
    cfg = HeuristicConfig(w_priority=0.0, w_novelty=0.0, w_revisit=0.5)
    nav = HeuristicNavigator(LexicalSimilarity(), cfg)
    nav.reset(EpisodeContext("t", "Walk into the next room.", None))
    visited = (candidate(0, 10, priority=0.1), candidate(1, 350, priority=0.9))
    d = nav.decide(step_context(candidates=visited))
    assert d.choice == 1 and "revisit" in d.reasoning.thought
    both_new = (candidate(0, 10, priority=0.9), candidate(1, 350, priority=0.95))
    scores = [nav._score(step_context(candidates=both_new), c)[0] for c in both_new]
    assert abs(scores[0] - scores[1]) < 0.05


def test_a_room_landmark_is_the_room_a_candidate_leads_into(minilm):
    # a bedroom's armchair and rug look like a living room to MiniLM; the room label decides
    nav = nav_for("Go into the living room.", minilm)
    cands = (
        candidate(0, 120, (("armchair", 2.9), ("rug", 2.8)), "bedroom", distance=3.0),
        candidate(1, 260, (("cabinet", 2.1),), "living room", distance=1.0),
    )
    d = nav.decide(step_context(candidates=cands))
    assert d.choice == 1, d.reasoning.thought


def test_being_in_the_room_a_step_names_reaches_it(minilm):
    # "go until you reach the corridor" in a hallway: done, on to the turn
    nav = nav_for("Go until you reach the corridor. Turn slightly left. Stop by the plant.", minilm)
    d = nav.decide(step_context(0, three_ways(), current_room="hallway"))
    assert d.reasoning.current_subgoal == 1, d.reasoning.thought
