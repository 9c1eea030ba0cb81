"""Eager enumeration of a cell complex: the BSP of Fig. 6, breadth-first and vectorised.

``enumerate_cells(cx)`` builds every non-empty cell of a ``CellComplex`` (``cx.enumerate()``) and
caches it in the complex; for small nets, tests and pictures (the planners use the lazy complex).
"""
from __future__ import annotations

import time

import numpy as np

from ..geometry import lp
from .partition import Cell, _bar


def enumerate_cells(cx, progress: bool = False) -> list:
    """All cells by the BSP of Fig. 6: bits in order (layer by layer; a deep layer's hyperplane
    uses the node's prefix), breadth-first over all nodes at once.

    Each node carries a point set containing all vertices of its polytope (walls and the bits
    that cut it so far), each point with the set of constraints active at it.  Splitting by
    bit k is decided exactly from the values at the points (max <= 2 tol or min >= -2 tol: the
    far side is a slab thinner than 2 tol, so its Chebyshev radius is <= tol); the new vertices
    lie on the edges crossing the hyperplane, i.e. on pairs of points on opposite sides that
    share >= d - 1 active constraints (double description).  No LP is needed except at the end
    for leaves whose vertex centroid does not prove a ball of radius > tol.
    """
    t0, l0 = time.perf_counter(), lp.COUNTER["lps"]
    d, tol, net = cx.dim, cx.tol, cx.network
    eps = 1e-9 * (1.0 + float(np.max(np.abs(np.r_[cx.lower, cx.upper]))))
    n_c = 2 * d + cx.n_bits                         # constraints: walls, then bits
    n_w = (n_c + 63) // 64
    # root: the 2^d corners of D with their active walls
    corners = np.array(np.meshgrid(*[[0, 1]] * d, indexing="ij")).reshape(d, -1).T.astype(bool)
    V = np.where(corners, cx.upper, cx.lower)
    act = np.zeros((V.shape[0], n_c), dtype=bool)
    act[:, :d] = corners
    act[:, d: 2 * d] = ~corners
    M = _pack(act, n_w)
    vid = np.zeros(V.shape[0], dtype=np.int64)
    node_bits = np.zeros((1, 0), dtype=bool)
    layer_end = np.cumsum(net.layer_sizes)
    deep = len(net.layer_sizes) > 1
    S_glob, s_glob = cx.bit_hyperplanes(np.zeros(cx.n_bits, dtype=bool))  # exact for layer 1 and regions
    S_node = None                                       # deep layers: (n_nodes, n_bits, d), (n_nodes, n_bits)
    bar = _bar(progress, "BSP bits", total=cx.n_bits)
    for k in range(cx.n_bits):
        n_nodes = node_bits.shape[0]
        layer = int(np.searchsorted(layer_end, k, side="right")) if k < cx.n_neurons else -1
        if deep and layer >= 1:
            if k == layer_end[layer - 1]:               # first neuron of a new layer: per-node rows
                pad = np.zeros(cx.n_bits, dtype=bool)
                Sl, sl = [], []
                for bits in node_bits:
                    pad[:k] = bits
                    Sb, sb = cx.bit_hyperplanes(pad)
                    Sl.append(Sb); sl.append(sb)
                S_node = (np.array(Sl), np.array(sl))
            a, beta = S_node[0][:, k], S_node[1][:, k]
            v = np.einsum("ij,ij->i", V, a[vid]) + beta[vid]
            nrm = np.linalg.norm(a, axis=1)
        else:
            a1, b1 = S_glob[k], s_glob[k]
            n1 = np.linalg.norm(a1)
            nrm = np.full(n_nodes, n1)
            v = V @ (a1 / max(n1, 1e-300)) + b1 / max(n1, 1e-300)
        const = nrm <= 1e-12
        if deep and layer >= 1:
            v = v / np.where(const, 1.0, nrm)[vid]
        # each node's points are contiguous (blocks in any order)
        starts = np.flatnonzero(np.r_[True, vid[1:] != vid[:-1]])
        gid = vid[starts]
        vmax = np.empty(n_nodes); vmin = np.empty(n_nodes)
        vmax[gid] = np.maximum.reduceat(v, starts)
        vmin[gid] = np.minimum.reduceat(v, starts)
        has1, has0 = vmax > 2 * tol, vmin < -2 * tol
        if np.any(const):                               # dead neuron of a deep layer: sign of beta
            ci = np.flatnonzero(const)
            has1[ci] = beta[ci] >= 0
            has0[ci] = ~has1[ci]
        if cx._bit_const[k] >= 0:                     # region face not cutting D
            has1[:] = cx._bit_const[k] == 1
            has0[:] = ~has1
        split = has0 & has1
        on = np.abs(v) <= eps
        if cx._bit_const[k] < 0 and np.any(on):       # points on the hyperplane: bit k active there
            _set_bit(M, on, 2 * d + k)
        # children ids: (node, side) in node order
        child = np.full((n_nodes, 2), -1, dtype=np.int64)
        has = np.c_[has0, has1]
        cl = np.argwhere(has)
        child[cl[:, 0], cl[:, 1]] = np.arange(cl.shape[0])
        sp_pt = split[vid]
        # points of unsplit nodes go to their only child; of split nodes to the side(s) they are on
        keep_one = ~sp_pt
        side_one = np.where(has1[vid], 1, 0)
        keep_V, keep_M, keep_id = V[keep_one], M[keep_one], child[vid[keep_one], side_one[keep_one]]
        parts_V, parts_M, parts_id = [], [], []
        if np.any(split):
            sv, svid, sM = v[sp_pt], vid[sp_pt], M[sp_pt]
            sV = V[sp_pt]
            up, dn = sv >= -eps, sv <= eps
            parts_V += [sV[up], sV[dn]]
            parts_M += [sM[up], sM[dn]]
            parts_id += [child[svid[up], 1], child[svid[dn], 0]]
            # new vertices on edges: pairs (p: v > eps, q: v < -eps) of the same node
            pi = np.flatnonzero(sv > eps)
            qi = np.flatnonzero(sv < -eps)
            pp, qq = _edge_pairs(sM[pi], sM[qi], svid[pi], svid[qi], d)
            pp, qq = pi[pp], qi[qq]
            if pp.size:
                t = sv[pp] / (sv[pp] - sv[qq])
                Vn = sV[pp] + t[:, None] * (sV[qq] - sV[pp])
                nid = svid[pp]
                # exact active sets of the new points: walls and bits <= k on which they lie
                actn = np.zeros((Vn.shape[0], n_c), dtype=bool)
                actn[:, :d] = np.abs(Vn - cx.upper) <= eps
                actn[:, d: 2 * d] = np.abs(Vn - cx.lower) <= eps
                if S_node is not None:    # deep layers (and region bits after them): per-node rows
                    Sg, sg = S_node[0][nid, : k + 1], S_node[1][nid, : k + 1]
                    val = np.einsum("ijk,ik->ij", Sg, Vn) + sg
                    nr = np.linalg.norm(Sg, axis=2)
                else:
                    val = Vn @ S_glob[: k + 1].T + s_glob[: k + 1]
                    nr = np.linalg.norm(S_glob[: k + 1], axis=1)
                actn[:, 2 * d: 2 * d + k + 1] = (np.abs(val) <= eps * np.maximum(nr, 1e-300)) \
                    & (cx._bit_const[: k + 1] < 0)
                actn[:, 2 * d + k] = True
                Mn = _pack(actn, n_w)
                parts_V += [Vn, Vn]
                parts_M += [Mn, Mn]
                parts_id += [child[nid, 1], child[nid, 0]]
        if parts_V:    # points of split nodes: grouped by child and appended as new blocks
            sid = np.concatenate(parts_id)
            order = np.argsort(sid, kind="stable")
            V = np.concatenate([keep_V, np.concatenate(parts_V)[order]])
            M = np.concatenate([keep_M, np.concatenate(parts_M)[order]])
            vid = np.concatenate([keep_id, sid[order]])
        else:
            V, M, vid = keep_V, keep_M, keep_id
        nb = np.empty((cl.shape[0], k + 1), dtype=bool)
        nb[:, :k] = node_bits[cl[:, 0]]
        nb[:, k] = cl[:, 1].astype(bool)
        node_bits = nb
        if S_node is not None:
            S_node = (S_node[0][cl[:, 0]], S_node[1][cl[:, 0]])
        if bar is not None:
            bar.update(1)
            bar.set_postfix(nodes=n_nodes, points=V.shape[0])
    if bar is not None:
        bar.close()
    # leaves: the vertex centroid proves non-emptiness when its slack exceeds tol; else one LP
    starts = np.flatnonzero(np.r_[True, vid[1:] != vid[:-1]])
    counts = np.diff(np.r_[starts, vid.size])
    cen = np.empty((node_bits.shape[0], d))
    cen[vid[starts]] = np.add.reduceat(V, starts, axis=0) / counts[:, None]
    slack = np.minimum(cen - cx.lower, cx.upper - cen).min(axis=1)
    if deep:
        for i, bits in enumerate(node_bits):
            S, s0 = cx.bit_hyperplanes(bits)
            nr = np.linalg.norm(S, axis=1)
            ok = nr > 1e-12
            val = np.where(bits, 1.0, -1.0) * (S @ cen[i] + s0)
            slack[i] = min(slack[i], np.min(val[ok] / nr[ok]) if np.any(ok) else np.inf)
    else:
        nr = np.linalg.norm(S_glob, axis=1)
        val = np.where(node_bits, 1.0, -1.0) * (cen @ S_glob.T + s_glob) / np.maximum(nr, 1e-300)
        slack = np.minimum(slack, val.min(axis=1) if cx.n_bits else np.inf)
    cells = []
    allkeys = (node_bits.view(np.uint8) + 48).tobytes().decode("ascii")
    nbit = cx.n_bits
    for i, bits in enumerate(node_bits):
        key = allkeys[i * nbit: (i + 1) * nbit]
        if key in cx._cache:
            c = cx._cache[key]
            if c is not None:
                cells.append(c)
            continue
        if slack[i] > tol:
            c = Cell(cx, bits, cen[i], key=key)
        else:
            poly, rowbits = cx.cell_polytope(bits)
            centre, radius = poly.chebyshev_ball()
            c = Cell(cx, bits, centre, poly, rowbits, (centre, radius)) if radius > tol else None
        cx._cache[key] = c
        if c is not None:
            cx.stats["cells_built"] += 1
            cells.append(c)
        else:
            cx.stats["empty"] += 1
    cx.stats["lps"] += lp.COUNTER["lps"] - l0
    cx.stats["seconds"] += time.perf_counter() - t0
    return cells

