"""The synthetic world: ground truth consistency (warping, stereo), export layout, resume,
refusal of a mismatched folder, determinism, generated trajectories."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from hybrid_vo.errors import InputError
from hybrid_vo.geometry.camera import backproject, pixel_grid, project
from hybrid_vo.geometry.se3 import invert
from hybrid_vo.synth.export import VERSION, ensure_synthetic_sequence, export_sequence
from hybrid_vo.synth.rig import T_cam0_cam, kitti_intrinsics
from hybrid_vo.synth.render import Renderer
from hybrid_vo.synth.trajectory import CAMERA_HEIGHT_M, default_length, generate_trajectory
from hybrid_vo.synth.objects import car_mesh
from hybrid_vo.synth.world import MovingCar, build_world

T2, T3 = T_cam0_cam(2), T_cam0_cam(3)


@pytest.fixture(scope="module")
def scene():
    """A world along a generated trajectory, with one oncoming car in view, at 320x96."""
    poses = generate_trajectory("03", 60, seed=0)
    world = build_world(poses, seed=0, seq="03")
    mesh, _, _ = car_mesh(np.random.default_rng(1), 0.3)
    world.cars.append(MovingCar(mesh, -world.style.lane_width, -1, 10.0, 45.0))
    intr = kitti_intrinsics((320, 96))
    return poses, world, intr, Renderer(world, intr)


def _frames(scene, k):
    poses, world, intr, r = scene
    left, right = r.render_views([(poses[k] @ T2, poses[k + 1] @ T2), (poses[k] @ T3, None)], k * 0.1)
    nxt = r.render_views([(poses[k + 1] @ T2, None)], (k + 1) * 0.1)[0]
    return left, right, nxt


def _warp_error(img_k, img_k1, depth_k1, target_uv, target_z):
    """|img_k - img_k1 sampled at target_uv| per pixel, and the pixels seen in both frames."""
    H, W = depth_k1.shape
    mu, mv = target_uv[..., 0].astype(np.float32), target_uv[..., 1].astype(np.float32)
    warped = cv2.remap(img_k1.astype(np.float32), mu, mv, cv2.INTER_LINEAR)
    z_seen = cv2.remap(depth_k1, mu, mv, cv2.INTER_NEAREST)
    inside = (mu >= 0) & (mu <= W - 1) & (mv >= 0) & (mv <= H - 1)
    visible = inside & (target_z > 0) & (np.abs(z_seen - target_z) < 0.03 * target_z)
    return np.abs(warped - img_k.astype(np.float32)).mean(-1), visible


def test_warp_with_depth_and_pose_reproduces_static_pixels(scene):
    poses, world, intr, _ = scene
    k = 20
    left, _, nxt = _frames(scene, k)
    assert left.moving.sum() > 20, "the test car should be in view"
    T_rel = invert(poses[k + 1] @ T2) @ (poses[k] @ T2)  # camera k -> camera k+1
    X = backproject(left.depth, intr)
    uv, z = project(X @ T_rel[:3, :3].T + T_rel[:3, 3], intr)
    err, vis = _warp_error(left.rgb, nxt.rgb, nxt.depth, uv, np.where(left.depth > 0, z, 0))
    static = vis & ~left.moving
    assert static.mean() > 0.5
    assert np.median(err[static]) < 1.5
    assert np.percentile(err[static], 90) < 8.0
    # the check is sensitive: 10 cm too much forward motion is visible on textured pixels
    grey = cv2.cvtColor(left.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    textured = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1)) > 20
    T_bad = T_rel.copy()
    T_bad[2, 3] -= 0.1
    uvb, zb = project(X @ T_bad[:3, :3].T + T_bad[:3, 3], intr)
    err_b, vis_b = _warp_error(left.rgb, nxt.rgb, nxt.depth, uvb, np.where(left.depth > 0, zb, 0))
    good = static & textured
    bad = vis_b & ~left.moving & textured
    assert good.sum() > 1000
    assert np.median(err_b[bad]) > 1.5 * np.median(err[good])


def test_flow_is_exact_for_static_pixels_and_warps_moving_ones(scene):
    poses, world, intr, _ = scene
    k = 20
    left, _, nxt = _frames(scene, k)
    T_rel = invert(poses[k + 1] @ T2) @ (poses[k] @ T2)
    uv, z = project(backproject(left.depth, intr) @ T_rel[:3, :3].T + T_rel[:3, 3], intr)
    grid = pixel_grid(intr.width, intr.height)
    static = (left.depth > 0) & ~left.moving
    assert np.abs(grid + left.flow - uv)[static].max() < 1e-3
    # moving pixels do not follow the camera motion alone
    assert np.abs(grid + left.flow - uv)[left.moving].max() > 0.5
    # warping with the flow reproduces static and moving pixels (visibility from a depth check
    # where the depth the point should have in k+1 is known: static pixels; moving ones
    # are checked without it)
    err, vis = _warp_error(left.rgb, nxt.rgb, nxt.depth, grid + left.flow, np.where(static, z, 0))
    assert np.median(err[vis]) < 1.5
    mu = (grid + left.flow)[..., 0].astype(np.float32)
    mv = (grid + left.flow)[..., 1].astype(np.float32)
    lands_on_car = cv2.remap(nxt.moving.astype(np.uint8), mu, mv, cv2.INTER_NEAREST) > 0
    car = left.moving & lands_on_car
    assert car.sum() > 10 and lands_on_car[left.moving].mean() > 0.8
    warped = cv2.remap(nxt.rgb.astype(np.float32), mu, mv, cv2.INTER_LINEAR)
    err_car = np.abs(warped - left.rgb.astype(np.float32)).mean(-1)[car]
    assert np.median(err_car) < 6.0
    # sky: rotation-only flow of points at infinity
    sky = left.depth == 0
    R = (invert(poses[k + 1] @ T2) @ (poses[k] @ T2))[:3, :3]
    d = np.concatenate([grid, np.ones(grid.shape[:2] + (1,))], -1)
    d = np.stack([(d[..., 0] - intr.cx) / intr.fx, (d[..., 1] - intr.cy) / intr.fy, np.ones(grid.shape[:2])], -1)
    uv_inf, _ = project(d @ R.T, intr)
    assert np.abs(grid + left.flow - uv_inf)[sky].max() < 1e-3


def _written_calib(tmp_path, size):
    """The calib.txt the exporter writes at ``size``, read back."""
    from hybrid_vo.datasets.calib import read_odometry_calib
    from hybrid_vo.synth.rig import calib_text

    (tmp_path / "calib.txt").write_text(calib_text(size))
    return read_odometry_calib(tmp_path / "calib.txt")


def _measured_baseline(left, right, intr) -> float:
    """Stereo baseline (m) measured from the rendered views: the x shift of the left view's
    points that best maps them onto the right view's depth (median relative depth error)."""
    X = backproject(left.depth, intr)

    def err(b):
        uv, z = project(X + np.array([-b, 0.0, 0.0]), intr)
        z_right = cv2.remap(right.depth, uv[..., 0].astype(np.float32), uv[..., 1].astype(np.float32),
                            cv2.INTER_LINEAR)
        ok = (uv[..., 0] >= 0) & (uv[..., 0] <= intr.width - 1) & (left.depth > 0) & (left.depth < 30)
        return np.median(np.abs(z_right - z)[ok] / z[ok])

    bs = np.arange(0.30, 0.80, 0.001)
    return float(bs[int(np.argmin([err(b) for b in bs]))])


