"""Perception on real renders: accuracy vs the projection through K and T_world_cam, order
under in-plane rotation, explicit LOST when the target leaves the view, injected faults."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sim.geometry import look_at_optical
from sim.ik import solve_camera_ik
from sim.perception import DetectionStatus, DotExtractor, Faults
from sim.scene import Q_VIEW, default_T_world_target
from sim.targets import T_target_cam_facing, default_posts_target
from sim.world import World, WorldConfig

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def planar():
    w = World()
    yield w
    w.close()


@pytest.fixture(scope="module")
def posts():
    w = World(WorldConfig(target=default_posts_target()))
    yield w
    w.close()


def _go(world: World, T_world_cam: np.ndarray, q_init=Q_VIEW):
    res = solve_camera_ik(world.model, T_world_cam, q_init, q_rest=Q_VIEW)
    assert res.converged, (res.position_error, res.rotation_error)
    return world.reset(res.q, render=True)


def _poses(world: World):
    """Camera poses that see the whole target: distance, off-axis views, rolls."""
    T_wt = world.T_world_target
    d0 = world.config.target.T_target_cam_reference
    d = 0.9 if d0 is None else float(d0[2, 3])
    out = []
    for dist, roll in [(d, 0.0), (d - 0.2, 0.3), (d + 0.15, -0.5), (d, 0.8)]:
        out.append(T_wt @ T_target_cam_facing(dist, roll))
    for eye_t in [
        (0.15, 0.05, d),
        (-0.12, -0.1, d - 0.05),
        (0.0, -0.2, d + 0.05),
        (0.2, 0.0, d + 0.1),
    ]:
        eye = T_wt[:3, :3] @ np.array(eye_t) + T_wt[:3, 3]
        up = T_wt[:3, 1]
        out.append(look_at_optical(eye, T_wt[:3, 3], up=up))
    return out


@pytest.mark.parametrize("which", ["planar", "posts"])
def test_detection_matches_projection_through_K_and_pose(which, request):
    world: World = request.getfixturevalue(which)
    errs = []
    for T in _poses(world):
        obs = _go(world, T)
        proj = world.project_target()
        assert proj.in_view.all()
        # the observation's pose is the one the image was rendered from
        assert np.allclose(obs.T_world_cam, T, atol=1e-5)
        ex = DotExtractor(proj.pixels, (640, 480))
        det = ex.detect(obs.image)
        assert det.status is DetectionStatus.OK
        errs.append(np.linalg.norm(det.pixels - proj.pixels, axis=1))
    errs = np.concatenate(errs)
    print(
        f"{which}: detection vs projection over {len(errs)} points: mean {errs.mean():.3f} px, "
        f"max {errs.max():.3f} px"
    )
    assert errs.mean() < 0.2
    assert errs.max() < 0.5


def test_render_matches_state_after_step(planar):
    _go(planar, planar.T_world_cam_facing_target(0.9))
    obs0 = planar.observe()
    ex = DotExtractor(planar.project_target().pixels, (640, 480))
    det = ex.detect(obs0.image)
    for _ in range(5):
        obs = planar.step(np.array([0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 0.5]), render=True)
        det = ex.detect(obs.image, det)
        proj = planar.project_target()
        assert det.status is DetectionStatus.OK
        assert np.abs(det.pixels - proj.pixels).max() < 0.3  # not one step behind


@pytest.mark.parametrize("roll_deg", [0, 20, 45, 60, -45, -90])
def test_order_under_in_plane_rotation(planar, roll_deg):
    ref = planar.project_target(planar.T_world_cam_facing_target(0.9)).pixels  # s*, unrotated
    obs = _go(planar, planar.T_world_cam_facing_target(0.9, roll=math.radians(roll_deg)))
    proj = planar.project_target()
    det = DotExtractor(ref, (640, 480)).detect(obs.image)
    assert det.status is DetectionStatus.OK
    assert np.abs(det.pixels - proj.pixels).max() < 0.5  # each point is the right one


def test_order_under_rotation_posts_target(posts):
    tgt = posts.config.target
    T_ref = default_T_world_target() @ tgt.T_target_cam_reference
    ref = posts.project_target(T_ref).pixels
    T = T_ref @ np.block([[_rz(math.radians(50)), np.zeros((3, 1))], [np.zeros((1, 3)), 1]])
    obs = _go(posts, T)
    det = DotExtractor(ref, (640, 480)).detect(obs.image)
    assert det.status is DetectionStatus.OK
    assert np.abs(det.pixels - posts.project_target().pixels).max() < 0.5


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s, 0.0], [0.0, 1.0, 0.0, 0.0], [-s, 0.0, c, 0.0], [0, 0, 0, 1.0]])


def test_partly_out_of_view_is_lost_not_reordered(planar):
    T0 = planar.T_world_cam_facing_target(0.9)
    ref = planar.project_target(T0).pixels
    ex = DotExtractor(ref, (640, 480))
    obs = _go(planar, T0)
    det = ex.detect(obs.image)
    assert det.ok
    q = planar.q
    lost_seen = False
    for pan in np.radians(np.linspace(0.0, 42.0, 61)[1:]):  # ~5 px per frame, leftwards
        obs = _go(planar, T0 @ _ry(pan), q)
        q = planar.q
        det = ex.detect(obs.image, det)
        proj = planar.project_target()
        seen = det.seen
        # a seen point is the right point; a point not fully in the image is never "seen"
        assert np.abs(det.pixels[seen] - proj.pixels[seen]).max(initial=0) < 0.5
        assert not np.any(seen & ~proj.in_view)
        r_px = planar.K[0, 0] * planar.config.target.radii / proj.depths
        u, v = proj.pixels.T
        comfortable = (u - r_px > 10) & (u + r_px < 629) & (v - r_px > 10) & (v + r_px < 469)
        if not proj.in_view.all():
            assert np.isnan(det.pixels[~seen]).all()
            if det.status is DetectionStatus.UNMATCHED:  # < 3 points left: gives up, explicitly
                assert comfortable.sum() < 3
                break
            assert seen[comfortable].all()  # points well inside are not lost needlessly
            assert det.status is DetectionStatus.LOST and 0 < seen.sum() < 6
            lost_seen = True
    assert lost_seen
    # a first frame that does not see every point refuses to order anything
    first = ex.detect(obs.image)
    assert first.status is DetectionStatus.UNMATCHED and not first.seen.any()


def test_faults_are_seeded_and_explicit(planar):
    obs = _go(planar, planar.T_world_cam_facing_target(0.9))
    ref = planar.project_target().pixels
    clean = DotExtractor(ref, (640, 480)).detect(obs.image)
    noisy = DotExtractor(ref, (640, 480), faults=Faults(noise_std_px=0.5, dropped=(2,)))
    a = noisy.detect(obs.image, rng=np.random.default_rng(7))
    b = noisy.detect(obs.image, rng=np.random.default_rng(7))
    assert np.array_equal(a.pixels, b.pixels, equal_nan=True)
    assert a.status is DetectionStatus.LOST and not a.seen[2] and a.seen.sum() == 5
    d = np.linalg.norm(a.pixels[a.seen] - clean.pixels[a.seen], axis=1)
    assert 0.05 < d.mean() < 2.0
    with pytest.raises(ValueError):
        noisy.detect(obs.image)  # noise needs an explicit generator


def test_no_false_dots_in_a_view_without_target(planar):
    q = Q_VIEW.copy()
    q[0] += 1.2  # base turned: the camera sees the floor and the tables, not the target
    obs = planar.reset(q, render=True)
    assert not planar.project_target().in_view.any()
    ex = DotExtractor(
        planar.project_target(planar.T_world_cam_facing_target(0.9)).pixels, (640, 480)
    )
    det = ex.detect(obs.image)
    assert det.status is DetectionStatus.UNMATCHED and det.n_candidates == 0


def test_depth_image_gives_the_true_depth_of_each_dot(posts):
    """render_depth: metric Z along the optical axis at each dot's pixel equals its true depth."""
    tgt = posts.config.target
    _go(posts, posts.T_world_target @ tgt.T_target_cam_reference)
    depth = posts.render_depth()
    proj = posts.project_target()
    assert depth.shape == (480, 640)
    for (u, v), z in zip(proj.pixels, proj.depths):
        assert abs(float(depth[round(v), round(u)]) - z) < 2e-3, (u, v, z)


