"""Two gloo processes on the CPU train a tiny model with DDP through the shared loop."""
import socket

import torch
import torch.multiprocessing as mp


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank, world, port, out):
    import os

    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    from hybrid_vo.training import cleanup_distributed, fit, init_distributed, make_loader, seed_everything, wrap_model

    ctx = init_distributed(device="cpu")
    assert ctx.world_size == world and ctx.backend == "gloo"
    seed_everything(0)
    model = wrap_model(torch.nn.Linear(3, 1), ctx)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(32, 3, generator=g)
    ds = torch.utils.data.TensorDataset(x, x.sum(1, keepdim=True))
    loader = make_loader(ds, 4, ctx, seed=0)
    assert len(loader) == 4  # 32 samples / 2 ranks / batch 4
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    step = lambda m, b: (torch.nn.functional.mse_loss(m(b[0]), b[1]), {})
    fit(model, opt, loader, step, epochs=2, out_dir=out, arch={"name": "lin"}, ctx=ctx, progress=False)
    torch.save(model.module.state_dict(), f"{out}/rank{rank}.pt")
    cleanup_distributed()


def test_ddp_two_gloo_processes(tmp_path):
    out = str(tmp_path)
    mp.spawn(_worker, args=(2, _free_port(), out), nprocs=2, join=True)
    a = torch.load(f"{out}/rank0.pt")
    b = torch.load(f"{out}/rank1.pt")
    for k in a:
        assert torch.equal(a[k], b[k])  # DDP keeps the replicas identical
    assert (tmp_path / "last.pt").is_file()  # written by rank 0
    from hybrid_vo.training import load_checkpoint

    ck = load_checkpoint(tmp_path / "last.pt", {"name": "lin"})
    assert ck["epoch"] == 1 and ck["extra"]["step"] == 8
