"""A minimal, independent reader of OctoMap's binary .bt format (for tests; no pyoctomap).

Header lines: '# Octomap OcTree binary file', optional comments, 'id OcTree', 'size N',
'res R', 'data'; then the tree depth first: per node two bytes holding 2 bits per child
(child i at bits 2i, 2i+1 of byte i // 4: 00 unknown, 01 free, 10 occupied, 11 inner node),
followed by the nodes of its inner children in child order. The root is at depth 0 and a
leaf at depth d covers 8**(16 - d) voxels of the finest size.
"""
from __future__ import annotations

from pathlib import Path

TREE_DEPTH = 16


def read_bt_counts(path: str | Path) -> dict:
    """{'res': float, 'occupied': voxels, 'free': voxels, 'occupied_leaves': leaf nodes}."""
    data = Path(path).read_bytes()
    pos = 0
    header = {}
    first = True
    while True:
        end = data.index(b"\n", pos)
        line = data[pos:end].decode("ascii").strip()
        pos = end + 1
        if first:
            assert line.startswith("# Octomap OcTree binary file"), line
            first = False
            continue
        if line.startswith("#") or not line:
            continue
        if line == "data":
            break
        key, _, value = line.partition(" ")
        header[key] = value
    assert header.get("id") == "OcTree", header
    out = {"res": float(header["res"]), "occupied": 0, "free": 0, "occupied_leaves": 0}

    def node(depth: int) -> None:
        nonlocal pos
        b = data[pos], data[pos + 1]
        pos += 2
        codes = [(b[i // 4] >> (2 * (i % 4))) & 3 for i in range(8)]
        child_voxels = 8 ** (TREE_DEPTH - depth - 1)
        for c in codes:
            if c == 2:
                out["occupied"] += child_voxels
                out["occupied_leaves"] += 1
            elif c == 1:
                out["free"] += child_voxels
        for c in codes:
            if c == 3:
                node(depth + 1)

    if pos < len(data):
        node(0)
    assert pos == len(data), f"{len(data) - pos} bytes after the tree"
    return out
