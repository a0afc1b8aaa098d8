"""Glyphs become visualization_msgs Markers field for field (no DDS)."""

from __future__ import annotations

import numpy as np
from std_msgs.msg import Header
from visualization_msgs.msg import Marker

from pliant_core.viz import needle_scene, shape_scene
from pliant_viz.markers import marker_msg


def test_every_glyph_kind_converts_with_its_points_pose_scale_and_colour() -> None:
    ring = 0.05 * np.column_stack([np.cos(np.arange(8)), np.sin(np.arange(8))])
    glyphs = shape_scene(ring, ring, ring[:3], ring, np.ones((8, 2))) + needle_scene(
        {"estimate": [0.0, 0.0, 0.05]}, None, [0, 0, 0.1], np.diag([1e-6, 2e-6, 3e-6]))
    h = Header(frame_id="world")
    kinds = set()
    for g in glyphs:
        m = marker_msg(g, h)
        kinds.add(m.type)
        assert (m.ns, m.id, m.action, m.header.frame_id) == (g.ns, g.id, Marker.ADD, "world")
        np.testing.assert_allclose(np.array([[p.x, p.y, p.z] for p in m.points]).reshape(-1, 3), g.points)
        assert (m.scale.x, m.scale.y, m.scale.z) == g.scale
        np.testing.assert_allclose([m.color.r, m.color.g, m.color.b, m.color.a], g.rgba, rtol=1e-6)
        o = m.pose.orientation
        np.testing.assert_allclose([m.pose.position.x, m.pose.position.y, m.pose.position.z, o.x, o.y, o.z, o.w],
                                   g.pose)
    assert kinds == {Marker.LINE_STRIP, Marker.SPHERE_LIST, Marker.ARROW, Marker.SPHERE}
