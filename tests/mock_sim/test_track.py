"""Track loading, the generated default map and the ego start (PROTOCOL.md §9)."""

from __future__ import annotations

import numpy as np

from mock_sim import frenet
from mock_sim.track import default_map_path, generate_map_text, load_track, parse_map_text


def test_generated_map_regenerates_byte_for_byte() -> None:
    assert default_map_path().read_text() == generate_map_text()


def test_generated_map_has_the_real_format_and_shape() -> None:
    text = default_map_path().read_text()
    assert not text.endswith("\n")
    rows = text.split("\n")
    assert len(rows) == 181
    assert all(len(r.split(" ")) == 5 for r in rows)
    data = parse_map_text(text)
    x, y, s, dx, dy = data.T
    assert s[0] == 0.0 and np.all(np.diff(s) > 0)
    assert np.allclose(np.hypot(dx, dy), 1.0, atol=1e-6)
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert area > 0  # counter-clockwise
    track = load_track()
    assert abs(track.max_s - 6945.554) < 15.0
    seg = np.stack([np.roll(x, -1) - x, np.roll(y, -1) - y], axis=1)
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    turn = np.angle(np.exp(1j * (heading - np.roll(heading, 1))))
    curvature = turn / ((track.seg_len + np.roll(track.seg_len, 1)) / 2)
    assert 0.005 < curvature.max() < 0.0075  # real map: 0.0069
    assert -0.007 < curvature.min() < 0.0
    # Normals point right of travel (outward): the segment direction rotated clockwise.
    right = np.stack([seg[:, 1], -seg[:, 0]], axis=1) / track.seg_len[:, None]
    assert np.all(np.sum(right * data[:, 3:5], axis=1) > np.cos(np.radians(8)))


def test_real_map_start_and_length(real_map_path) -> None:
    track = load_track(real_map_path)
    assert track.n == 181
    assert abs(track.max_s - 6945.554) < 1e-3
    assert (track.start_x, track.start_y) == (909.48, 1128.67)


def test_generated_map_start_is_lane_1_at_s_124_8() -> None:
    track = load_track()
    c = frenet.closest_waypoint(track, track.start_x, track.start_y)
    s, d = frenet.frenet_from_waypoint(track, track.start_x, track.start_y, c)
    assert abs(s - 124.8336) < 1e-3
    assert abs(d - 6.164833) < 1e-3


def test_parking_area_is_off_road_on_both_maps(real_map_path) -> None:
    from mock_sim.traffic import parking_positions

    px, py = parking_positions(12)
    for track in (load_track(), load_track(real_map_path)):
        for x, y in zip(px, py, strict=True):
            c = frenet.closest_waypoint(track, x, y)
            _, d = frenet.frenet_from_waypoint(track, x, y, c)
            assert d < -200.0