def test_depth_agrees_between_left_and_right_views(scene, tmp_path):
    poses, world, intr, _ = scene
    left, right, _ = _frames(scene, 20)
    # the baseline the rendered pair shows is the one calib.txt says
    calib = _written_calib(tmp_path, (intr.width, intr.height))
    assert abs(_measured_baseline(left, right, intr) - calib.baseline(2, 3)) < 0.003
    T_r_l = invert(T3) @ T2  # left camera in the right camera frame
    uv, z = project(backproject(left.depth, intr) @ T_r_l[:3, :3].T + T_r_l[:3, 3], intr)
    z_right = cv2.remap(right.depth, uv[..., 0].astype(np.float32), uv[..., 1].astype(np.float32),
                        cv2.INTER_NEAREST)
    inside = (uv[..., 0] >= 0) & (uv[..., 0] <= intr.width - 1) & (left.depth > 0)
    rel = np.abs(z_right - z) / np.maximum(z, 1e-6)
    agree = rel[inside] < 0.01
    assert agree.mean() > 0.85  # the rest: occluded in the right view, or depth edges
    # a wrong baseline disagrees where depth changes along the rows (not on the road plane)
    varies = np.abs(np.gradient(left.depth, axis=1)) > 0.01 * np.maximum(left.depth, 1e-6)
    sel = inside & varies
    assert sel.sum() > 500
    uvb, zb = project(backproject(left.depth, intr) + np.array([-0.8, 0, 0]), intr)
    zb_right = cv2.remap(right.depth, uvb[..., 0].astype(np.float32), uvb[..., 1].astype(np.float32),
                         cv2.INTER_NEAREST)
    agree_bad = (np.abs(zb_right - zb) / np.maximum(zb, 1e-6))[sel] < 0.01
    assert agree_bad.mean() < (rel[sel] < 0.01).mean() - 0.2


