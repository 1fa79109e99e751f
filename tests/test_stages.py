"""Each processing stage on hand-made images with known answers."""
import numpy as np
import pytest

from xsection_addon.core.errors import XSectionError
from xsection_addon.core.section.fill import find_holes, fill_holes, leaky_cavities
from xsection_addon.core.section.morphology import close, dilate, erode, extra_closing
from xsection_addon.core.section.post import PixelStats, denoise, ground_base, ground_profile, subpixel_trim
from xsection_addon.core.section.raster import Frame


def dashed_line(gap, length=200, h=60):
    img = np.zeros((h, length), np.uint8)
    img[30, :] = 255
    for start in range(10, length - 10, 20):
        img[30, start:start + gap] = 0
    return img


@pytest.mark.parametrize("k,n", [(1, 1), (1, 3), (2, 2), (3, 1)])
def test_closing_bridges_gaps_up_to_2nk(k, n):
    reach = k * n
    ok = close(dashed_line(2 * reach), k, n)
    assert ok[30, 10:190].all()
    broken = close(dashed_line(2 * reach + 1), k, n)
    assert not broken[30, 10:190].all()


def test_dilation_repeats_equal_one_big_square():
    img = np.zeros((50, 50), np.uint8)
    img[25, 25] = 255
    assert np.array_equal(dilate(img, 1, 3), dilate(img, 3, 1))
    assert (dilate(img, 2, 2) > 0).sum() == 81
    assert np.array_equal(erode(dilate(img, 1, 1), 1, 1), img)


def test_extra_closing_is_one_more_depth_one_round():
    img = dashed_line(4)
    once = close(img, 1, 1)
    assert not once[30, 10:190].all()
    assert extra_closing(close(img, 1, 1), 1)[30, 10:190].all() == close(once, 1, 1)[30, 10:190].all()


def test_bad_k_or_depth():
    with pytest.raises(XSectionError):
        dilate(np.zeros((3, 3), np.uint8), -1, 1)
    with pytest.raises(XSectionError):
        close(np.zeros((3, 3), np.uint8), 1, 1.5)


def plan_with_cavity_and_room(px=0.02):
    """A thick wall outline (cavity 0.6 m wide) beside a 3 m room, all in a frame."""
    img = np.zeros((400, 600), np.uint8)
    # outer ring of the wall: outline of a 0.6 m wide cavity (30 px) around a 3 m room
    img[50:350, 50] = img[50:350, 80] = img[50, 50:81] = img[349, 50:81] = 255
    # a room 3.6 m x 6 m enclosed by single lines
    img[50, 80:261] = img[349, 80:261] = img[50:350, 260] = 255
    return img


def test_inscribed_rule_fills_cavity_not_room():
    img = plan_with_cavity_and_room()
    holes, rep = find_holes(img, 0.02, "inscribed", max_wall=1.2)
    assert holes[200, 65] == 255        # inside the 0.6 m cavity
    assert holes[200, 180] == 0         # inside the 3 m room
    assert holes[10, 10] == 0           # outside (touches the frame)
    assert rep.enclosed == 2 and rep.filled == 1 and rep.kept == 1
    assert np.isclose(rep.filled_area_m2, 29 * 298 * 0.02 ** 2)
    assert rep.filled_area_m2 < 3.5
    filled = fill_holes(img, holes)
    assert filled[200, 65] == 255 and filled[200, 180] == 0


def test_area_rule_thesis():
    img = plan_with_cavity_and_room()
    holes, rep = find_holes(img, 0.02, "area", max_area=4.0)   # cavity 3.46 m², room 21.3 m²
    assert holes[200, 65] == 255 and holes[200, 180] == 0
    holes, _ = find_holes(img, 0.02, "area", max_area=3.0)
    assert holes[200, 65] == 0


def test_holes_touching_frame_never_filled():
    img = np.zeros((100, 100), np.uint8)
    img[20:80, 20] = img[20:80, 40] = img[20, 20:41] = 255   # open at the bottom? no: open to the frame below
    img[79, 20:41] = 0
    img[20:100, 20] = img[20:100, 40] = 255                   # channel running into the frame edge
    holes, rep = find_holes(img, 0.02, "inscribed", max_wall=1.2)
    assert holes.max() == 0 and rep.enclosed == 0


