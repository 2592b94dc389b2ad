"""R2R-CE episodes in procedural houses: start, goal, reference path, dense gt, instruction.

An episode is drawn the way R2R's were collected, backwards from a goal: a target object, a
goal on the navigable floor of its room within 1.5 m of its footprint, then a start in another
room whose geodesic distance to the goal is 5-20 m (R2R's range). The gt path is a shortest
path on the house's grid that keeps one cell (5 cm) of clearance beyond the agent radius where
the floor allows (:meth:`NavGrid.clear_path`; within 1.5 % of the geodesic, else the plain
shortest path). It gives the reference path (start, doorways and turns, goal: 4-7 nodes), the
route description the instruction is written from, and the gt of VLN-CE's ``*_gt.json.gz``:
the actions of a closed-loop follower of the path (15-degree turns, 0.25 m steps, STOP within
0.25 m of the goal) and the locations they visit, so replaying the actions retraces them.

The files are those of R2R-CE (``{split}.json.gz``, ``{split}_gt.json.gz``) plus one house spec
per scene (``houses/<house_id>.json``), so ``himemvln.datasets.r2r`` reads them unchanged. Scene
ids are ``house/<house_id>``. ``instruction_tokens`` index the writer's fixed vocabulary (see
:func:`himemvln.datasets.instructions.vocabulary`), written with the file as
``instruction_vocab``. Everything is deterministic given the seeds: each house draws from its
own generator, seeded by the house seed alone, so a house's episodes do not depend on how many
other houses a split has.
"""

from __future__ import annotations

import hashlib
import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from himemvln.core.geometry import (
    forward_vector,
    heading_towards,
    quaternion_from_heading,
    wrap_angle,
)
from himemvln.core.types import Episode, Goal, GroundTruthPath, Instruction
from himemvln.datasets.instructions import (
    compose_instruction,
    encode_instruction,
    vocabulary_json,
)
from himemvln.datasets.route import (
    NOT_LANDMARKS,
    RouteAnalysis,
    analyse_route,
    arc_lengths,
    path_length,
    point_at,
)
from himemvln.envs.house.navgrid import NavGrid
from himemvln.envs.house.spec import HouseSpec, ObjectSpec
from himemvln.errors import EnvError

log = logging.getLogger(__name__)

# Bump when anything that changes the generated files changes (cached splits regenerate).
GENERATOR_VERSION = 2
GT_STEP = 0.25  # metres between dense gt locations (VLN-CE's forward step)
TURN_STEP = math.radians(15.0)  # VLN-CE's turn angle, for the gt actions
STOP, FORWARD, LEFT, RIGHT = 0, 1, 2, 3
FLOOR_Y = 0.0
GOAL_RADIUS = 3.0  # R2R-CE's success radius, written into goals[0].radius
EPISODE_STREAM = 0x45504953  # separates the episode draws from the house generator's
# Things nobody is asked to stop next to (flat on the floor).
NOT_TARGETS = NOT_LANDMARKS


@dataclass(frozen=True)
class EpisodeConfig:
    """How episodes are drawn (metres); defaults follow R2R."""

    min_geodesic: float = 5.0
    max_geodesic: float = 20.0
    goal_max_distance: float = 1.5  # from the target object's footprint
    goal_min_distance: float = 0.15
    max_length_mismatch: float = 0.015  # |gt path length - geodesic| / geodesic
    # Clearance the gt path keeps beyond the agent radius where it can (0: the shortest path,
    # which grazes every door frame); see NavGrid.clear_path.
    path_margin: float = 0.05
    min_nodes: int = 4
    max_nodes: int = 7
    node_spacing: float = 2.5
    # Starts are drawn with odds growing as distance**distance_bias, which brings the mean
    # geodesic distance near R2R's (9 m) in houses where most pairs are close.
    distance_bias: float = 1.0
    attempts_per_episode: int = 40


@dataclass(frozen=True)
class GeneratedEpisode:
    episode: Episode
    ground_truth: GroundTruthPath
    analysis: RouteAnalysis


@dataclass(frozen=True)
class GeneratedSplit:
    """Episodes, their gt and the houses they are in (ids are the house ids)."""

    episodes: tuple[Episode, ...]
    ground_truth: dict[str, GroundTruthPath]
    houses: dict[str, HouseSpec] = field(default_factory=dict)


