"""Training pieces: label-consistent mirror augmentation, overfitting, end-to-end recipe."""
import json

import numpy as np
import pytest

from hybrid_vo.errors import InputError
import torch

from hybrid_vo.geometry.se3 import euler_zyx_to_matrix, matrix_to_euler_zyx
from hybrid_vo.lvo.bivariate import LossWeights, lvo_loss
from hybrid_vo.lvo.data import PairDataset, PairSet
from hybrid_vo.lvo.network import LVOArch, LVONet
from hybrid_vo.lvo.augment import augment_batch, mirror_about_cx
from hybrid_vo.lvo.train import forward_batch
from hybrid_vo.lvo.train_config import LVOAugConfig, LVODataConfig, LVOTrainConfig

from lvo_planes import make_pair, make_pairs


def _pairset(name, intr, t, e, data):
    flows = np.stack([d[0] for d in data]).astype(np.float16)
    # a PairSet holds N+1 depth maps for N pairs; give each pair its own two frames
    return [PairSet(name + str(i), flows[i:i + 1], np.stack([data[i][1], data[i][2]]), t[i:i + 1],
                    e[i:i + 1], {"intrinsics": [intr.fx, intr.fy, intr.cx, intr.cy]})
            for i in range(len(data))]


def test_mirror_about_cx_is_label_consistent():
    intr, t, e, data = make_pairs(1, seed=3, size=(64, 24), cx=30.5)
    flow, dk, _ = data[0]
    S = np.diag([-1.0, 1.0, 1.0])
    R_m = S @ euler_zyx_to_matrix(e[0]) @ S
    e_m = matrix_to_euler_zyx(R_m)
    np.testing.assert_allclose(e_m, [-e[0, 0], -e[0, 1], e[0, 2]], atol=1e-12)
    # the mirrored scene (x -> -x of the planes) under the mirrored motion ...
    import lvo_planes as C
    saved = C.PLANES
    try:
        C.PLANES = [(S @ n, c) for n, c in saved]
        t_m = S @ t[0]
        # the mirror about cx maps pixel u to 2 cx - u only if the mirrored camera keeps cx
        flow_m, dk_m, _ = make_pair(intr, t_m, e_m)
    finally:
        C.PLANES = saved
    # ... equals the augmentation applied to the original flow
    f = torch.from_numpy(flow).permute(2, 0, 1)[None].double()
    aug = mirror_about_cx(f, torch.tensor([intr.cx]))[0]
    aug[0] = -aug[0]
    inner = slice(0, 2 * 30 - 1)  # columns whose mirror source lies inside the image
    np.testing.assert_allclose(aug.permute(1, 2, 0).numpy()[:, inner], flow_m[:, inner], atol=1e-4)


def test_augment_batch_flips_labels():
    intr, t, e, data = make_pairs(4, seed=1)
    ds = PairDataset(_pairset("a", intr, t, e, data))
    batch = torch.utils.data.default_collate([ds[i] for i in range(4)])
    out = augment_batch(batch, LVOAugConfig(flip_prob=1.0, flow_noise_px=0, depth_pixel_noise=0,
                                            depth_scale_noise=0))
    assert torch.allclose(out["t"][:, 0], -batch["t"][:, 0])
    assert torch.allclose(out["t"][:, 1:], batch["t"][:, 1:])
    assert torch.allclose(out["euler"][:, :2], -batch["euler"][:, :2])
    assert torch.allclose(out["euler"][:, 2], batch["euler"][:, 2])
    assert torch.all(out["invd_k"] >= 0)
    noisy = augment_batch(batch, LVOAugConfig(flip_prob=0.0))
    assert torch.equal(noisy["t"], batch["t"]) and not torch.equal(noisy["flow"], batch["flow"])


def test_tiny_overfit_loss_decreases():
    torch.manual_seed(0)
    intr, t, e, data = make_pairs(6, seed=2)
    ds = PairDataset(_pairset("a", intr, t, e, data))
    batch = torch.utils.data.default_collate([ds[i] for i in range(6)])
    net = LVONet(LVOArch(width=0.125))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    losses = []
    for _ in range(60):
        trans, rot = forward_batch(net, batch)
        loss, _ = lvo_loss(trans, rot, batch["t"], batch["euler"], LossWeights())
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert np.mean(losses[-5:]) < 0.5 * losses[0]
    trans, _ = forward_batch(net, batch)
    assert (trans[:, 1] - batch["t"][:, 2]).abs().mean().item() < 0.2


