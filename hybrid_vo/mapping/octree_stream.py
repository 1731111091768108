"""OctoMap ``.ot`` node streams decoded into leaf arrays and encoded back, with numpy only
(no per-node Python loop; issue 14.7: the leaf iterator cost 16 s at 500 frames).

An ``.ot`` body lists the nodes of the tree depth-first (pre-order), one record per node: the
log-odds (float32), for a ``ColorOcTree`` the colour (3 bytes), then a byte whose bit i says
that child i exists (OctoMap's ``writeNodesRecurs``). Child i of a node at depth d with key k
(per axis) has key k + o if bit (axis) of i is set, else k - o - (o == 0), o = 32768 >> (d + 1)
(``computeChildKey``); a node at depth d < 16 covers keys [k - n/2, k + n/2) per axis, n =
2^(16 - d) voxels, a depth-16 leaf only k.

Decoding: with c_j the child count of record j and P the prefix sum of (c_j - 1), the subtree
of record i ends at the first j >= i with P[j + 1] = P[i] - 1 (found for all i at once by a
sorted search), so the children of all nodes of one depth are found together, 8 steps a depth.
Encoding sorts nodes by their Morton code (the child index of each level, root first) and
depth, which is the same pre-order; an inner node's log-odds is the maximum of its children's
(OctoMap's ``updateInnerOccupancy``), its colour their mean.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.errors import InputError

TREE_DEPTH = 16
_ROOT_KEY = 32768
_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], np.int64)


@dataclass
class Leaves:
    """Leaves of an octree: keys (N, 3) int64 (OctoMap's key of the node at its depth), depth
    (N,) int8 (16 = one voxel), log-odds (N,) float32, colours (N, 3) uint8 (None for a tree
    without colours). Ordered as OctoMap's leaf iterator visits them (depth-first)."""

    keys: np.ndarray
    depth: np.ndarray
    logodds: np.ndarray
    colors: np.ndarray | None

    def __len__(self) -> int:
        return len(self.depth)

    def take(self, sel) -> "Leaves":
        return Leaves(self.keys[sel], self.depth[sel], self.logodds[sel],
                      None if self.colors is None else self.colors[sel])

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.keys, self.depth, self.logodds, self.colors) if a is not None)

    @staticmethod
    def concat(parts: list["Leaves"], color: bool) -> "Leaves":
        parts = [p for p in parts if len(p)]
        if not parts:
            return empty_leaves(color)
        cols = np.concatenate([p.colors if p.colors is not None else np.full((len(p), 3), 160, np.uint8)
                               for p in parts]) if color else None
        return Leaves(np.concatenate([p.keys for p in parts]), np.concatenate([p.depth for p in parts]),
                      np.concatenate([p.logodds for p in parts]), cols)

    def lower_corner(self) -> np.ndarray:
        """(N, 3) smallest voxel key each leaf covers."""
        half = (1 << (TREE_DEPTH - self.depth.astype(np.int64))) >> 1
        return self.keys - half[:, None]


def empty_leaves(color: bool) -> Leaves:
    return Leaves(np.zeros((0, 3), np.int64), np.zeros(0, np.int8), np.zeros(0, np.float32),
                  np.zeros((0, 3), np.uint8) if color else None)


def split_ot(data: bytes) -> tuple[list[str], int, bool, np.ndarray]:
    """An ``.ot`` stream -> header lines, node count, whether it has colours, body (uint8)."""
    i = data.find(b"\ndata\n")
    if i < 0:
        raise InputError("OctoMap tree stream without a 'data' line")
    head_end = i + len(b"\ndata\n")
    header = data[:head_end].decode("ascii", "replace").splitlines()
    fields = dict(line.split(" ", 1) for line in header if " " in line and not line.startswith("#"))
    kind = fields.get("id")
    if kind not in ("OcTree", "ColorOcTree"):
        raise InputError(f"expected an OcTree or ColorOcTree stream, got id {kind!r}")
    return header, int(fields["size"]), kind == "ColorOcTree", np.frombuffer(data, np.uint8, offset=head_end)


