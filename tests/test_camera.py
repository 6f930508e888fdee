"""Camera geometry against the projection models, depth model, and bad input."""

import math

import numpy as np
import pybullet
import pytest

from vunet_gym.envs import camera as camera_module
from vunet_gym.envs.camera import (
    VIEWS,
    Camera,
    fisheye_directions,
    project_fisheye,
    render_naive_fisheye,
)

CAM_POS = np.array([1.0, -0.5, 0.46])
CAM_YAW = 0.7
S, H = 128, 64

# name: (rgba, azimuth deg (left +), elevation deg, distance m)
MARKERS = {
    "red": ((1, 0, 0, 1), 15.0, 10.0, 3.0),  # nearly ahead, off-centre in the front face
    "green": ((0, 1, 0, 1), 60.0, 0.0, 3.0),  # 60 deg left, left face
    "blue": ((0, 0, 1, 1), -50.0, 35.0, 3.0),  # right and up, right face
    "yellow": ((1, 1, 0, 1), 20.0, 70.0, 3.0),  # high, up face
    "cyan": ((0, 1, 1, 1), 30.0, -55.0, 1.5),  # low, down face
    "magenta": ((1, 0, 1, 1), 160.0, 10.0, 3.0),  # behind on the left: back lens only
}


def _cam_dir(az_deg: float, el_deg: float) -> np.ndarray:
    az, el = math.radians(az_deg), math.radians(el_deg)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def _to_world(d: np.ndarray) -> np.ndarray:
    c, s = math.cos(CAM_YAW), math.sin(CAM_YAW)
    return np.array([c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]])


def _box(cid: int, half, pos, rgba) -> None:
    vis = pybullet.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=rgba,
                                     physicsClientId=cid)
    pybullet.createMultiBody(0, -1, vis, pos, physicsClientId=cid)


@pytest.fixture
def client():
    cid = pybullet.connect(pybullet.DIRECT)
    yield cid
    pybullet.disconnect(cid)


@pytest.fixture
def marker_views(client):
    """All four views of an empty (white) world with the coloured markers of MARKERS."""
    for rgba, az, el, dist in MARKERS.values():
        radius = 0.25 * dist / 3.0
        vis = pybullet.createVisualShape(pybullet.GEOM_SPHERE, radius=radius, rgbaColor=rgba,
                                         physicsClientId=client)
        pos = CAM_POS + dist * _to_world(_cam_dir(az, el))
        pybullet.createMultiBody(0, -1, vis, pos.tolist(), physicsClientId=client)
    cam = Camera(client, fisheye_size=S, equirect_height=H)
    return cam.render(CAM_POS, CAM_YAW, views=VIEWS)


def _blob(img: np.ndarray, rgba) -> tuple[float, float, int]:
    """Centroid (u, v) and pixel count of the pixels of a saturated colour."""
    hi = np.array(rgba[:3]) > 0.5
    mask = np.all(np.where(hi, img > 120, img < 60), axis=-1)
    v, u = np.nonzero(mask)
    return (u.mean() if len(u) else np.nan), (v.mean() if len(v) else np.nan), len(u)


def test_fisheye_directions_round_trip():
    dirs, valid = fisheye_directions(S, 190.0)
    assert dirs.shape == (S, S, 3) and valid.shape == (S, S)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=-1), 1.0)
    v, u = np.mgrid[0:S, 0:S]
    uv = project_fisheye(dirs[valid], S, 190.0)
    np.testing.assert_allclose(uv, np.stack([u[valid], v[valid]], -1), atol=1e-9)
    c = (S - 1) / 2
    np.testing.assert_allclose(project_fisheye(np.array([1.0, 0, 0]), S), [c, c])
    # Equidistant: 95 deg to the left is the left end of the lens circle; up is at the top.
    np.testing.assert_allclose(project_fisheye(_cam_dir(95, 0), S), [c - S / 2, c], atol=1e-9)
    np.testing.assert_allclose(project_fisheye(_cam_dir(0, 45), S), [c, c - S / 2 * 45 / 95])