# --- synthetic images: which blobs count as dots, and how exact the centre is ------------
_S = 256  # cv2 drawing with shift=8: coordinates in 1/256 px


def _white(h=480, w=640):
    return np.full((h, w), 230, np.uint8)


def _disc(img, c, r):
    cv2.circle(img, (round(c[0] * _S), round(c[1] * _S)), round(r * _S), 20, -1, cv2.LINE_AA, 8)


def _polygon(img, pts):
    cv2.fillPoly(img, [np.round(np.asarray(pts) * _S).astype(np.int32)], 20, cv2.LINE_AA, 8)


def _extractor():
    return DotExtractor(np.array([[100.0, 100.0], [300.0, 120.0], [200.0, 300.0]]), (640, 480))


@pytest.mark.parametrize("r", [4.0, 7.3, 12.6])
def test_round_dot_centre_is_sub_pixel(r):
    """An anti-aliased disc (any sub-pixel position) is a dot, its centre within 0.05 px of
    the drawn centre, grey or RGB."""
    rng = np.random.default_rng(3)
    for _ in range(8):
        c = np.array([320.0, 240.0]) + rng.uniform(-0.5, 0.5, 2)
        img = _white()
        _disc(img, c, r)
        for im in (img, np.repeat(img[:, :, None], 3, axis=2)):
            found = _extractor().candidates(im)
            assert found.shape == (1, 2)
            assert np.linalg.norm(found[0] - c) < 0.05, (r, c, found)


