"""``python -m baselines mono|stereo --seq NN ...``: the two baselines behind one entry point
(the same as ``python -m baselines.mono_fixed_height`` / ``python -m baselines.stereo_pnp``)."""
from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in ("mono", "stereo"):
        print("usage: python -m baselines mono|stereo --seq NN [--root DIR] [--camera C] "
              "[--frames A:B] [--size WxH|full] --out DIR", file=sys.stderr)
        return 2
    if argv[0] == "mono":
        from baselines.mono_fixed_height import main as run
    else:
        from baselines.stereo_pnp import main as run
    return run(argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
