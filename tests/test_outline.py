"""Outline completion: broken faces are extended, openings with reveals are not."""
import cv2
import numpy as np

from xsection_addon.core.section.bridges import bridges, draw, free_ends, supported
from xsection_addon.core.section.fill import find_holes


def wall(gap=None, corner_gap=False, door=False):
    """A 0.6 m thick wall outline (30 px at 2 cm) 6 m long, in a frame with a room beside it."""
    img = np.zeros((200, 400), np.uint8)
    top, bot, left, right = 40, 70, 40, 340
    img[top, left:right + 1] = img[bot, left:right + 1] = 255
    img[top:bot + 1, left] = img[top:bot + 1, right] = 255
    img[bot:180, 60] = img[bot:180, 320] = img[180, 60:321] = 255     # a room below
    if gap:
        img[top, gap[0]:gap[1]] = 0
    if corner_gap:
        img[top, right - 8:right + 1] = 0
        img[top:top + 8, right] = 0
    if door:    # a doorway through the wall with both reveals scanned
        img[top, 150:200] = img[bot, 150:200] = 0
        img[top:bot + 1, 150] = img[top:bot + 1, 199] = 255
    return img


def cavity_filled(img):
    segs, _ = bridges(img, 0.02, max_gap=2.5, max_side=0.6, max_cap=1.2)
    outline = np.maximum(img, draw(segs, img.shape))
    holes, _ = find_holes(outline, 0.02, "inscribed", max_wall=1.2, leak_gap=0.0)
    return holes, segs


def test_straight_gap_in_a_face_is_bridged():
    img = wall(gap=(120, 200))                 # 1.6 m of the outer face missing
    assert find_holes(img, 0.02, "inscribed", max_wall=1.2, leak_gap=0.0)[0][55, 250] == 0
    pos, dirs, straight = free_ends(img, 15, 12)
    assert len(pos) == 2 and np.allclose(np.abs(dirs[:, 0]), 1, atol=0.05) and straight.all()
    holes, segs = cavity_filled(img)
    assert holes[55, 250] == 255 and holes[55, 160] == 255        # the whole wall core
    assert holes[120, 200] == 0                                    # not the room
    assert supported(segs, holes).any()


def test_corner_gap_is_closed_by_meeting_extensions():
    holes, segs = cavity_filled(wall(corner_gap=True))
    assert holes[55, 250] == 255 and len(segs) == 2


def test_extensions_meeting_at_a_sharp_angle_draw_no_wedge():
    """Two straight faces converging at 40 degrees: extended, they would meet and close a
    triangle (a wedge) that no wall has; a corner is only completed at 60-120 degrees."""
    def segments(angle):
        img = np.zeros((260, 320), np.uint8)
        m = np.array([200.0, 200.0])                                  # where the extensions meet
        cv2.line(img, (60, 200), (160, 200), 255, 2)                  # ends 40 px before m
        d = np.array([np.cos(np.radians(angle)), -np.sin(np.radians(angle))])
        a, b = m + 40 * d, m + 140 * d                                # ends 40 px before m too
        cv2.line(img, tuple(int(x) for x in a), tuple(int(x) for x in b), 255, 2)
        return [s for s in bridges(img, 0.02, 2.5, 0.6, 1.2)[0] if s.kind == "corner"]
    assert len(segments(90)) == 2                                     # a hidden right corner: closed
    assert not segments(140)                                          # 40 degrees: no wedge


def test_a_spur_is_not_extended_side_on():
    """A short crooked spur off a wall (a blob's edge, a cable) is no straight face: its
    extension would meet the next wall side-on and enclose a wedge."""
    img = np.zeros((200, 300), np.uint8)
    cv2.line(img, (10, 150), (290, 150), 255, 2)                      # a wall
    pts = np.array([[150, 148], [153, 140], [149, 133], [154, 127], [150, 120]], np.int32)
    cv2.polylines(img, [pts], False, 255, 2)                          # a crooked spur up from it
    cv2.line(img, (10, 100), (290, 100), 255, 2)                      # the next wall, 0.2 m above
    segs, _ = bridges(img, 0.02, 2.5, 0.6, 1.2)
    assert not [s for s in segs if s.kind == "side"]


def test_doorway_with_reveals_has_no_free_ends():
    img = wall(door=True)
    assert len(free_ends(img, 15)[0]) == 0
    holes, segs = cavity_filled(img)
    assert segs == [] and holes[55, 175] == 0 and holes[55, 100] == 255


def test_nothing_to_meet_means_no_extension():
    img = np.zeros((100, 300), np.uint8)
    img[50, 20:120] = 255                      # a lone line
    segs, loose = bridges(img, 0.02, max_gap=1.0)
    assert segs == [] and len(loose) == 2


def test_wall_end_without_its_end_face_is_capped():
    img = np.zeros((120, 400), np.uint8)
    img[40, 20:300] = img[70, 20:300] = 255    # two faces, the right end face not scanned
    img[40:71, 20] = 255
    img[70:110, 200] = img[110, 200:390] = img[70:111, 390] = 255   # something beside, no cavity
    segs, loose = bridges(img, 0.02, max_gap=1.0, max_side=0.6, max_cap=1.2)
    outline = np.maximum(img, draw(segs, img.shape))
    holes, _ = find_holes(outline, 0.02, "inscribed", max_wall=1.2, leak_gap=0.0)
    assert holes[55, 150] == 255


def test_a_wall_end_beside_an_arc_is_not_capped():
    """A wall face ending beside the end of an arc (a door leaf's swing, a curved
    cupboard) that points the same way: no second face runs along the wall, so the two
    ends get no cap and no wedge between them is filled."""
    img = np.zeros((200, 300), np.uint8)
    img[20:120, 60] = 255                                  # a face running down, ending at y=120
    cv2.ellipse(img, (60, 120), (30, 30), 0, -90, 0, 255, 1)   # an arc from (60, 90) to (90, 120)
    img[20, 60:200] = 255
    segs, _ = bridges(img, 0.02, max_gap=1.0, max_side=0.6, max_cap=1.2)
    assert not [s for s in segs if s.kind == "cap"]
    outline = np.maximum(img, draw(segs, img.shape))
    holes, _ = find_holes(outline, 0.02, "inscribed", max_wall=1.2, leak_gap=0.0)
    assert not holes[100:120, 62:88].any()


def test_a_wall_end_whose_other_face_stops_short_is_capped():
    """The two faces of a wall whose end was not scanned, one stopping 0.3 m short of the
    other (an occluded corner): they run side by side behind the shorter one, so the end
    is capped and the cavity filled."""
    img = np.zeros((120, 400), np.uint8)
    img[40, 20:300] = 255
    img[70, 20:285] = 255
    img[40:71, 20] = 255
    segs, _ = bridges(img, 0.02, max_gap=1.0, max_side=0.6, max_cap=1.2)
    assert [s for s in segs if s.kind == "cap"]
    outline = np.maximum(img, draw(segs, img.shape))
    holes, _ = find_holes(outline, 0.02, "inscribed", max_wall=1.2, leak_gap=0.0)
    assert holes[55, 150] == 255
