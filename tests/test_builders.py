from __future__ import annotations

import numpy as np

from ms_graspcorrect.tasks import builders


def test_holed_plate_area_and_no_box_in_hole():
    hole = builders.disc_hole(0.0, 0.0, 0.03)
    rect = builders.rect_hole(0.06, 0.0, 0.01, 0.02)
    boxes = builders.holed_plate_boxes(0.2, 0.1, 0.01, [hole, rect], cell=0.002)
    area = sum(4 * b.half[0] * b.half[1] for b in boxes)
    expected = 0.2 * 0.1 - np.pi * 0.03**2 - 0.02 * 0.04
    assert abs(area - expected) < 0.002 * 0.6  # within a cell-wide band around the outlines
    for b in boxes:
        x, y = b.center[0], b.center[1]
        assert not (hole(np.array(x), np.array(y)) or rect(np.array(x), np.array(y)))
    assert len(boxes) < 200  # merged, not one box per cell


def test_plate_without_holes_is_one_box():
    boxes = builders.holed_plate_boxes(0.1, 0.05, 0.01, [], cell=0.005)
    assert len(boxes) == 1
    assert np.allclose(boxes[0].half, (0.05, 0.025, 0.005))


def test_ring_walls_leave_the_hole_open():
    walls = builders.square_ring_boxes(0.035, 0.02, 0.01)
    for w in walls:
        inner_x = abs(w.center[0]) - w.half[0]
        inner_y = abs(w.center[1]) - w.half[1]
        assert max(inner_x, inner_y) >= 0.02 - 1e-9