@pytest.mark.parametrize("name", ["red", "green", "blue", "yellow", "cyan"])
def test_fisheye_marker_at_predicted_pixel(marker_views, name):
    rgba, az, el = MARKERS[name][:3]
    u, v, n = _blob(marker_views["fisheye"], rgba)
    assert n > 5, f"{name} marker not visible"
    np.testing.assert_allclose((u, v), project_fisheye(_cam_dir(az, el), S), atol=2.0)


def test_fisheye_left_is_left_and_up_is_up(marker_views):
    c = (S - 1) / 2
    green_u = _blob(marker_views["fisheye"], MARKERS["green"][0])[0]
    blue_u, blue_v, _ = _blob(marker_views["fisheye"], MARKERS["blue"][0])
    assert green_u < c - 20 and blue_u > c + 20 and blue_v < c - 10


@pytest.mark.parametrize("name", list(MARKERS))
def test_equirect_marker_at_predicted_pixel(marker_views, name):
    rgba, az, el = MARKERS[name][:3]
    u, v, n = _blob(marker_views["equirect"], rgba)
    assert n > 3, f"{name} marker not visible"
    lon, lat = -math.radians(az), math.radians(el)  # longitude grows to the right
    expected = ((lon / (2 * math.pi) + 0.5) * 2 * H - 0.5, (0.5 - lat / math.pi) * H - 0.5)
    np.testing.assert_allclose((u, v), expected, atol=2.0)


def test_marker_behind_only_in_back_lens(marker_views):
    rgba, az, el = MARKERS["magenta"][:3]
    assert _blob(marker_views["fisheye"], rgba)[2] == 0
    dual = marker_views["dual_fisheye"]
    assert _blob(dual[:, :S], rgba)[2] == 0
    u, v, n = _blob(dual[:, S:], rgba)
    assert n > 5
    # Back lens = the front model looking backward: camera frame rotated 180 deg about z.
    back = _cam_dir(az, el) * np.array([-1.0, -1.0, 1.0])
    np.testing.assert_allclose((u, v), project_fisheye(back, S), atol=2.0)
    assert u > (S - 1) / 2  # behind-left is on the back image's right
    np.testing.assert_array_equal(dual[:, :S], marker_views["fisheye"])


def test_black_outside_lens_circle(marker_views):
    v, u = np.mgrid[0:S, 0:S]
    r = np.hypot(u - (S - 1) / 2, v - (S - 1) / 2)
    for img in (marker_views["fisheye"], marker_views["dual_fisheye"][:, S:]):
        assert not img[r > S / 2 + 0.5].any()
        assert (img[r < S / 2 - 1.5] > 0).any(axis=-1).all()  # white sky / markers inside


def test_view_shapes_order_and_dtypes(client):
    cam = Camera(client, fisheye_size=64, equirect_height=32, depth_size=(40, 30))
    out = cam.render((0, 0, 0.46), 0.0, views=("depth", "dual_fisheye", "equirect", "fisheye"))
    assert list(out) == ["depth", "dual_fisheye", "equirect", "fisheye"]
    assert out["depth"].shape == (30, 40) and out["depth"].dtype == np.float32
    assert out["dual_fisheye"].shape == (64, 128, 3) and out["dual_fisheye"].dtype == np.uint8
    assert out["equirect"].shape == (32, 64, 3) and out["fisheye"].shape == (64, 64, 3)


def test_fisheye_renders_only_needed_face_parts(client, monkeypatch):
    calls = []
    real = pybullet.getCameraImage

    def spy(width, height, *args, **kwargs):
        calls.append((width, height, kwargs))
        return real(width, height, *args, **kwargs)

    monkeypatch.setattr(camera_module.pybullet, "getCameraImage", spy)
    face = 72
    Camera(client, face_size=face).render((0, 0, 0.46), 0.0, views=("fisheye",))
    assert len(calls) == 5  # front + four partial side faces, never the back face
    assert sum(w * h for w, h, _ in calls) < 4 * face**2  # about 3.7 faces' worth of pixels
    kw = calls[0][2]
    assert kw["renderer"] == pybullet.ER_TINY_RENDERER and kw["shadow"] == 0
    assert kw["flags"] == pybullet.ER_NO_SEGMENTATION_MASK and kw["physicsClientId"] == client