def test_sgbm_recovers_depth_on_textured_pixels(scene, tmp_path):
    poses, world, intr, _ = scene
    left, right, _ = _frames(scene, 20)
    gl = cv2.cvtColor(left.rgb, cv2.COLOR_RGB2GRAY)
    gr = cv2.cvtColor(right.rgb, cv2.COLOR_RGB2GRAY)
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=64, blockSize=5, P1=8 * 25, P2=32 * 25,
                                 uniquenessRatio=5, speckleWindowSize=50, speckleRange=2,
                                 mode=cv2.STEREO_SGBM_MODE_HH)
    disp = sgbm.compute(gl, gr).astype(np.float32) / 16.0
    baseline = _written_calib(tmp_path, (intr.width, intr.height)).baseline(2, 3)
    est = np.where(disp > 0.5, intr.fx * baseline / np.maximum(disp, 1e-6), 0)
    textured = cv2.Laplacian(gl.astype(np.float32), cv2.CV_32F, ksize=3)
    textured = np.abs(textured) > 2.0
    gt = left.depth
    eval_px = (gt > 0) & (gt < 40) & textured
    eval_px[:, :64] = False  # no right-view overlap at the left border for 64 disparities
    ok = (est > 0) & (np.abs(est - gt) < 0.1 * gt)
    assert eval_px.sum() > 2000
    assert ok[eval_px].mean() > 0.6, ok[eval_px].mean()


def test_camera_height_and_trajectory_are_kitti_like():
    poses = generate_trajectory("07", 800, seed=3)
    assert np.allclose(poses[0], np.eye(4))
    step = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    speed = step * 10.0
    assert speed.max() <= 15.0 + 1e-6
    accel = np.abs(np.diff(speed)) * 10.0
    assert accel.max() < 4.0  # smooth
    assert (speed < 0.05).any() and speed.max() > 5.0  # stops and driving
    yaw = np.arctan2(poses[:, 0, 2], poses[:, 2, 2])
    assert np.ptp(np.unwrap(yaw)) > np.deg2rad(45)  # turns
    # deterministic per (seq, seed), different for another seed or id
    assert np.array_equal(poses, generate_trajectory("07", 800, seed=3))
    assert not np.allclose(poses[-1], generate_trajectory("07", 800, seed=4)[-1])
    lengths = [default_length(f"{i:02d}") for i in range(22)]
    assert all(500 <= n <= 1200 and n % 100 == 0 for n in lengths) and len(set(lengths)) > 3
    assert default_length("22") is None
    # the road is 1.65 m below the camera: rendered depth of a road pixel matches the plane
    world = build_world(poses[:40], seed=3, seq="07")
    intr = kitti_intrinsics((160, 48))
    view = Renderer(world, intr).render(poses[0] @ T2, 0.0)
    v = intr.height - 2
    col = int(round(intr.cx))
    z_plane = intr.fy * CAMERA_HEIGHT_M / (v - intr.cy)
    assert abs(view.depth[v, col] - z_plane) < 0.05 * z_plane