# ------------------------------------------------------------------ labels


def _pack(act: np.ndarray, n_w: int) -> np.ndarray:
    """Boolean active-constraint matrix (N, n_c) -> (N, n_w) uint64 bitmasks."""
    packed = np.packbits(act, axis=1, bitorder="little")
    out = np.zeros((act.shape[0], 8 * n_w), dtype=np.uint8)
    out[:, : packed.shape[1]] = packed
    return out.view(np.uint64)


def _set_bit(M: np.ndarray, rows: np.ndarray, bit: int) -> None:
    M[rows, bit // 64] |= np.uint64(1) << np.uint64(bit % 64)


_MULT = None


def _edge_pairs(Mp, Mq, gp, gq, d):
    """Index pairs (i, j), gp[i] == gq[j], whose active sets share >= d - 1 constraints (the
    combinatorial adjacency test of double description).  Points with exactly d active
    constraints are joined through hashes of their (d - 1)-subsets (each an edge's constraint set);
    the others (degenerate points) are tested against every point of their node."""
    global _MULT
    n_w = Mp.shape[1]
    if _MULT is None or _MULT.size < n_w:
        _MULT = (np.random.default_rng(12345).integers(1, 2**63, size=max(n_w, 8), dtype=np.uint64) | np.uint64(1))
    mult = _MULT[:n_w]
    cp, cq = np.bitwise_count(Mp).sum(axis=1), np.bitwise_count(Mq).sum(axis=1)
    sp, sq = np.flatnonzero(cp == d), np.flatnonzero(cq == d)

    def keys(M, idx):
        """(point index, hash of its active set minus one constraint) for each active constraint."""
        Ms = M[idx]
        with np.errstate(over="ignore"):
            H = (Ms * mult).sum(axis=1, dtype=np.uint64)
            out_i, out_h = [], []
            for w in range(n_w):
                m = Ms[:, w].copy()
                for _ in range(d):
                    lsb = m & (~m + np.uint64(1))
                    nz = np.flatnonzero(lsb)
                    if nz.size == 0:
                        break
                    out_i.append(idx[nz])
                    out_h.append(H[nz] - mult[w] * lsb[nz])
                    m ^= lsb
        if not out_i:
            return np.zeros(0, np.int64), np.zeros(0, np.uint64)
        return np.concatenate(out_i), np.concatenate(out_h)

    ip, hp = keys(Mp, sp)
    iq, hq = keys(Mq, sq)
    # join on (node, hash): in a simple polytope each (d - 1)-subset is one edge, met by at most
    # two points; a pair is two neighbours in sorted order with equal keys on opposite sides
    with np.errstate(over="ignore"):
        key = np.r_[hp ^ (gp[ip].astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)),
                    hq ^ (gq[iq].astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15))]
    who = np.r_[ip, iq]
    side = np.r_[np.zeros(ip.size, bool), np.ones(iq.size, bool)]
    order = np.argsort(key)
    key, who, side = key[order], who[order], side[order]
    m = np.flatnonzero((key[1:] == key[:-1]) & (side[1:] != side[:-1]))
    first_p = ~side[m]
    P = [np.where(first_p, who[m], who[m + 1])]
    Q = [np.where(first_p, who[m + 1], who[m])]
    # degenerate points: all pairs within their node
    dp, dq = np.flatnonzero(cp != d), np.flatnonzero(cq != d)
    if dp.size:
        a, b2 = _pairs_by_group(gp[dp], gq)
        P.append(dp[a]); Q.append(b2)
    if dq.size:
        sp_all = np.flatnonzero(cp == d)
        a, b2 = _pairs_by_group(gp[sp_all], gq[dq])
        P.append(sp_all[a]); Q.append(dq[b2])
    P, Q = np.concatenate(P), np.concatenate(Q)
    if P.size:
        ok = np.bitwise_count(Mp[P] & Mq[Q]).sum(axis=1) >= d - 1
        P, Q = P[ok], Q[ok]
        if dp.size or dq.size:   # a pair may be found twice
            u = np.unique(np.c_[P, Q], axis=0)
            P, Q = u[:, 0], u[:, 1]
    return P, Q


def _pairs_by_group(gp: np.ndarray, gq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All index pairs (i, j) with gp[i] == gq[j] (any order of gp, gq)."""
    if gp.size == 0 or gq.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    op, oq = np.argsort(gp, kind="stable"), np.argsort(gq, kind="stable")
    gp, gq = gp[op], gq[oq]
    groups = np.intersect1d(gp, gq)
    p_start = np.searchsorted(gp, groups); p_cnt = np.searchsorted(gp, groups, side="right") - p_start
    q_start = np.searchsorted(gq, groups); q_cnt = np.searchsorted(gq, groups, side="right") - q_start
    n_pair = p_cnt * q_cnt
    total = int(n_pair.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    g = np.repeat(np.arange(groups.size), n_pair)
    off = np.arange(total) - np.repeat(np.cumsum(n_pair) - n_pair, n_pair)
    qc = q_cnt[g]
    return op[p_start[g] + off // qc], oq[q_start[g] + off % qc]
