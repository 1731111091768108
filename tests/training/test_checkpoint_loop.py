import json

import pytest
import torch

from hybrid_vo.errors import InputError
from hybrid_vo.training import fit, load_checkpoint, save_checkpoint, seed_everything


def _net(hidden=8):
    return torch.nn.Sequential(torch.nn.Linear(3, hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, 1))


def _data(n=32):
    g = torch.Generator().manual_seed(0)
    x = torch.randn(n, 3, generator=g)
    y = x @ torch.tensor([[1.0], [-2.0], [0.5]])
    return torch.utils.data.TensorDataset(x, y)


def _step(model, batch):
    x, y = batch
    loss = torch.nn.functional.mse_loss(model(x), y)
    return loss, {"mse": loss.detach()}


def test_checkpoint_roundtrip_and_arch_mismatch(tmp_path):
    m = _net()
    opt = torch.optim.Adam(m.parameters())
    p = save_checkpoint(tmp_path / "a.pt", m, opt, epoch=3, config={"lr": 1e-3}, arch={"name": "mlp", "hidden": 8})
    m2 = _net()
    ck = load_checkpoint(p, {"name": "mlp", "hidden": 8}, model=m2)
    assert ck["epoch"] == 3 and ck["config"] == {"lr": 1e-3}
    for a, b in zip(m.parameters(), m2.parameters()):
        assert torch.equal(a, b)
    with pytest.raises(InputError, match="a.pt.*hidden"):
        load_checkpoint(p, {"name": "mlp", "hidden": 16})
    # same arch dict, but the weights do not fit the model given
    with pytest.raises(InputError, match="another size"):
        load_checkpoint(p, None, model=_net(16))
    # not a checkpoint at all / missing
    (tmp_path / "junk.pt").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="junk.pt"):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(InputError, match="not found"):
        load_checkpoint(tmp_path / "none.pt")


def test_half_checkpoint_loads_into_float_model(tmp_path):
    m = _net()
    save_checkpoint(tmp_path / "h.pt", m, None, arch={"n": 1}, half=True)
    m2 = _net()
    load_checkpoint(tmp_path / "h.pt", {"n": 1}, model=m2)
    assert m2[0].weight.dtype == torch.float32
    assert torch.allclose(m2[0].weight, m[0].weight, atol=1e-3)


def test_int8_checkpoint_is_small_close_and_transparent(tmp_path):
    torch.manual_seed(0)
    m = torch.nn.Sequential(torch.nn.Linear(256, 64), torch.nn.ReLU(), torch.nn.Linear(64, 2))
    with torch.no_grad():
        m[0].weight[3] *= 50.0          # one large row: per-row scales keep the others exact
    save_checkpoint(tmp_path / "f.pt", m, None, arch={"n": 1}, half=True)
    save_checkpoint(tmp_path / "q.pt", m, None, arch={"n": 1}, quantize="int8")
    assert (tmp_path / "q.pt").stat().st_size < 0.7 * (tmp_path / "f.pt").stat().st_size
    m2 = torch.nn.Sequential(torch.nn.Linear(256, 64), torch.nn.ReLU(), torch.nn.Linear(64, 2))
    ck = load_checkpoint(tmp_path / "q.pt", {"n": 1}, model=m2)
    assert ck["quantized"] == "int8" and m2[0].weight.dtype == torch.float32
    w, w2 = m[0].weight, m2[0].weight
    row_max = w.abs().amax(1, keepdim=True)
    assert torch.all((w - w2).abs() <= row_max / 254 + 1e-7)      # half a quantisation step
    assert torch.allclose(m2[2].weight, m[2].weight, atol=1e-3)   # small tensor: float16
    x = torch.randn(16, 256)
    assert torch.allclose(m2(x), m(x), rtol=0.02, atol=0.02)
    with pytest.raises(ValueError, match="quantize"):
        save_checkpoint(tmp_path / "b.pt", m, None, quantize="int4")


def _train(out, epochs, resume=False):
    seed_everything(0)
    m = _net()
    opt = torch.optim.SGD(m.parameters(), lr=0.05)
    loader = torch.utils.data.DataLoader(_data(), batch_size=8, shuffle=True,
                                         generator=torch.Generator().manual_seed(1))
    val = lambda model: {"loss": float(_step(model, _data(16)[:])[0])}
    r = fit(m, opt, loader, _step, epochs=epochs, out_dir=out, arch={"name": "mlp"}, val_fn=val,
            resume=resume, log_every=1, progress=False)
    return m, r


def test_fit_logs_decreases_loss_and_resumes(tmp_path):
    m, r = _train(tmp_path / "run", 4)
    hist = json.loads((tmp_path / "run" / "history.json").read_text())
    assert len(hist) == 4 and hist[-1]["val_loss"] < hist[0]["val_loss"]
    rows = (tmp_path / "run" / "losses.csv").read_text().strip().splitlines()
    assert rows[0].startswith("epoch,step,loss,mse") and len(rows) == 1 + 16
    assert (tmp_path / "run" / "best.pt").is_file()
    # resume: continue the 4-epoch run to 6 epochs
    m2, r2 = _train(tmp_path / "run", 6, resume=True)
    assert r2.epochs_done == 6 and r2.steps_done == 24
    hist = json.loads((tmp_path / "run" / "history.json").read_text())
    assert [h["epoch"] for h in hist] == list(range(6))
    with pytest.raises(InputError, match="resume"):
        _train(tmp_path / "empty", 2, resume=True)


def test_fit_is_deterministic(tmp_path):
    a, _ = _train(tmp_path / "a", 2)
    b, _ = _train(tmp_path / "b", 2)
    for p, q in zip(a.parameters(), b.parameters()):
        assert torch.equal(p, q)