def test_cameras_sit_where_kittis_do(kitti_root, tmp_path):
    """calib.txt of a synthetic world against the real KITTI 00 calib.txt: at full size the
    intrinsics, the x offsets of P0..P3 (fx t_x; KITTI's small y/z terms are not modelled)
    and the stereo baseline."""
    from hybrid_vo.datasets.calib import read_odometry_calib

    real = read_odometry_calib(kitti_root / "sequences" / "00" / "calib.txt")
    ours = _written_calib(tmp_path, (1241, 376))
    for c in (0, 1, 2, 3):
        assert np.allclose(ours.K(c), real.K(c), atol=1e-6), c
        assert abs(ours.P[c][0, 3] - real.P[c][0, 3]) < 1e-6, c
        # the renderer places camera c at the offset its calib.txt gives
        assert np.allclose(T_cam0_cam(c), ours.T_cam0_cam(c), atol=1e-9), c
    assert abs(ours.baseline(2, 3) - real.baseline(2, 3)) < 1e-6


def test_follows_a_kitti_trajectory(kitti_root, tmp_path):
    from hybrid_vo.io.poses import read_kitti_poses
    from hybrid_vo.synth.trajectory import level_revisits, revisit_gaps, revisit_pairs

    whole = read_kitti_poses(kitti_root / "poses" / "00.txt")
    whole = invert(whole[0]) @ whole
    out = export_sequence("00", tmp_path, size=(64, 32), trajectory=kitti_root / "poses" / "00.txt",
                          n_frames=30, progress=False)
    written = read_kitti_poses(out / "poses" / "00.txt")
    # 00's ground truth comes back to its start 0.4-1.2 m higher: the world follows it in plan
    # view exactly and in height levelled at the revisits
    levelled = level_revisits(whole)
    assert np.allclose(written, levelled[:30], atol=1e-6)
    assert np.allclose(written[:, [0, 2], 3], whole[:30, [0, 2], 3], atol=1e-6)
    pairs = revisit_pairs(whole)
    assert np.median(np.abs(revisit_gaps(whole, pairs))) > 0.3
    assert np.median(np.abs(revisit_gaps(levelled, pairs))) < 0.06
    meta = json.loads((out / "sequences" / "00" / "world.json").read_text())
    assert meta["trajectory"]["source"] == "file" and meta["frames"] == 30
    # the world is laid along the whole file, which the folder keeps beside its 30-frame clip
    assert meta["world_frames"] == len(whole) > 30
    assert np.allclose(read_kitti_poses(out / "sequences" / "00" / "world_poses.txt"), levelled, atol=1e-6)


def test_export_layout_resume_refusal_and_determinism(tmp_path):
    from hybrid_vo.datasets.calib import read_odometry_calib
    from hybrid_vo.io.depth_flow import read_depth_png, read_flow
    from hybrid_vo.io.poses import read_kitti_poses

    root = export_sequence("05", tmp_path / "a", n_frames=4, size=(64, 32), seed=2, progress=False)
    sd = root / "sequences" / "05"
    for d in ("image_2", "image_3", "depth_2", "depth_3"):
        assert sorted(p.name for p in (sd / d).iterdir()) == [f"{k:06d}.png" for k in range(4)]
    assert sorted(p.name for p in (sd / "flow_2").iterdir()) == [f"{k:06d}.npy" for k in range(3)]
    assert not list(sd.glob("**/.*tmp*"))
    assert read_flow(sd / "flow_2" / "000000.npy").shape == (32, 64, 2)
    assert cv2.imread(str(sd / "image_2" / "000000.png")).shape == (32, 64, 3)
    d0 = read_depth_png(sd / "depth_2" / "000000.png")
    assert d0.max() > 1.0 and d0.max() < 255.99  # beyond the PNG range is invalid, never clipped
    calib = read_odometry_calib(sd / "calib.txt")
    assert np.allclose(calib.T_cam0_cam(2), T2, atol=1e-9)  # the renderer's camera is the calib's
    intr = kitti_intrinsics((64, 32))
    assert np.allclose(calib.K(2), intr.K)
    assert len(read_kitti_poses(root / "poses" / "05.txt")) == 4
    assert len((sd / "times.txt").read_text().split()) == 4

    # resume: kept frames are not rewritten, a missing one is rendered again identically
    img2 = sd / "image_2" / "000002.png"
    before = img2.read_bytes()
    kept = sd / "image_2" / "000001.png"
    mtime = kept.stat().st_mtime_ns
    img2.unlink()
    export_sequence("05", tmp_path / "a", n_frames=4, size=(64, 32), seed=2, progress=False)
    assert img2.read_bytes() == before
    assert kept.stat().st_mtime_ns == mtime

    # another seed or size in the same folder is refused
    with pytest.raises(InputError, match="another synthetic world"):
        export_sequence("05", tmp_path / "a", n_frames=4, size=(64, 32), seed=3, progress=False)
    with pytest.raises(InputError, match="another synthetic world"):
        export_sequence("05", tmp_path / "a", n_frames=4, size=(80, 32), seed=2, progress=False)

    # determinism: the same world elsewhere is byte-identical; another seed differs
    other = export_sequence("05", tmp_path / "b", n_frames=4, size=(64, 32), seed=2, progress=False)
    for d, name in (("image_3", "000003.png"), ("depth_2", "000001.png"), ("flow_2", "000000.npy")):
        assert (other / "sequences" / "05" / d / name).read_bytes() == (sd / d / name).read_bytes()
    third = export_sequence("05", tmp_path / "c", n_frames=4, size=(64, 32), seed=5, progress=False)
    assert (third / "sequences/05/image_2/000000.png").read_bytes() != (sd / "image_2/000000.png").read_bytes()


