"""Depth encodings: HHA on hand-made scenes, JET's range, the raw channel and the one depth-input function."""

from __future__ import annotations

import json

import numpy as np
import pytest

from depthseg.encodings import DepthEncoding, depth_input, encode, encode_depth, encode_torch, hha, jet, jet_inverse
from depthseg.encodings.fill import fill_holes
from depthseg.encodings.hha import HHA_DRIVING, HHAParams, estimate_gravity, gravity_direction, plane_normals
from depthseg.encodings.jet import jet_colormap, normalise
from depthseg.errors import DepthsegError
from depthseg.io.depth_png import write_depth_png

H, W = 96, 320
K = np.array([[250.0, 0.0, 160.0], [0.0, 250.0, 40.0], [0.0, 0.0, 1.0]])
CAMERA_HEIGHT = 1.65


def _rays() -> np.ndarray:
    """``[H, W, 3]`` (x/z, y/z, 1) of every pixel."""
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)


def _plane_depth(normal, offset: float, far: float = 60.0) -> np.ndarray:
    """Depth of the plane ``normal . P = offset`` along each ray, ``far`` where the ray misses it (or beyond)."""
    denom = _rays() @ np.asarray(normal, np.float64)
    with np.errstate(divide="ignore"):
        z = np.where(denom > 1e-6, offset / denom, far)
    return np.minimum(z, far).astype(np.float32)


def test_flat_road_at_camera_height_gives_zero_height_and_floor_angle():
    depth = _plane_depth([0.0, 1.0, 0.0], CAMERA_HEIGHT, far=60.0)  # road 1.65 m below, a wall at 60 m beyond
    road = depth < 59.0
    road[:, :12] = road[:, -12:] = False  # windows clipped by the image border fit fewer points
    road[-4:] = False
    road &= np.roll(road, 4, axis=0)  # and the 7x7 windows across the road's far edge fit both surfaces
    for ground in ("camera", "estimate", "minimum"):
        params = HHAParams(ground=ground, camera_height=CAMERA_HEIGHT)
        out = hha(depth, K, params)
        assert np.abs(out[..., 1][road].astype(int)).max() <= 1, ground     # height above ground ~0
        assert np.abs(out[..., 2][road].astype(int) - 38).max() <= 1, ground  # angle 0 + 38
    np.testing.assert_allclose(gravity_direction(depth, K), [0.0, 1.0, 0.0], atol=1e-4)  # gravity vertical
    # the reference estimate (every 21x21 normal) is off by a fraction of a degree here (road-wall edge)
    assert estimate_gravity(plane_normals(depth, K, 21)) @ [0.0, 1.0, 0.0] > np.cos(np.radians(1.0))