def test_train_lvo_end_to_end(tmp_path, monkeypatch):
    import hybrid_vo.lvo.train as T
    import hybrid_vo.lvo.train_data as D
    from hybrid_vo.lvo.predictor import load_lvo_predictor

    intr, t, e, data = make_pairs(12, seed=4)
    sets = _pairset("a", intr, t, e, data)
    monkeypatch.setattr(T, "build_datasets", lambda cfg, log=print: (PairDataset(sets[:9]), PairDataset(sets[9:]), ["test"]))
    cfg = LVOTrainConfig(epochs=2, batch_size=4, threads=1, lr=1e-3, bf16=True, lambda_mean=100.0)
    cfg.net.width = 0.125
    cfg.data.depth_input = "road"
    summ = T.train_lvo(cfg, tmp_path / "run", ship_to=tmp_path / "ship", log=lambda *a: None)
    assert summ["epochs_done"] == 2 and summ["val_pairs"] == 3
    assert (tmp_path / "run" / "last.pt").is_file()
    hist = json.loads((tmp_path / "run" / "history.json").read_text())
    assert len(hist) == 2 and "val_nll" in hist[0]
    p = load_lvo_predictor(tmp_path / "ship" / "lvo_3d.pt")
    T_rel, cov = p.predict(*data[0])
    assert T_rel.shape == (4, 4) and np.all(np.linalg.eigvalsh(cov) > 0)
    assert p.depth_input == "road"  # the pipeline feeds it road-rescaled depth
    shipped = T.ship_run(tmp_path / "run", "3d", tmp_path / "ship2")
    p2 = load_lvo_predictor(shipped)
    assert p2.depth_input == "road"
    np.testing.assert_allclose(p2.predict(*data[0])[0], T_rel, atol=2e-3)
    with pytest.raises(InputError):
        T.ship_run(tmp_path / "nothing", "3d", tmp_path / "ship2")
    # calibrate the finished run again, by the mean: the weights stay, the calibration moves
    cfg.calibration = "mean"
    T0, cov0 = load_lvo_predictor(tmp_path / "run" / "lvo_3d.pt").predict(*data[0])
    rc = T.recalibrate_run(cfg, tmp_path / "run", log=lambda *a: None)
    assert rc["before"]["calibration"] == summ["calibration"] != rc["after"]["calibration"]
    p3 = load_lvo_predictor(tmp_path / "run" / "lvo_3d.pt")
    assert p3.calib.to_dict() == rc["after"]["calibration"]
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["calibration_statistic"] == "mean"
    T_rel3, cov3 = p3.predict(*data[0])
    np.testing.assert_allclose(T_rel3, T0)
    assert not np.allclose(cov3, cov0)
    with pytest.raises(InputError):
        T.recalibrate_run(cfg, tmp_path / "nothing")
    cfg.calibration = "median"
    # calibration worlds of their own: the calibration comes from them, not the validation pairs
    monkeypatch.setattr(D, "build_calibration_pairs", lambda cfg, log=print: PairDataset(sets[:5]))
    rc2 = T.recalibrate_run(cfg, tmp_path / "run", log=lambda *a: None)
    summ_cal = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summ_cal["calibration_pairs"] == 5 and summ_cal["calibrated_on"].startswith("calibration worlds")
    assert rc2["after"]["calibration"] != summ["calibration"]
    monkeypatch.setattr(D, "build_calibration_pairs", lambda cfg, log=print: None)
    # resume continues from last.pt to the new epoch count
    cfg.epochs = 3
    summ2 = T.train_lvo(cfg, tmp_path / "run", resume=True, log=lambda *a: None)
    assert summ2["epochs_done"] == 3


def test_associated_augmentation_matches_raw_path():
    """Noise-free, mirror-free: the cached association gives the same network inputs; the
    post-association depth noise equals the raw-path noise when the fields are constant."""
    from hybrid_vo.lvo.augment import AssociatedPairs, augment_associated, forward_associated

    torch.manual_seed(0)
    intr, t, e, data = make_pairs(3, seed=5)
    ds = PairDataset(_pairset("a", intr, t, e, data))
    ap = AssociatedPairs.from_dataset(ds, progress=False)
    net = LVONet(LVOArch(width=0.125))
    raw = torch.utils.data.default_collate([ds[i] for i in range(3)])
    asc = torch.utils.data.default_collate([ap[i] for i in range(3)])
    a = forward_batch(net, raw)
    b = forward_associated(net, asc)
    for u, v in zip(a, b):
        assert torch.allclose(u, v, atol=1e-3, rtol=1e-2)
    cfg = LVOAugConfig(flip_prob=1.0, flow_noise_px=0, depth_pixel_noise=0, depth_scale_noise=0.1)
    g1, g2 = torch.Generator().manual_seed(1), torch.Generator().manual_seed(1)
    ra = augment_batch(raw, cfg, g1)
    aa = augment_associated(asc, cfg, g2)
    assert torch.allclose(ra["t"], aa["t"]) and torch.allclose(ra["euler"], aa["euler"])
    a = forward_batch(net, ra)
    b = forward_associated(net, aa)
    for u, v in zip(a, b):
        assert torch.allclose(u, v, atol=2e-3, rtol=2e-2)