def _train_steps(out, epochs, resume=False, stop_at=None, ckpt_every_steps=2, max_steps=None,
                 time_limit_s=None):
    """make_loader's loader (order a function of seed and epoch), checkpoints every 2 steps;
    ``stop_at``: raise KeyboardInterrupt at that step (an interrupted run)."""
    from hybrid_vo.training import DistContext, make_loader

    seed_everything(0)
    m = _net()
    opt = torch.optim.Adam(m.parameters(), lr=0.01)
    loader = make_loader(_data(), 8, DistContext(), seed=3)
    seen = []

    def step(model, batch):
        seen.append(batch[0][:, 0].tolist())
        if stop_at is not None and len(seen) == stop_at:
            raise KeyboardInterrupt
        return _step(model, batch)

    r = fit(m, opt, loader, step, epochs=epochs, out_dir=out, arch={"name": "mlp"}, resume=resume,
            log_every=1, progress=False, ckpt_every_steps=ckpt_every_steps, max_steps=max_steps,
            time_limit_s=time_limit_s)
    return m, r, seen


def test_fit_resumes_inside_an_epoch_as_if_uninterrupted(tmp_path):
    """Interrupted at step 7 (epoch 2 of 4 batches, the last checkpoint at step 6), the resumed
    run trains on the batches the uninterrupted run saw, and ends with the same weights,
    steps and history."""
    ref, r_ref, seen_ref = _train_steps(tmp_path / "ref", 3)
    with pytest.raises(KeyboardInterrupt):
        _train_steps(tmp_path / "cut", 3, stop_at=7)
    m, r, seen = _train_steps(tmp_path / "cut", 3, resume=True)
    assert r.steps_done == r_ref.steps_done == 12
    assert seen == seen_ref[6:]                       # epoch 2 goes on at its 3rd batch
    for p, q in zip(m.parameters(), ref.parameters()):
        assert torch.equal(p, q)
    h, h_ref = (json.loads((tmp_path / d / "history.json").read_text()) for d in ("cut", "ref"))
    assert [e["epoch"] for e in h] == [0, 1, 2]
    for a, b in zip(h, h_ref):
        assert a["train_loss"] == pytest.approx(b["train_loss"], rel=1e-6)


def test_epoch_sampler_order_depends_on_seed_and_epoch_only():
    from hybrid_vo.training.distributed import EpochSampler

    def order(epoch, seed=1):
        s = EpochSampler(10, seed=seed)
        s.set_epoch(epoch)
        return list(s)

    a = EpochSampler(10, seed=1)
    list(a)                                            # a pass before does not matter
    a.set_epoch(2)
    assert list(a) == order(2) and sorted(order(2)) == list(range(10))
    assert order(3) != order(2) and order(2, seed=2) != order(2)
    a.skip(4)
    assert len(a) == 6 and list(a) == order(2)[4:]
    assert len(a) == 10 and list(a) == order(2)        # the skip holds for one pass


def test_fit_resumed_at_its_step_limit_trains_no_further(tmp_path):
    """Interrupted after the step-6 checkpoint, a resume with max_steps 6 ends there: no batch
    is trained and the weights are the checkpoint's."""
    from hybrid_vo.training.checkpoint import load_checkpoint

    with pytest.raises(KeyboardInterrupt):
        _train_steps(tmp_path / "cut", 3, stop_at=7)
    saved = _net()
    load_checkpoint(tmp_path / "cut" / "last.pt", model=saved)
    m, r, seen = _train_steps(tmp_path / "cut", 3, resume=True, max_steps=6)
    assert seen == [] and r.steps_done == 6
    for p, q in zip(m.parameters(), saved.parameters()):
        assert torch.equal(p, q)


def test_fit_stopped_by_its_time_limit_resumes_inside_the_epoch(tmp_path):
    """A time limit that stops every run after one step: resumed again and again, the run
    trains every batch of every epoch once and ends as the uninterrupted one (the limit used to
    end the epoch there, dropping its other batches and stepping the schedule)."""
    ref, r_ref, seen_ref = _train_steps(tmp_path / "ref", 3)
    seen, r = [], None
    for i in range(20):
        m, r, s = _train_steps(tmp_path / "cut", 3, resume=i > 0, ckpt_every_steps=None, time_limit_s=1e-9)
        seen += s
        if not r.stopped_by_time:
            break
    assert r.steps_done == r_ref.steps_done == 12 and seen == seen_ref
    for p, q in zip(m.parameters(), ref.parameters()):
        assert torch.equal(p, q)


def test_interpolate_states_is_the_weight_space_blend():
    from hybrid_vo.training.checkpoint import interpolate_states

    torch.manual_seed(0)
    a, b = torch.nn.BatchNorm1d(3), torch.nn.BatchNorm1d(3)
    with torch.no_grad():
        a.weight.fill_(1.0), b.weight.fill_(3.0)
        a.running_mean.fill_(-1.0), b.running_mean.fill_(1.0)
    b.num_batches_tracked += 7
    mid = interpolate_states(a.state_dict(), b.state_dict(), 0.25)
    assert torch.allclose(mid["weight"], torch.full((3,), 1.5))
    assert torch.allclose(mid["running_mean"], torch.full((3,), -0.5))
    assert int(mid["num_batches_tracked"]) == 7                       # integer buffers: the end's
    assert all(torch.equal(v, a.state_dict()[k]) for k, v in interpolate_states(
        a.state_dict(), b.state_dict(), 0.0).items() if k != "num_batches_tracked")
    with pytest.raises(ValueError, match="alpha"):
        interpolate_states(a.state_dict(), b.state_dict(), 1.5)
    with pytest.raises(ValueError, match="shapes differ"):
        interpolate_states(a.state_dict(), torch.nn.BatchNorm1d(4).state_dict(), 0.5)
