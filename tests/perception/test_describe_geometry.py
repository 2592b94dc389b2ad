"""Candidate descriptions from geometry when a panorama names nothing (issue #22)."""

from __future__ import annotations

import dataclasses
import math

from himemvln.core.types import ObjectLabel
from himemvln.perception.describe import candidates_text, describe_candidates
from himemvln.perception.describe.geometry import has_labels
from himemvln.perception.describe.taggers import SimSemanticsTagger
from himemvln.perception.synthetic import render_panorama
from himemvln.perception.waypoints import DepthWaypointPredictor
from himemvln.perception.waypoints.freespace import FreeSpaceConfig, free_range_profile

from ._scenes import corridor, room_with_door


def _door_panorama():
    """In the bedroom, 2 m from its 1 m doorway (x = -2, z in [0, 1]), facing it."""
    return render_panorama(room_with_door(), (0.0, 0.5), math.pi / 2, depth_size=64)


def test_a_doorway_is_described_without_labels():
    pano = dataclasses.replace(_door_panorama(), labels={}, semantic=None)
    assert not has_labels(pano)
    through = describe_candidates(pano, DepthWaypointPredictor().predict(pano))[0]
    assert abs(through.angle) < math.radians(10) or abs(through.angle) > math.radians(350)
    facts = " ".join(through.geometry)
    assert "doorway-like opening 1.0 m wide 2.0 m ahead" in facts and "open floor" in facts


def test_an_unannotated_scan_is_described_by_geometry_through_the_sim_tagger():
    """A scan without annotation files: every pixel is id 0, labelled "nothing" (MeshEnv)."""
    pano = _door_panorama()
    pano = dataclasses.replace(pano, labels={0: ObjectLabel("nothing")}, semantic=pano.semantic * 0)
    through = describe_candidates(
        pano, DepthWaypointPredictor().predict(pano), SimSemanticsTagger()
    )[0]
    assert through.objects == () and through.room is None
    assert "doorway-like opening" in through.text()
    assert "nothing" not in through.text()


def test_a_labelled_panorama_keeps_its_descriptions():
    pano = _door_panorama()
    assert has_labels(pano)
    wps = DepthWaypointPredictor().predict(pano)
    assert all(d.geometry == () for d in describe_candidates(pano, wps))
    assert "open floor" not in candidates_text(describe_candidates(pano, wps))


def test_closed_floors_show_no_drop():
    """Drop-off handling changes nothing where every ray below the horizon meets the floor."""
    for scene, pose in ((room_with_door(), ((0.0, 0.5), 1.0)), (corridor(), ((0.0, -3.0), 0.3))):
        pano = render_panorama(scene, *pose, depth_size=64)
        on = free_range_profile(pano.depth, pano.hfov_deg, pano.max_depth, FreeSpaceConfig())
        off = free_range_profile(
            pano.depth, pano.hfov_deg, pano.max_depth, FreeSpaceConfig(no_return_drops=False)
        )
        assert (on == off).all()