@dataclass(frozen=True)
class SplitPaths:
    episodes_path: Path
    gt_path: Path
    houses_dir: Path


# --- gt path ---------------------------------------------------------------------------------


def follow_path(
    path: np.ndarray,
    start_heading: float,
    grid: NavGrid | None = None,
    *,
    step: float = GT_STEP,
    max_gap: float = GT_STEP,
    lookahead: float = 0.5,
) -> tuple[np.ndarray, list[int]] | None:
    """VLN-CE's gt along a path: the (x, z) locations and the actions of a follower that walks
    it in 15-degree turns and ``step`` forward moves, and STOPs where one more move would not
    bring it nearer the end (about 0.15 m from it at most). None when it cannot: a move would
    leave ``grid``'s navigable cells, it ends farther than ``max_gap`` from the end, or it is
    lost.

    As habitat's ShortestPathFollower, it is closed loop: every turn aims from where the moves
    so far have led (at the path point ``lookahead`` metres on from the nearest one), so the
    15-degree quantisation never adds up, and replaying the actions visits exactly the
    locations (start, then the position after each FORWARD). Every step is free on the grid
    exactly (:meth:`~himemvln.envs.grid.NavigableGrid.segment_free_exact`: however a replay
    rounds or samples it); a move whose step is not tries the neighbouring turns (one and two
    15-degree steps either way).
    """
    path = np.asarray(path, dtype=float)
    s_vert = arc_lengths(path)
    total = float(s_vert[-1])
    goal = path[-1]
    pos = path[0].copy()
    heading = start_heading
    locations, actions = [pos.copy()], []
    progress = 0.0
    for _ in range(int(4 * total / step) + 40):
        gap = math.dist(pos, goal)
        progress = _project(path, s_vert, pos, progress)
        aim = goal if gap <= lookahead else point_at(path, progress + lookahead)
        want = heading_towards(float(aim[0] - pos[0]), float(aim[1] - pos[1]))
        turns = int(round(wrap_angle(want - heading) / TURN_STEP))
        move = None
        for t in (turns, turns + 1, turns - 1, turns + 2, turns - 2):
            dx, dz = forward_vector(heading + t * TURN_STEP)
            nxt = pos + step * np.array([dx, dz])
            if grid is None or grid.segment_free_exact(tuple(pos), tuple(nxt)):
                move = t, nxt
                break
        if gap <= lookahead and (move is None or math.dist(move[1], goal) >= gap):
            if gap > max_gap:
                return None
            actions.append(STOP)
            return np.array(locations), actions
        if move is None:
            return None
        t, pos = move
        actions += [LEFT] * t if t > 0 else [RIGHT] * (-t)
        actions.append(FORWARD)
        heading += t * TURN_STEP
        locations.append(pos.copy())
    return None


def _project(path: np.ndarray, s_vert: np.ndarray, p: np.ndarray, after: float) -> float:
    """Arc length of the path point nearest ``p`` among those from ``after - 0.25`` to
    ``after + 1`` m (the follower's progress: it moves on, it does not jump across a bend);
    never less than ``after``."""
    a, b = path[:-1], path[1:]
    ab = b - a
    length = np.linalg.norm(ab, axis=1)
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(length**2, 1e-12), 0.0, 1.0)
    d = np.linalg.norm(a + t[:, None] * ab - p, axis=1)
    s = s_vert[:-1] + t * length
    near = (s_vert[1:] >= after - 0.25) & (s_vert[:-1] <= after + 1.0)
    if not near.any():
        return after
    d = np.where(near, d, np.inf)
    return max(after, float(s[int(np.argmin(d))]))