def test_none_rule_and_bad_rule():
    img = plan_with_cavity_and_room()
    assert find_holes(img, 0.02, "none")[0].max() == 0
    with pytest.raises(XSectionError):
        find_holes(img, 0.02, "flood")


def test_leaky_cavity_filled_but_doorway_and_room_not():
    img = plan_with_cavity_and_room()
    img[150:160, 80] = 0    # a 10 px (0.2 m) occlusion gap in the cavity's inner face
    holes, _ = find_holes(img, 0.02, "inscribed", max_wall=1.2)
    assert holes[200, 65] == 0          # plain rule: the cavity now leaks into the room
    leaky = leaky_cavities(img, 0.02, max_wall=1.2, leak_gap=0.4)
    assert leaky[200, 65] == 255 and leaky[100, 65] == 255
    assert leaky[200, 180] == 0 and leaky[10, 10] == 0
    holes, rep = find_holes(img, 0.02, "inscribed", max_wall=1.2, leak_gap=0.4)
    assert holes[200, 65] == 255 and rep.leaky_filled_area_m2 > 2.5


def test_denoise_removes_only_small_specks():
    img = np.zeros((100, 100), np.uint8)
    img[10:12, 10:12] = 255          # 4 px = 0.0016 m² at 2 cm
    img[50:70, 50:70] = 255          # 0.16 m²
    out, removed = denoise(img, 0.02, min_area=0.01)
    assert removed == 1 and out[11, 11] == 0 and out[60, 60] == 255
    assert img[11, 11] == 255        # pure: input untouched
    out, _ = denoise(img, 0.02, min_area=0, thesis_erosion=True)
    assert out[50, 60] == 0 and out[51, 60] == 255


def test_ground_profile_bridges_gaps_and_base_fills_below():
    h, w, px = 100, 300, 0.02
    img = np.zeros((h, w), np.uint8)
    ground_row = (70 + 0.05 * np.arange(w)).astype(int)
    img[ground_row, np.arange(w)] = 255
    img[:, 120:160] = 0                      # occluded under a bush (0.8 m)
    img[40:55, 125:155] = 255                # the bush itself, above the ground
    img[:, 250:300] = 0                      # beyond the scan: a gap wider than max_gap
    rows, bridged = ground_profile(img, px, max_gap=1.0)
    assert bridged == 40
    assert abs(rows[140] - ground_row[140]) <= 1
    assert rows[270] == -1
    out = ground_base(img, rows)
    assert out[90, 140] == 255 and out[60, 140] == 0 and out[99, 10] == 255 and out[99, 270] == 0
    assert out[45, 140] == 255               # the bush remains (it is section pixels)


def test_subpixel_trim_moves_boundary_to_true_surface():
    px = 0.1
    frame = Frame(0.0, 10.0, px, 100, 100)
    # a solid square whose true edges are at u = 2.04 and u = 7.96 (inside pixels 20 and 79)
    img = np.zeros((100, 100), np.uint8)
    img[20:80, 20:80] = 255
    v = 10.0 - (np.arange(20, 80) + 0.5) * px   # one point per row, at the row centre
    u_left = np.full_like(v, 2.04)     # pixel 20 centre at 2.05: inside the surface -> keep
    u_right = np.full_like(v, 7.96)    # pixel 79 centre at 7.95: inside -> keep
    out, cleared = subpixel_trim(img, frame, PixelStats.from_points(frame, np.r_[u_left, u_right], np.r_[v, v]))
    assert out[50, 20] == 255 and out[50, 79] == 255
    u_left = np.full_like(v, 2.08)     # centre 2.05 lies outside the surface -> clear
    u_right = np.full_like(v, 7.91)    # centre 7.95 outside -> clear
    out, cleared = subpixel_trim(img, frame, PixelStats.from_points(frame, np.r_[u_left, u_right], np.r_[v, v]))
    assert not out[25:75, 20].any() and not out[25:75, 79].any() and out[25:75, 21].all() and cleared >= 100