@pytest.mark.parametrize("angle_deg", [0.0, 8.0, 20.0, 45.0])
def test_non_round_blobs_of_a_dots_area_are_not_dots(angle_deg):
    """Beside a round dot of area A: a square and a 3:1 ellipse of area A, a ring, at several
    rotations: only the dot is a candidate."""
    r = 8.0
    area = math.pi * r * r
    t = math.radians(angle_deg)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    img = _white()
    _disc(img, (120.3, 240.6), r)
    half = math.sqrt(area) / 2
    square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    _polygon(img, square @ rot.T + (260.2, 240.4))
    a, b = math.sqrt(3 * area / math.pi), math.sqrt(area / (3 * math.pi))
    u = np.linspace(0, 2 * math.pi, 180, endpoint=False)
    _polygon(img, np.c_[a * np.cos(u), b * np.sin(u)] @ rot.T + (400.7, 240.1))
    cv2.circle(img, (520 * _S, 240 * _S), 11 * _S, 20, 6, cv2.LINE_AA, 8)  # a ring
    found = _extractor().candidates(img)
    assert found.shape == (1, 2), found
    assert np.linalg.norm(found[0] - (120.3, 240.6)) < 0.05


def test_dot_cut_by_or_touching_the_border_is_not_a_dot():
    r = 7.0
    for c in [(4.0, 240.0), (320.0, 475.5), (8.4, 240.0), (635.0, 100.0)]:  # cut, or 0–2 px off
        img = _white()
        _disc(img, c, r)
        assert _extractor().candidates(img).shape == (0, 2), c
    img = _white()
    _disc(img, (20.0, 240.0), r)  # the same dot, clear of the border
    assert _extractor().candidates(img).shape == (1, 2)