def test_fisheye_matches_naive_full_cube(client):
    _box(client, [5, 5, 0.05], [0, 0, -0.05], [0.5, 0.5, 0.5, 1])
    _box(client, [0.3, 0.3, 0.3], [2.5, 0.5, 0.3], [0.9, 0.2, 0.2, 1])
    _box(client, [0.3, 0.3, 0.6], [0.3, 1.5, 0.6], [0.2, 0.3, 0.9, 1])
    fast = Camera(client).render((0, 0, 0.46), 0.2)["fisheye"].astype(np.float64)
    naive = render_naive_fisheye(client, (0, 0, 0.46), 0.2).astype(np.float64)
    assert naive.shape == (S, S, 3)
    assert np.abs(fast - naive).mean() < 8.0  # same geometry; lighting and sampling differ


def _depth_scene(client, dropout: float = 0.03, seed: int = 0) -> np.ndarray:
    """Depth image (60, 80) facing +x from the origin: walls at 2 m (left half), 3 m
    (upper right quadrant) and 6 m (everything else)."""
    _box(client, [0.05, 5, 5], [2.05, 5, 0], [0.8, 0.8, 0.8, 1])
    _box(client, [0.05, 5, 5], [3.05, -5, 5.46], [0.8, 0.8, 0.8, 1])
    _box(client, [0.05, 20, 20], [6.05, 0, 0], [0.8, 0.8, 0.8, 1])
    cam = Camera(client, depth_size=(80, 60), depth_dropout=dropout, seed=seed)
    return cam.render((0, 0, 0.46), 0.0, views=("depth",))["depth"]


def test_depth_is_z_depth_in_range_with_noise_and_dropouts(client):
    d = _depth_scene(client)
    left, upper_right, lower_right = d[:, :38], d[:28, 42:], d[32:, 42:]
    valid = left[left > 0]
    assert abs(np.median(valid) - 2.0) < 0.03 * 2.0
    # z-depth, not ray length: the wall's image corners read 2 m too (rays there are 2.3 m).
    corners = np.concatenate([left[:3, :3].ravel(), left[-3:, :3].ravel()])
    assert np.all(np.abs(corners[corners > 0] - 2.0) < 0.05)
    assert 0.0 < np.std(valid) < 0.05  # Kinect noise at 2 m is ~6 mm
    assert abs(np.median(upper_right[upper_right > 0]) - 3.0) < 0.09
    assert not lower_right.any()  # the 6 m wall is out of range
    dropped = np.mean(left == 0)
    assert 0.005 < dropped < 0.08


def test_depth_noise_seeded(client):
    a = _depth_scene(client, seed=3)
    pybullet.resetSimulation(physicsClientId=client)
    b = _depth_scene(client, seed=3)
    pybullet.resetSimulation(physicsClientId=client)
    c = _depth_scene(client, seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_bad_input(client):
    cam = Camera(client)
    with pytest.raises(ValueError, match="equirect"):
        cam.render((0, 0, 0.46), 0.0, views=("fisheye", "panorama"))
    with pytest.raises(ValueError, match="views"):
        cam.render((0, 0, 0.46), 0.0, views="fisheye")
    with pytest.raises(ValueError, match="position"):
        cam.render((0, float("nan"), 0.46), 0.0)
    with pytest.raises(ValueError, match="position"):
        cam.render((0, 0), 0.0)
    with pytest.raises(ValueError, match="yaw"):
        cam.render((0, 0, 0.46), float("inf"))
    with pytest.raises(ValueError, match="yaw"):
        render_naive_fisheye(client, (0, 0, 0.46), float("nan"))