def test_pixel_stats_add_up_like_the_points():
    frame = Frame(0.0, 2.0, 0.1, 20, 20)
    rng = np.random.default_rng(0)
    u, v, d = rng.random(500) * 2, rng.random(500) * 2, rng.random(500).astype(np.float32) - 0.5
    whole = PixelStats.from_points(frame, u, v, d)
    a = PixelStats.from_points(frame, u[:200], v[:200], d[:200])
    b = PixelStats.from_points(frame, u[200:], v[200:], d[200:])
    for f in ("count", "sum_dx", "sum_dy", "sum_d"):
        assert np.allclose(getattr(whole, f), getattr(a, f) + getattr(b, f), atol=1e-5)
    assert whole.count.sum() == 500 and np.abs(whole.sum_dx).max() <= whole.count.max() * 0.5 + 1e-6


def test_oblique_band_is_trimmed_to_where_d_crosses_zero():
    # a face crossing a 0.5 m slab at 45 degrees: its points spread over a 0.5 m band in u;
    # the section at the plane (d = 0) is the band's middle
    px = 0.02
    frame = Frame(0.0, 2.0, px, 100, 100)
    rng = np.random.default_rng(1)
    d = rng.uniform(-0.25, 0.25, 20000)
    vv = rng.uniform(0.2, 1.8, 20000)
    uu = 1.0 + d                               # u of the face = 1.0 at d = 0
    img = np.zeros((100, 100), np.uint8)
    img[10:90, 20:int((1.25) / px)] = 255      # solid up to the band's far edge (u = 1.25)
    band = np.zeros_like(img)
    col = np.floor(uu / px).astype(int)
    band[np.clip(np.floor((2.0 - vv) / px).astype(int), 0, 99), np.clip(col, 0, 99)] = 255
    stats = PixelStats.from_points(frame, uu, vv, d.astype(np.float32))
    out, _ = subpixel_trim(img, frame, stats, thickness=0.5, band=band)
    edge = [np.flatnonzero(out[r] > 0).max() for r in range(30, 70)]
    assert abs(np.median(edge) * px - 1.0) <= 2 * px         # within two pixels of u = 1.0
    plain, _ = subpixel_trim(img, frame, PixelStats.from_points(frame, uu, vv))
    assert np.median([np.flatnonzero(plain[r] > 0).max() for r in range(30, 70)]) * px > 1.15


def test_context_fill_takes_the_pieces_both_neighbours_fill_between_two_free_ends():
    from xsection_addon.core.section.fill import context_fill
    filled = np.zeros((40, 60), np.uint8)
    filled[10:14, 5:25] = 255            # a wall broken by an occlusion between x = 25 and 35
    filled[10:14, 35:55] = 255
    filled[25:29, 5:20] = 255            # a wall that ends (one free end only)
    nb = filled.copy()
    nb[10:14, 25:35] = 255               # the slabs in front and behind show the face
    nb[25:29, 20:30] = 255
    loose = np.array([[24.5, 12.0], [35.5, 12.0], [20.5, 27.0]])
    got = context_fill(filled, [nb, nb.copy()], loose)
    assert got[10:14, 25:35].all()                       # two free ends on the piece: filled
    assert not got[25:29, 20:30].any()                   # one free end: left open
    assert not got[filled > 0].any()
    assert not context_fill(filled, [nb], loose).any()   # one neighbour: nothing agreed


def test_boundary_correction_keeps_a_thin_wall_that_reaches_the_plane():
    from xsection_addon.core.section.post import keep_evidence
    before = np.zeros((40, 60), np.uint8)
    before[5:35, 5:25] = 255              # a solid structure the correction keeps
    before[19:21, 25:58] = 255            # a wall seen from one side, joined to it
    trimmed = before.copy()
    trimmed[19:21, 27:58] = 0             # the correction clears the line (as if a band beyond)
    evidence = np.zeros_like(before)
    evidence[19:21, 25:58] = 255
    # without at-plane evidence the cleared line is a band beyond the cut: grey, not dropped
    out, beyond = keep_evidence(trimmed, before, evidence)
    assert not out[19:21, 30:58].any() and beyond[19:21, 30:58].all()
    # its points reach the plane: it is a structure in the cut and stays in the section
    at_plane = evidence > 0
    out, beyond = keep_evidence(trimmed, before, evidence, at_plane)
    assert out[19:21, 25:58].all() and not beyond.any()
    # a band whose points do not reach the plane still goes grey
    far = np.zeros_like(at_plane)
    out, beyond = keep_evidence(trimmed, before, evidence, far)
    assert not out[19:21, 30:58].any() and beyond[19:21, 30:58].all()