def test_sigma_floor_warmup():
    from hybrid_vo.lvo.bivariate import LOG_SIGMA_MIN
    from hybrid_vo.lvo.train import sigma_floor

    cfg = LVOTrainConfig(sigma_warmup_steps=10, sigma_warmup_start=0.05)
    f = [sigma_floor(i, cfg) for i in range(10)]
    assert f[0] == pytest.approx(np.log(0.05)) and all(a > b for a, b in zip(f, f[1:]))
    assert f[-1] > LOG_SIGMA_MIN and sigma_floor(10, cfg) is None
    heads = torch.zeros(1, 6)
    heads[0, 2:4] = -10.0
    from hybrid_vo.lvo.bivariate import bivariate_nll
    gt = torch.tensor([[0.0, 0.0]])
    assert bivariate_nll(heads, gt, f[0]) > bivariate_nll(heads, gt)  # wider floor, wider sigma


def test_subset_parts_takes_whole_sets_until_the_count():
    from hybrid_vo.lvo.train_data import subset_parts
    from hybrid_vo.lvo.augment import AssociatedPart

    parts = [AssociatedPart(np.zeros((n, 4, 2, 2), np.float16), np.arange(n), np.zeros((n, 3)),
                            np.zeros((n, 3)), 1.0) for n in (5, 7, 3, 9)]
    sub = subset_parts(parts, 12, seed=1)
    assert sum(len(p.idx) for p in sub) == 12
    assert all(len(p.idx) == len(p.x) for p in sub[:-1])  # whole sets but the last
    assert sum(len(p.idx) for p in subset_parts(parts, 100)) == 24  # all there are


def test_trajectory_grade_finds_the_steep_stretch():
    from hybrid_vo.geometry.se3 import pose_from_xyz_euler
    from hybrid_vo.lvo.train_data import trajectory_grade

    z = np.arange(60) * 1.0
    y = np.where(np.arange(60) < 30, 0.0, -(np.arange(60) - 30) * 0.25)  # 25 % climb from frame 30
    P = pose_from_xyz_euler(np.stack([np.zeros(60), y, z], 1), np.zeros((60, 3)))
    g = trajectory_grade(P, span=10)
    assert g[:20].max() < 1e-9 and abs(g[35] - 0.25) < 1e-9 and g[-10:].max() == 0.0


def test_calibration_worlds_are_whole_worlds_never_trained_on():
    from hybrid_vo.lvo.train_config import LVODataConfig
    from hybrid_vo.lvo.train_data import calibration_worlds, synthetic_worlds

    d = LVODataConfig(synth_windows=2, synth_frames=50, synth_seqs=["00", "08"], generated_seeds=[20, 21],
                      pair_strides=[1, 2], calib_generated_seeds=[30])
    cal = calibration_worlds(d, ["00"])
    assert {(w["seq"], w["seed"], w["stride"]) for w in cal} == {("00", 30, 1), ("00", 30, 2), ("08", 30, 1), ("08", 30, 2)}
    assert all(w["generated"] for w in cal)
    train = synthetic_worlds(d, ["00"])
    assert not {w["seed"] for w in train} & {w["seed"] for w in cal}
    assert calibration_worlds(LVODataConfig(), ["00"]) == []
    for clash in ([21], [1]):  # a generated training seed, a window seed (synth_seed 0 + w)
        d.calib_generated_seeds = clash
        with pytest.raises(InputError, match="also make training worlds"):
            calibration_worlds(d, ["00"])


def test_calibration_windows_lie_between_the_training_windows(monkeypatch):
    import hybrid_vo.lvo.train_data as T

    # a trajectory of 1000 clean frames: window starts spread over 0..1000 - frames
    monkeypatch.setattr(T, "window_offsets", lambda seq, n, frames, max_grade=0.15:
                        [int(round(x)) for x in np.linspace(0, 1000 - frames, n)])
    d = LVODataConfig(synth_windows=3, synth_frames=200, synth_seqs=["00"], calib_windows=2, calib_seed=40)
    train = [w["offset"] for w in T.synthetic_worlds(d, ["00"])]
    cal = T.calibration_worlds(d, ["00"])
    assert train == [0, 400, 800] and [w["offset"] for w in cal] == [200, 600]
    assert [w["seed"] for w in cal] == [40, 41] and not any(w["generated"] for w in cal)
    d.calib_seed = 2  # seeds 2, 3: 2 is the third training window's
    with pytest.raises(InputError, match=r"seeds \[2\] also make"):
        T.calibration_worlds(d, ["00"])