def reference_nodes(analysis: RouteAnalysis, path: np.ndarray, cfg: EpisodeConfig) -> np.ndarray:
    """Start, doorways and turns, goal: between ``cfg.min_nodes`` and ``cfg.max_nodes``.

    Decision points closer than 0.5 m merge; with too many, doorways are kept first; then the
    longest stretch between nodes is halved while there are too few or one is longer than
    ``cfg.node_spacing`` (R2R's viewpoints are about 2 m apart).
    """
    length = analysis.length
    inner: list[tuple[float, int]] = []  # (arc length, priority: doors first)
    for p in sorted(analysis.decision_points, key=lambda p: p.s):
        if 0.3 < p.s < length - 0.3 and all(abs(p.s - s) >= 0.5 for s, _ in inner):
            inner.append((p.s, 0 if p.kind == "door" else 1))
    room = cfg.max_nodes - 2
    if len(inner) > room:
        inner = sorted(inner, key=lambda t: (t[1], t[0]))[:room]
    stops = sorted([0.0, length] + [s for s, _ in inner])
    while len(stops) < cfg.max_nodes:
        gaps = [b - a for a, b in zip(stops[:-1], stops[1:], strict=True)]
        k = int(np.argmax(gaps))
        if len(stops) >= cfg.min_nodes and gaps[k] <= cfg.node_spacing:
            break
        stops.insert(k + 1, stops[k] + gaps[k] / 2.0)
    # The analysis measures a 0.1 m resampling of the path, a little shorter at corners.
    scale = path_length(path) / length if length > 0 else 1.0
    nodes = [point_at(path, s * scale) for s in stops[1:-1]]
    return np.array([tuple(path[0]), *nodes, tuple(path[-1])], dtype=float)