def _records(data: bytes) -> tuple[list[str], bool, np.ndarray]:
    header, n, color, body = split_ot(data)
    rec = 8 if color else 5
    if len(body) != rec * n:
        raise InputError(f"octree stream holds {len(body)} bytes for {n} nodes of {rec} bytes")
    return header, color, body.reshape(n, rec)


def subtree_ends(children: np.ndarray) -> np.ndarray:
    """(n,) index of the last record of each record's subtree, from the child-flag bytes (n,)
    of a pre-order stream."""
    n = len(children)
    cnt = _POPCOUNT[children.astype(np.int64)]
    P = np.concatenate([[0], np.cumsum(cnt - 1)])
    idx = np.arange(n, dtype=np.int64)
    lo = int(P.min()) - 1
    keyed = (P[1:] - lo) * n + idx                     # (value, position) of every j
    order = np.argsort(keyed, kind="stable")
    pos = np.searchsorted(keyed[order], (P[:-1] - 1 - lo) * n + idx)
    if np.any(pos >= n):
        raise InputError("truncated octree stream (a subtree does not end)")
    end = order[pos]
    if np.any(P[end + 1] != P[:-1] - 1):
        raise InputError("inconsistent octree stream")
    return end


def _walk(ch: np.ndarray, end: np.ndarray, start: int, key: np.ndarray, depth0: int, stop_depth: int):
    """Breadth-first walk of the subtree at record ``start`` (key (3,), depth ``depth0``) down to
    ``stop_depth``: yields (depth, records, keys, parent records, child bit) per depth."""
    cur = np.array([start], np.int64)
    keys = np.asarray(key, np.int64).reshape(1, 3)
    par_rec = np.full(1, -1, np.int64)
    bits = np.full(1, -1, np.int64)
    cnt = _POPCOUNT[ch]
    for d in range(depth0, TREE_DEPTH + 1):
        if len(cur) == 0:
            return
        yield d, cur, keys, par_rec, bits
        if d == stop_depth:
            return
        inner = cnt[cur] > 0
        par, pkeys = cur[inner], keys[inner]
        if len(par) and d == TREE_DEPTH:
            raise InputError("octree stream deeper than 16 levels")
        nxt = par + 1
        off = _ROOT_KEY >> (d + 1)
        ci, ck, cp, cb = [], [], [], []
        for bit in range(8):
            has = (ch[par] >> bit) & 1 == 1
            c = nxt[has]
            k = pkeys[has].copy()
            for ax in range(3):
                if bit >> ax & 1:
                    k[:, ax] += off
                else:
                    k[:, ax] -= off + (1 if off == 0 else 0)
            ci.append(c); ck.append(k); cp.append(par[has]); cb.append(np.full(len(c), bit))
            nxt[has] = end[c] + 1
        cur, keys = np.concatenate(ci), np.concatenate(ck)
        par_rec, bits = np.concatenate(cp), np.concatenate(cb)


def _decode_subtree(b: np.ndarray, color: bool, end: np.ndarray, start: int = 0,
                    key=(_ROOT_KEY,) * 3, depth0: int = 0) -> Leaves:
    ch = b[:, -1].astype(np.int64)
    cnt = _POPCOUNT[ch]
    out_i, out_k, out_d = [], [], []
    for d, cur, keys, _, _ in _walk(ch, end, start, np.asarray(key), depth0, TREE_DEPTH):
        leaf = cnt[cur] == 0
        out_i.append(cur[leaf]); out_k.append(keys[leaf]); out_d.append(np.full(leaf.sum(), d, np.int8))
    ii = np.concatenate(out_i)
    srt = np.argsort(ii, kind="stable")
    ii = ii[srt]
    val = np.ascontiguousarray(b[ii, :4]).view("<f4").ravel()
    return Leaves(np.concatenate(out_k)[srt], np.concatenate(out_d)[srt], val.astype(np.float32),
                  b[ii, 4:7].copy() if color else None)


def decode_ot(data: bytes) -> Leaves:
    """All leaves of an ``.ot`` stream (``tree.write()``), in OctoMap's leaf-iterator order."""
    _, color, b = _records(data)
    if len(b) == 0:
        return empty_leaves(color)
    return _decode_subtree(b, color, subtree_ends(b[:, -1]))