def test_scene_scale_augmentation_equals_a_scaled_scene():
    """Scaling the planes and the motion by k renders the same flow, depths times k and the
    translation times k: what the scene-scale augmentation gives, raw and associated alike."""
    import lvo_planes as C
    from hybrid_vo.lvo.augment import AssociatedPairs, augment_associated, scene_scale_factors

    intr, t, e, data = make_pairs(2, seed=4)
    ds = PairDataset(_pairset("a", intr, t, e, data))
    batch = torch.utils.data.default_collate([ds[i] for i in range(2)])
    cfg = LVOAugConfig(flip_prob=0.0, flow_noise_px=0, depth_pixel_noise=0, depth_scale_noise=0,
                       scene_scale=0.3)
    k = scene_scale_factors(1000, cfg, torch.Generator().manual_seed(3)).double().numpy()
    assert np.abs(np.log(k)).max() <= 0.3 and np.abs(np.log(k)).max() > 0.29
    out = augment_batch(batch, cfg, torch.Generator().manual_seed(3))
    k = (out["t"][:, 2] / batch["t"][:, 2]).double().numpy()    # the factor each pair drew
    assert np.all(np.abs(np.log(k)) <= 0.3) and not np.allclose(k, 1.0)
    saved = C.PLANES
    for i in range(2):
        try:
            C.PLANES = [(n, c * k[i]) for n, c in saved]
            flow_s, dk_s, dk1_s = C.make_pair(intr, t[i] * k[i], e[i])
        finally:
            C.PLANES = saved
        np.testing.assert_allclose(flow_s, data[i][0], atol=1e-3)      # the images do not change
        np.testing.assert_allclose(out["invd_k"][i, 0].numpy(), dk_s, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(out["invd_k1"][i, 0].numpy(), dk1_s, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(out["t"][i].numpy(), t[i] * k[i], rtol=1e-5)
    assert torch.equal(out["euler"], batch["euler"]) and torch.equal(out["flow"], batch["flow"])
    # the associated path scales F_Z and D_k the same way
    ap = AssociatedPairs.from_dataset(ds, progress=False)
    asc = torch.utils.data.default_collate([ap[i] for i in range(2)])
    aa = augment_associated(asc, cfg, torch.Generator().manual_seed(3))
    np.testing.assert_allclose(aa["t"].numpy(), out["t"].numpy(), rtol=1e-6)
    kk = torch.from_numpy(k).view(2, 1, 1, 1).float()
    assert torch.allclose(aa["x"][:, 2:4].float(), asc["x"][:, 2:4].float() / kk, rtol=2e-3, atol=1e-4)
    assert torch.equal(aa["x"][:, :2], asc["x"][:, :2])
    # off by default: the batch comes back unscaled
    plain = augment_batch(batch, LVOAugConfig(flip_prob=0.0, flow_noise_px=0, depth_pixel_noise=0,
                                              depth_scale_noise=0))
    assert torch.equal(plain["t"], batch["t"]) and torch.equal(plain["invd_k"], batch["invd_k"])


def test_lr_decay_per_1k_steps_decays_sets_of_any_size_alike_per_step():
    from hybrid_vo.lvo.train import epoch_lr_factor

    assert epoch_lr_factor(LVOTrainConfig(lr_decay=0.9), 125) == 0.9          # per epoch by default
    cfg = LVOTrainConfig(lr_decay=0.9, lr_decay_per_1k_steps=0.5)
    small, large = epoch_lr_factor(cfg, 125), epoch_lr_factor(cfg, 1709)
    assert small ** (1 / 125) == pytest.approx(large ** (1 / 1709), rel=1e-12)  # the same per step
    assert small ** 8 == pytest.approx(0.5)                                    # 8 epochs of 125 = 1000 steps


def test_resume_refuses_another_lr_decay(tmp_path):
    from hybrid_vo.lvo.train import _check_resumed_decay, _resumed_extra
    from hybrid_vo.training.checkpoint import save_checkpoint

    net = torch.nn.Linear(2, 2)
    opt = torch.optim.Adam(net.parameters())
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=1, gamma=1.0)
    save_checkpoint(tmp_path / "last.pt", net, opt, 3, extra={"scheduler": sched.state_dict()})
    assert _resumed_extra(tmp_path)["scheduler"]["gamma"] == 1.0
    _check_resumed_decay(_resumed_extra(tmp_path), 1.0, tmp_path)       # the same factor: fine
    with pytest.raises(InputError, match="last.pt.*learning-rate factor of 1 per epoch.*asks for 0.9"):
        _check_resumed_decay(_resumed_extra(tmp_path), 0.9, tmp_path)
    assert _resumed_extra(tmp_path / "empty") == {}
    _check_resumed_decay({}, 0.9, tmp_path / "empty")                  # nothing to resume: nothing to check