def test_wall_gives_ninety_degrees_and_heights_along_it():
    depth = np.full((H, W), 10.0, np.float32)  # a wall facing the camera 10 m ahead
    out = hha(depth, K, HHAParams(gravity="camera", camera_height=CAMERA_HEIGHT))
    inner = out[8:-8, 8:-8]
    assert np.abs(inner[..., 2].astype(int) - 128).max() <= 1
    # height above the ground of row v: camera height - Y, Y = (v - cy) Z / fy; in 5 cm steps
    v = np.arange(H)
    expected = (CAMERA_HEIGHT - (v - K[1, 2]) * 10.0 / K[1, 1]) / HHA_DRIVING.height_unit
    np.testing.assert_allclose(out[:, W // 2, 1], np.clip(np.rint(expected), 0, 255), atol=1)
    # disparity channel: 765 / 10 m
    assert np.all(out[..., 0] == round(765 / 10.0))


def test_tilted_camera_gravity_is_recovered():
    pitch = np.radians(4.0)
    up = np.array([0.0, np.cos(pitch), np.sin(pitch)])  # the road's normal in a pitched camera's frame
    depth = _plane_depth(up, CAMERA_HEIGHT, far=60.0)
    wall = _plane_depth([0.0, -np.sin(pitch), np.cos(pitch)], 25.0, far=1e9)  # a wall 25 m ahead, vertical
    depth = np.minimum(depth, wall)
    g = gravity_direction(depth, K)
    assert np.degrees(np.arccos(np.clip(g @ up, -1, 1))) < 0.01
    noisy = depth * (1 + 0.01 * np.random.default_rng(0).standard_normal(depth.shape)).astype(np.float32)
    assert np.degrees(np.arccos(np.clip(gravity_direction(noisy, K) @ up, -1, 1))) < 0.5  # 1 % depth noise
    out = hha(depth, K, HHAParams(ground="estimate"))
    road = depth < np.minimum(wall, 60.0) - 0.5
    road[:, :12] = road[:, -12:] = False
    road[-4:] = False
    assert np.median(out[..., 1][road]) <= 1 and abs(np.median(out[..., 2][road]) - 38) <= 1


def test_hha_missing_pixels_and_bad_params():
    depth = np.zeros((H, W), np.float32)
    assert hha(depth, K).max() == 0
    with pytest.raises(ValueError, match="ground"):
        HHAParams(ground="lowest")
    with pytest.raises(ValueError, match="odd"):
        HHAParams(normal_window=8)


def test_jet_round_trips_its_range():
    t = np.linspace(0.0, 1.0, 1001, dtype=np.float32)
    np.testing.assert_allclose(jet_inverse(jet_colormap(t)), t, atol=1e-5)
    np.testing.assert_allclose(jet_inverse((jet_colormap(t) * 255).round().astype(np.uint8)), t, atol=1.5 / 255)
    near, far = 2.0, 80.0
    z = np.array([[near, far, 0.0, 1.0, 500.0, 8.0]], np.float32)
    inv = normalise(z, "inverse", near, far)
    np.testing.assert_allclose(inv[0, :5], [1.0, 0.0, 0.0, 1.0, 0.0], atol=1e-6)  # missing = far, clipped ends
    np.testing.assert_allclose(inv[0, 5], (1 / 8 - 1 / far) / (1 / near - 1 / far), rtol=1e-5)
    lin = normalise(z, "depth", near, far)
    np.testing.assert_allclose(lin[0, :5], [0.0, 1.0, 1.0, 0.0, 1.0], atol=1e-6)
    depth = np.linspace(near, far, 50, dtype=np.float32)[None]
    for mode in ("inverse", "depth"):
        back = jet_inverse(jet(depth, mode, near, far))
        np.testing.assert_allclose(back, normalise(depth, mode, near, far), atol=1.5 / 255)
    assert tuple(jet(np.array([[near]]))[0, 0]) == (128, 0, 0)  # inverse mode: near is dark red


def test_encode_torch_matches_numpy():
    torch = pytest.importorskip("torch")
    depth = np.random.default_rng(0).uniform(1.0, 90.0, (1, 8, 12)).astype(np.float32)
    depth[0, 0, 0] = 0.0
    for enc in (DepthEncoding(name="jet"), DepthEncoding(name="jet", jet_mode="depth"), DepthEncoding(name="depth")):
        want = encode(depth[0], K, enc)
        got = encode_torch(torch.from_numpy(depth)[None], enc)[0].numpy()
        np.testing.assert_allclose(got, want, atol=2.6 / 255 / 0.224)  # t quantised to 8 bits: colour slope 4
    with pytest.raises(ValueError, match="hha"):
        encode_torch(torch.ones(1, 1, 4, 4), DepthEncoding(name="hha"))


def test_fill_holes_keeps_valid_pixels():
    depth = np.full((H, W), 12.0, np.float32)
    depth[40:50, 100:130] = 0.0
    depth[::7, ::5] = 11.0
    filled = fill_holes(depth)
    assert (filled > 0).all()
    keep = depth > 0
    np.testing.assert_array_equal(filled[keep], depth[keep])
    np.testing.assert_array_equal(fill_holes(depth, "none"), depth)


def _tiny_dataset(root, depth: np.ndarray):
    (root / "calib").mkdir(parents=True)
    (root / "calib" / "f1.json").write_text(json.dumps({"K": K.tolist(), "baseline": 0.54,
                                                        "image_size": [W, H]}))
    (root / "depth" / "sgbm").mkdir(parents=True)
    write_depth_png(root / "depth" / "sgbm" / "f1.png", depth)


def test_depth_input_shapes_fill_and_warp(tmp_path):
    depth = _plane_depth([0.0, 1.0, 0.0], CAMERA_HEIGHT, far=50.0)
    depth[30:40, 50:70] = 0.0  # a hole
    _tiny_dataset(tmp_path, depth)
    for name, c in (("hha", 3), ("jet", 3), ("depth", 1)):
        x = depth_input(tmp_path, "f1", "sgbm", name)
        assert x.shape == (c, H, W) and x.dtype == np.float32 and np.isfinite(x).all()
    enc = DepthEncoding(name="depth")
    x = depth_input(tmp_path, "f1", "sgbm", enc)
    assert (x[0, 30:40, 50:70] > 0).all()  # the hole was filled before encoding
    np.testing.assert_allclose(x, encode_depth(depth, K, enc), atol=1 / 256 / 20)  # PNG: 1/256 m
    assert "IP-Basic" in enc.describe()

    def half(d, k):  # a nearest 2x downscale, as the augmentation would
        k2 = k.copy()
        k2[:2] /= 2.0
        return d[::2, ::2], k2

    assert depth_input(tmp_path, "f1", "sgbm", "hha", warp=half).shape == (3, H // 2, W // 2)


def test_depth_input_missing_map_names_file_and_command(tmp_path):
    _tiny_dataset(tmp_path, np.ones((H, W), np.float32))
    with pytest.raises(DepthsegError, match=r"f2\.png.*depthseg depth --data .* --source sgbm"):
        depth_input(tmp_path, "f2", "sgbm", "hha")
    with pytest.raises(DepthsegError, match=r"no source folder 'scadc'.*depthseg depth"):
        depth_input(tmp_path, "f1", "scadc", "hha")