def cut_subtrees(data: bytes, depth: int, far) -> tuple[bytes, list[tuple[np.ndarray, Leaves]]]:
    """Cut out of an ``.ot`` stream the subtrees at ``depth`` whose node key (3,) makes
    ``far(keys (T, 3)) -> (T,) bool`` true, without decoding the rest. Returns the stream of
    the remaining tree (ancestors left without children dropped; inner values are stale until
    OctoMap's ``updateInnerOccupancy``) and, per cut subtree, its node key and leaves."""
    header, color, b = _records(data)
    if len(b) == 0:
        return data, []
    ch = b[:, -1].astype(np.int64)
    end = subtree_ends(ch)
    levels = list(_walk(ch, end, 0, np.full(3, _ROOT_KEY), 0, depth))
    d, cur, keys, par, bits = levels[-1]
    if d != depth:
        return data, []
    sel = np.asarray(far(keys), bool)
    if not sel.any():
        return data, []
    cut = [(keys[i], _decode_subtree(b, color, end, int(cur[i]), keys[i], depth)) for i in np.flatnonzero(sel)]
    drop = np.zeros(len(b) + 1, np.int64)
    np.add.at(drop, cur[sel], 1)
    np.add.at(drop, end[cur[sel]] + 1, -1)
    keep = np.cumsum(drop)[:-1] == 0
    newch = ch.copy()
    # clear the child bits of the cut nodes; an ancestor left without children goes too
    gone_par, gone_bit = par[sel], bits[sel]
    for lvl in range(len(levels) - 1, 0, -1):
        np.bitwise_and.at(newch, gone_par, ~(1 << gone_bit))
        _, pcur, _, ppar, pbits = levels[lvl - 1]
        empty = (newch[pcur] == 0) & (ch[pcur] != 0)
        keep[pcur[empty]] = False
        gone_par, gone_bit = ppar[empty], pbits[empty]
        if not empty.any() or lvl == 1:
            break
    out = b[keep].copy()
    out[:, -1] = newch[keep].astype(np.uint8)
    head = "".join(f"{line}\n" for line in header)
    head = "\n".join(f"size {len(out)}" if line.startswith("size ") else line for line in header) + "\n"
    return head.encode("ascii") + out.tobytes(), cut