def test_cache_and_cli(tmp_path, monkeypatch, capsys):
    from hybrid_vo.cli import main

    monkeypatch.delenv("HYBRID_VO_KITTI", raising=False)
    root, clip = ensure_synthetic_sequence("04", size=(64, 32), frames=(0, 3), cache_dir=tmp_path / "cache",
                                           progress=False)
    assert root.name == "04_64x32_s0" and root.parent.name == f"v{VERSION}" and clip == (0, 3)
    assert (root / "sequences/04/image_2/000002.png").is_file()
    assert ensure_synthetic_sequence("04", size=(64, 32), frames=(1, 3), cache_dir=tmp_path / "cache",
                                     progress=False) == (root, (1, 3))

    with pytest.raises(SystemExit) as exc:
        main(["synth", "--seq", "42", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    assert "--frames" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["synth", "--seq", "42", "--out", str(tmp_path / "x"), "--frames", "2", "--size", "64x32",
              "--quiet"])
    assert exc.value.code == 0
    assert (tmp_path / "x/sequences/42/image_3/000001.png").is_file()
    with pytest.raises(SystemExit) as exc:
        main(["synth", "--seq", "42", "--out", str(tmp_path / "x"), "--frames", "2", "--size", "64x32",
              "--seed", "1", "--quiet"])
    assert exc.value.code == 2
    assert "seed" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["synth", "--seq", "01", "--out", str(tmp_path / "y"), "--trajectory", str(tmp_path / "nope.txt")])
    assert exc.value.code == 2


def test_moving_cars_masks_and_right_flow_exported(tmp_path):
    from hybrid_vo.io.depth_flow import read_depth_png, read_flow

    root = export_sequence("06", tmp_path, n_frames=3, size=(64, 32), moving_cars=4, progress=False,
                           right_flow=True)
    sd = root / "sequences/06"
    for d in ("mask_2", "mask_3"):
        masks = sorted((sd / d).iterdir())
        assert len(masks) == 3 and cv2.imread(str(masks[0]), cv2.IMREAD_UNCHANGED).dtype == np.uint8
    assert sorted(p.name for p in (sd / "flow_3").iterdir()) == ["000000.npy", "000001.npy"]
    # the right flow is the flow of the right camera: its static pixels follow its own motion
    from hybrid_vo.io.poses import read_kitti_poses

    P = read_kitti_poses(root / "poses/06.txt")
    intr = kitti_intrinsics((64, 32))
    d3 = read_depth_png(sd / "depth_3/000000.png")
    T_rel = invert(P[1] @ T3) @ (P[0] @ T3)
    uv, _ = project(backproject(d3, intr) @ T_rel[:3, :3].T + T_rel[:3, 3], intr)
    moving = cv2.imread(str(sd / "mask_3/000000.png"), cv2.IMREAD_UNCHANGED) > 0
    ok = (d3 > 0) & ~moving & (d3 < 60)
    err = np.abs(pixel_grid(64, 32) + read_flow(sd / "flow_3/000000.npy") - uv)[ok]
    assert err.max() < 0.05  # depth PNG quantisation (1/256 m) only