def _vec3(p: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    return (float(p[0]), FLOOR_Y, float(p[1]))


# --- sampling --------------------------------------------------------------------------------


def _cell_centres(grid: NavGrid, cells: np.ndarray) -> np.ndarray:
    f = grid.frame
    xs = f.origin[0] + (cells[:, 1] + 0.5) * f.cell
    zs = f.origin[1] + (cells[:, 0] + 0.5) * f.cell
    return np.stack([xs, zs], axis=1)


def _footprint_distance(obj: ObjectSpec, pts: np.ndarray) -> np.ndarray:
    x0, z0, x1, z1 = obj.footprint()
    dx = np.maximum(np.maximum(x0 - pts[:, 0], pts[:, 0] - x1), 0.0)
    dz = np.maximum(np.maximum(z0 - pts[:, 1], pts[:, 1] - z1), 0.0)
    return np.hypot(dx, dz)


class _HouseSampler:
    """Draws episodes in one house."""

    def __init__(
        self, spec: HouseSpec, grid: NavGrid, cfg: EpisodeConfig, rng: np.random.Generator
    ) -> None:
        self.spec, self.grid, self.cfg, self.rng = spec, grid, cfg, rng
        cells = grid.navigable_cells(main_only=True)
        self.cells = cells
        self.centres = _cell_centres(grid, cells)
        self.cell_rooms = grid.room_map[cells[:, 0], cells[:, 1]]
        self.goal_sets = self._goal_sets()
        self.seen: set[tuple[int, int]] = set()

    def _goal_sets(self) -> list[tuple[ObjectSpec, np.ndarray]]:
        """Each eligible target with the indices of its goal cells. Only an object alone of its
        class in its room is a target, so "stop by the sink" names one thing."""
        out = []
        for obj in self.spec.objects:
            if obj.category in NOT_TARGETS:
                continue
            same = [o for o in self.spec.objects_in(obj.room_id) if o.category == obj.category]
            if len(same) > 1:
                continue
            d = _footprint_distance(obj, self.centres)
            ok = (self.cell_rooms == obj.room_id) & (d >= self.cfg.goal_min_distance)
            ok &= d <= self.cfg.goal_max_distance
            idx = np.flatnonzero(ok)
            if len(idx):
                out.append((obj, idx))
        return out

    def draw(self) -> tuple[ObjectSpec, np.ndarray, np.ndarray, float] | None:
        """(target, goal, path [N, 2], geodesic) or None when this try failed."""
        if not self.goal_sets:
            return None
        obj, idx = self.goal_sets[int(self.rng.integers(len(self.goal_sets)))]
        gi = int(idx[int(self.rng.integers(len(idx)))])
        goal = self.centres[gi]
        field = self.grid.geodesic_field(tuple(goal))
        d = field.distance[self.cells[:, 0], self.cells[:, 1]]
        ok = (self.cell_rooms != obj.room_id) & (d >= self.cfg.min_geodesic)
        ok &= d <= self.cfg.max_geodesic
        starts = np.flatnonzero(ok)
        if len(starts) == 0:
            return None
        weights = d[starts] ** self.cfg.distance_bias
        si = int(self.rng.choice(starts, p=weights / weights.sum()))
        if (si, gi) in self.seen:
            return None
        start = self.centres[si]
        geo = field.distance_at(tuple(start))
        path = self._path(tuple(start), tuple(goal), geo)
        if len(path) < 2:
            return None
        if not (self.cfg.min_geodesic <= geo <= self.cfg.max_geodesic):
            return None
        self.seen.add((si, gi))
        return obj, goal, path, float(geo)

    def _path(
        self, start: tuple[float, float], goal: tuple[float, float], geo: float
    ) -> np.ndarray:
        """The clear path, or the shortest one where keeping clear costs too much length."""
        if self.cfg.path_margin > 0:
            clear = np.asarray(
                self.grid.clear_path(start, goal, margin=self.cfg.path_margin), dtype=float
            )
            if len(clear) >= 2 and path_length(clear) <= geo * (1 + self.cfg.max_length_mismatch):
                return clear
        return np.asarray(self.grid.shortest_path(start, goal), dtype=float)


def _check_lengths(locations: np.ndarray, goal: np.ndarray, geo: float, cfg: EpisodeConfig) -> bool:
    """The gt path to the goal (its locations, then the last short gap, as :func:`gt_length`
    with ``goal``) is within ``max_length_mismatch`` of the geodesic."""
    gt_len = path_length(locations) + math.dist(tuple(locations[-1]), tuple(goal))
    return abs(gt_len - geo) <= cfg.max_length_mismatch * geo


def _build(
    spec: HouseSpec,
    grid: NavGrid,
    drawn: tuple[ObjectSpec, np.ndarray, np.ndarray, float],
    episode_id: int,
    rng: np.random.Generator,
    cfg: EpisodeConfig,
) -> GeneratedEpisode | None:
    obj, goal, path, geo = drawn
    if grid.room_at(tuple(path[0])) == grid.room_at(tuple(goal)):
        return None
    heading = float(rng.uniform(-math.pi, math.pi))
    followed = follow_path(path, heading, grid)
    if followed is None:  # rare: the follower could not keep to the grid
        return None
    locations, actions = followed
    if not _check_lengths(locations, goal, geo, cfg):
        return None
    analysis = analyse_route(spec, path, heading, obj)
    nodes = reference_nodes(analysis, path, cfg)
    written = compose_instruction(analysis.description, rng)
    start3 = _vec3(path[0])
    info: dict[str, Any] = {
        "geodesic_distance": geo,
        "house_id": spec.house_id,
        "target": {
            "object_id": obj.object_id,
            "category": obj.category,
            "room": spec.room(obj.room_id).kind,
            "relation": analysis.description.target.relation,
        },
        "instruction_facts": {
            "turns": list(written.turns),
            "landmarks": list(written.landmarks),
            "rooms": list(written.rooms),
        },
    }
    episode = Episode(
        episode_id=str(episode_id),
        trajectory_id=episode_id,
        scene_id=spec.scene_id,
        start_position=start3,
        start_rotation=quaternion_from_heading(heading),
        goals=(Goal(_vec3(goal), GOAL_RADIUS),),
        instruction=Instruction(written.text, encode_instruction(written.text)),
        geodesic_distance=geo,
        reference_path=tuple(_vec3(p) for p in nodes),
        info=info,
        id_is_int=True,
    )
    gt = GroundTruthPath(
        episode_id=str(episode_id),
        locations=tuple(_vec3(p) for p in locations),
        actions=tuple(actions),
        forward_steps=len(locations) - 1,
    )
    return GeneratedEpisode(episode, gt, analysis)


def house_episodes(
    spec: HouseSpec,
    count: int,
    *,
    first_id: int = 0,
    grid: NavGrid | None = None,
    cfg: EpisodeConfig | None = None,
) -> list[GeneratedEpisode]:
    """``count`` episodes in one house, ids from ``first_id``; fewer if the house cannot give
    them (too small for 5 m between rooms)."""
    cfg = cfg or EpisodeConfig()
    grid = grid or NavGrid(spec)
    rng = np.random.default_rng(np.random.SeedSequence([EPISODE_STREAM, spec.seed % 2**63]))
    sampler = _HouseSampler(spec, grid, cfg, rng)
    out: list[GeneratedEpisode] = []
    tries = 0
    while len(out) < count and tries < cfg.attempts_per_episode * count:
        tries += 1
        drawn = sampler.draw()
        if drawn is None:
            continue
        built = _build(spec, grid, drawn, first_id + len(out), rng, cfg)
        if built is not None:
            out.append(built)
    return out


def _default_generate(seed: int) -> HouseSpec:
    from himemvln.envs.house.generate import generate_house

    return generate_house(seed)


def generate_split(
    house_seeds: Iterable[int],
    num_houses: int,
    per_house: int,
    *,
    cfg: EpisodeConfig | None = None,
    generate: Callable[[int], HouseSpec] | None = None,
    progress: Callable[[int], None] | None = None,
) -> GeneratedSplit:
    """Episodes in the first ``num_houses`` houses of ``house_seeds`` that give ``per_house``
    each (a house that cannot is skipped, with a log line); ``progress(n)`` after each house."""
    make = generate or _default_generate
    episodes: list[Episode] = []
    gt: dict[str, GroundTruthPath] = {}
    houses: dict[str, HouseSpec] = {}
    for seed in house_seeds:
        if len(houses) >= num_houses:
            break
        spec = make(seed)
        got = house_episodes(spec, per_house, first_id=len(episodes), cfg=cfg)
        if len(got) < per_house:
            log.info(
                "house %s (seed %d) gave %d of %d episodes; skipped",
                spec.house_id,
                seed,
                len(got),
                per_house,
            )
            continue
        houses[spec.house_id] = spec
        for g in got:
            episodes.append(g.episode)
            gt[g.episode.episode_id] = g.ground_truth
        if progress is not None:
            progress(len(houses))
    if len(houses) < num_houses:
        raise EnvError(
            f"only {len(houses)} of {num_houses} houses gave {per_house} episodes each from the "
            "seeds given; use more seeds or fewer episodes per house"
        )
    return GeneratedSplit(tuple(episodes), gt, houses)


def write_split(split: GeneratedSplit, out_dir: str | Path, name: str) -> SplitPaths:
    """Write ``{name}.json.gz``, ``{name}_gt.json.gz`` and ``houses/<id>.json`` in ``out_dir``."""
    from himemvln.datasets.r2r import save_episodes, save_ground_truth

    out = Path(out_dir)
    houses_dir = out / "houses"
    houses_dir.mkdir(parents=True, exist_ok=True)
    for house_id, spec in sorted(split.houses.items()):
        spec.save(houses_dir / f"{house_id}.json")
    episodes_path = out / f"{name}.json.gz"
    gt_path = out / f"{name}_gt.json.gz"
    save_episodes(episodes_path, split.episodes, instruction_vocab=vocabulary_json())
    save_ground_truth(gt_path, split.ground_truth)
    return SplitPaths(episodes_path, gt_path, houses_dir)


def generator_stamp() -> str:
    """Changes whenever the generated files may: a hash of the source of this module, the
    route and instruction modules, the whole house package and the shared grid, with the
    version numbers."""
    from himemvln.envs.house import spec as spec_module

    here = Path(__file__).resolve().parent
    sources = [here / "instructions.py", here / "route.py", here / "house_episodes.py"]
    sources += sorted(Path(spec_module.__file__).resolve().parent.glob("*.py"))
    sources.append(here.parent / "envs" / "grid.py")  # the marching and paths under NavGrid
    sources.append(here.parent / "language" / "directions.py")  # the writer's turn bands
    sources.append(here.parent / "language" / "rooms.py")  # the writer's room names
    digest = hashlib.sha1()
    for src in sources:
        digest.update(src.name.encode())
        digest.update(src.read_bytes())
    return (
        f"episodes-v{GENERATOR_VERSION}/spec-v{spec_module.SPEC_VERSION}/"
        f"src-{digest.hexdigest()[:16]}"
    )


def gt_length(gt: GroundTruthPath, goal: Sequence[float] | None = None) -> float:
    """Floor-plane length of a gt path (metres); with the episode's ``goal`` (x, y, z), of the
    path to it: the locations, then the last short gap (the follower stops within ~0.15 m)."""
    pts = np.array([(p[0], p[2]) for p in gt.locations], dtype=float)
    length = float(arc_lengths(pts)[-1]) if len(pts) > 1 else 0.0
    if goal is not None and len(pts):
        length += math.dist(tuple(pts[-1]), (float(goal[0]), float(goal[2])))
    return length