def _morton_prefix(keys: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Morton code of each node's path (3 bits a level, level 0 highest), left-aligned to 48 bits."""
    code = np.zeros(len(keys), np.int64)
    for lvl in range(TREE_DEPTH):
        bit = TREE_DEPTH - 1 - lvl
        idx = ((keys[:, 0] >> bit) & 1) | (((keys[:, 1] >> bit) & 1) << 1) | (((keys[:, 2] >> bit) & 1) << 2)
        code |= np.where(lvl < depth, idx, 0) << (3 * (TREE_DEPTH - 1 - lvl))
    return code


def _parents(cp: np.ndarray, cv: np.ndarray, cc: np.ndarray | None):
    """The parents of nodes at one depth (path prefixes cp (M, 3), log-odds cv (M,), colours cc
    (M, 3) or None): (their prefixes (P, 3), the children's maximum log-odds (OctoMap's inner
    value), the children bit mask (bit x | y << 1 | z << 2), the children's mean colour floored
    or None)."""
    par = cp >> 1
    packed = (par[:, 0] << 32) | (par[:, 1] << 16) | par[:, 2]
    uniq, inv = np.unique(packed, return_inverse=True)
    inv = inv.ravel()
    m = len(uniq)
    pv = np.full(m, -np.inf, np.float32)
    np.maximum.at(pv, inv, cv)
    cidx = (cp[:, 0] & 1) | ((cp[:, 1] & 1) << 1) | ((cp[:, 2] & 1) << 2)
    chb = np.zeros(m, np.int64)
    np.bitwise_or.at(chb, inv, 1 << cidx)
    pp = np.stack([(uniq >> 32) & 0xFFFF, (uniq >> 16) & 0xFFFF, uniq & 0xFFFF], -1)
    if cc is None:
        return pp, pv, chb, None
    cnt = np.bincount(inv, minlength=m)[:, None]
    return pp, pv, chb, np.floor(np.stack([np.bincount(inv, cc[:, j], m) for j in range(3)], -1) / cnt)


def encode_ot(leaves: Leaves, resolution: float, color: bool | None = None) -> bytes:
    """The ``.ot`` stream (``OcTree``, or ``ColorOcTree`` when ``color``; default: whether the
    leaves have colours) of the tree holding exactly ``leaves`` (disjoint, any order)."""
    color = leaves.colors is not None if color is None else color
    n = len(leaves)
    kind = "ColorOcTree" if color else "OcTree"
    rec = 8 if color else 5
    if n == 0:
        return (f"# Octomap OcTree file\nid {kind}\nsize 0\nres {float(resolution)!r}\ndata\n").encode("ascii")
    depth = leaves.depth.astype(np.int64)
    # every node: its path prefix per axis (key >> (16 - d)) and depth
    pref = [leaves.keys >> (TREE_DEPTH - depth)[:, None]]
    dep = [depth]
    val = [leaves.logodds.astype(np.float32)]
    col = [leaves.colors.astype(np.float64) if leaves.colors is not None else np.full((n, 3), 160.0)] if color else []
    P, D, V = pref[0], dep[0], val[0]
    C = col[0] if color else None
    # walk up: level d+1 nodes (leaves at d+1 and inner nodes made for d+1) -> parents at d
    level_p = {d: P[D == d] for d in range(TREE_DEPTH + 1)}
    level_v = {d: V[D == d] for d in range(TREE_DEPTH + 1)}
    level_c = {d: C[D == d] for d in range(TREE_DEPTH + 1)} if color else None
    inner_p, inner_v, inner_c, inner_ch, inner_d = [], [], [], [], []
    child_p, child_v, child_c = np.zeros((0, 3), np.int64), np.zeros(0, np.float32), np.zeros((0, 3))
    for d in range(TREE_DEPTH - 1, -1, -1):
        # children at depth d+1: leaves there plus the inner nodes made in the last step
        cp = np.concatenate([level_p[d + 1], child_p])
        cv = np.concatenate([level_v[d + 1], child_v])
        cc = np.concatenate([level_c[d + 1], child_c]) if color else None
        if len(cp) == 0:
            child_p, child_v, child_c = np.zeros((0, 3), np.int64), np.zeros(0, np.float32), np.zeros((0, 3))
            continue
        pp, pv, chb, pc = _parents(cp, cv, cc)
        inner_p.append(pp); inner_v.append(pv); inner_ch.append(chb); inner_d.append(np.full(len(pp), d))
        if color:
            inner_c.append(pc)
        child_p, child_v, child_c = pp, pv, (pc if color else np.zeros((0, 3)))
    if len(level_p[0]) and inner_p and len(inner_p[-1]) and inner_d[-1][0] == 0:
        raise InputError("octree leaves overlap (the root is both a leaf and an inner node)")
    allp = np.concatenate([P] + inner_p)
    alld = np.concatenate([D] + inner_d)
    allv = np.concatenate([V] + inner_v).astype("<f4")
    allch = np.concatenate([np.zeros(n, np.int64)] + inner_ch)
    # a prefix at depth d as a key for the Morton code: shift back up
    kk = allp << (TREE_DEPTH - alld)[:, None]
    code = _morton_prefix(kk, alld)
    order = np.lexsort((alld, code))
    if np.any((np.diff(code[order]) == 0) & (np.diff(alld[order]) == 0)):
        raise InputError("octree leaves overlap (two leaves hold the same voxel)")
    tot = len(order)
    out = np.zeros((tot, rec), np.uint8)
    out[:, :4] = allv[order].view(np.uint8).reshape(tot, 4)
    if color:
        allc = np.concatenate([C] + inner_c)
        out[:, 4:7] = np.clip(np.round(allc[order]), 0, 255).astype(np.uint8)
    out[:, rec - 1] = allch[order].astype(np.uint8)
    header = f"# Octomap OcTree file\nid {kind}\nsize {tot}\nres {float(resolution)!r}\ndata\n"
    return header.encode("ascii") + out.tobytes()