def test_dataset_generator_follows_kitti_poses_per_seed(tmp_path, kitti_root):
    from hybrid_vo.io.poses import read_kitti_poses
    from hybrid_vo.synth.dataset import PAPER_TEST, PAPER_TRAIN, generate_dataset

    assert PAPER_TRAIN == ("00", "02", "08", "09") and PAPER_TEST == ("03", "04", "05", "06", "07", "10")
    roots = generate_dataset(tmp_path, ["02", "33"], seeds=[0, 1], size=(64, 32), n_frames=3,
                             pose_dir=kitti_root / "poses", progress=False)
    assert [r.name for r in roots] == ["seed_0", "seed_1"]
    gt = read_kitti_poses(kitti_root / "poses" / "02.txt")[:3]
    for r in roots:
        assert np.allclose(read_kitti_poses(r / "poses" / "02.txt"), invert(gt[0]) @ gt, atol=1e-6)
        assert len(read_kitti_poses(r / "poses" / "33.txt")) == 3  # no KITTI poses: generated
    a = (roots[0] / "sequences/02/image_2/000001.png").read_bytes()
    b = (roots[1] / "sequences/02/image_2/000001.png").read_bytes()
    assert a != b  # another world around the same trajectory
    meta = json.loads((tmp_path / "dataset.json").read_text())
    assert meta["trajectories"]["33"] == "generated" and meta["seeds"] == [0, 1]


def test_car_ray_culling_changes_nothing(scene):
    poses, world, intr, r = scene
    k = 20
    cams = [(poses[k] @ T2, poses[k + 1] @ T2), (poses[k] @ T3, None)]
    fast = r.render_views(cams, k * 0.1)
    full = Renderer(world, intr)
    full._car_candidates = lambda cams_, car_poses: np.ones(len(cams_) * intr.width * intr.height, bool)
    slow = full.render_views(cams, k * 0.1)
    assert fast[0].moving.sum() > 20
    for a, b in zip(fast, slow):
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
        assert np.array_equal(a.moving, b.moving)
    assert np.array_equal(fast[0].flow, slow[0].flow)


def test_supersampling_smooths_edges_but_keeps_geometry(scene):
    poses, world, intr, r1 = scene
    k = 20
    cams = [(poses[k] @ T2, poses[k + 1] @ T2), (poses[k] @ T3, None)]
    a = r1.render_views(cams, k * 0.1)[0]
    r2 = Renderer(world, intr, supersample=2)
    b = r2.render_views(cams, k * 0.1)[0]
    assert np.array_equal(a.depth, b.depth) and np.array_equal(a.flow, b.flow)
    diff = np.abs(a.rgb.astype(np.float32) - b.rgb).mean(-1)
    edges = cv2.dilate((cv2.Canny(cv2.cvtColor(a.rgb, cv2.COLOR_RGB2GRAY), 50, 150) > 0).astype(np.uint8),
                       np.ones((3, 3), np.uint8)) > 0
    assert diff[edges].mean() > 2 * diff[~edges].mean()  # the change is at edges
    assert np.median(diff) < 3.0
    # still photometrically consistent between frames
    nxt = r2.render_views([(poses[k + 1] @ T2, None)], (k + 1) * 0.1)[0]
    grid = pixel_grid(intr.width, intr.height)
    T_rel = invert(poses[k + 1] @ T2) @ (poses[k] @ T2)
    _, z = project(backproject(b.depth, intr) @ T_rel[:3, :3].T + T_rel[:3, 3], intr)
    err, vis = _warp_error(b.rgb, nxt.rgb, nxt.depth, grid + b.flow, np.where(b.moving, 0, z))
    assert np.median(err[vis]) < 1.5


def test_bad_trajectories_are_refused(tmp_path):
    bad = np.tile(np.eye(4), (5, 1, 1))
    bad[3, :3, :3] *= 2.0
    with pytest.raises(InputError, match="pose 3"):
        export_sequence("01", tmp_path, trajectory=bad, size=(64, 32), progress=False)
    bad[3] = np.eye(4)
    bad[2, 0, 3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        export_sequence("01", tmp_path, trajectory=bad, size=(64, 32), progress=False)
    with pytest.raises(InputError, match="at least 2"):
        export_sequence("01", tmp_path, trajectory=np.eye(4)[None], size=(64, 32), progress=False)
    with pytest.raises(InputError, match="poses but 9 frames"):
        export_sequence("01", tmp_path, trajectory=np.tile(np.eye(4), (5, 1, 1)), n_frames=9, size=(64, 32),
                        progress=False)
