"""Scan Context place descriptors (Kim & Kim 2018): rings × sectors of max point height.

``SC[r, s] = max z`` of the points in ring ``r`` (range bin up to ``max_range``) and sector ``s``
(azimuth bin), heights offset by ``z_offset`` so occupied bins are positive and empty ones zero.
Two descriptors are compared by the column-wise cosine distance minimised over column shifts;
the best shift is the relative yaw. Candidates come from a KD-tree over the rotation-invariant
ring keys (row occupancy). Heights are only comparable between visits in a gravity-levelled frame (a
handheld device is pitched: a 12° pitch moves a point 40 m ahead by 8 m in the base frame's z, and
differently for opposite walking directions), so submaps are levelled first with the SLAM roll and
pitch, :func:`levelling`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class ScanContextConfig:
    rings: int = 20
    sectors: int = 60
    max_range_m: float = 80.0
    z_offset_m: float = 2.0
    n_candidates: int = 10
    threshold: float = 0.13


def scan_context(xyz: np.ndarray, cfg: ScanContextConfig) -> np.ndarray:
    """(rings, sectors) descriptor of a scan in its sensor/base frame."""
    xyz = np.asarray(xyz, np.float64).reshape(-1, 3)
    rng = np.hypot(xyz[:, 0], xyz[:, 1])
    keep = (rng < cfg.max_range_m) & (rng > 1e-3)
    xyz, rng = xyz[keep], rng[keep]
    ring = np.minimum((rng / cfg.max_range_m * cfg.rings).astype(int), cfg.rings - 1)
    azi = np.arctan2(xyz[:, 1], xyz[:, 0]) + np.pi  # [0, 2π]
    sector = np.minimum((azi / (2 * np.pi) * cfg.sectors).astype(int), cfg.sectors - 1)
    sc = np.zeros(cfg.rings * cfg.sectors)
    np.maximum.at(sc, ring * cfg.sectors + sector, np.maximum(xyz[:, 2] + cfg.z_offset_m, 0.0))
    return sc.reshape(cfg.rings, cfg.sectors)


def levelling(T_M_base: np.ndarray) -> np.ndarray:
    """``R_L_base`` (3×3): the base rotation with its yaw removed, ``R_L_base = Rz(−ψ) R_M_base`` (the map frame
    is gravity-aligned, so ``L`` is the base frame levelled: z up, x along the base's heading)."""
    R = np.asarray(T_M_base, np.float64)[:3, :3]
    psi = np.arctan2(R[1, 0], R[0, 0])
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ R


def ring_key(sc: np.ndarray) -> np.ndarray:
    """Rotation-invariant key: fraction of occupied sectors per ring, (rings,)."""
    return (np.asarray(sc) > 0).mean(axis=-1)


def sc_distance(query: np.ndarray, cand: np.ndarray) -> tuple[float, int]:
    """``(1 − mean column cosine, shift)`` minimised over column shifts of ``cand``.

    ``shift`` is the number of sectors by which ``cand``'s columns are rolled to match ``query``;
    :func:`shift_to_yaw` turns it into the yaw of the query's sensor in the candidate's frame.
    The mean runs over the columns occupied in either descriptor (the reference implementation uses
    those occupied in both, which rewards shifts that overlap little).
    """
    S = query.shape[1]
    nq, nc = np.linalg.norm(query, axis=0), np.linalg.norm(cand, axis=0)
    qn = query / np.maximum(nq, 1e-12)
    cn = cand / np.maximum(nc, 1e-12)
    cos = qn.T @ cn  # cos[j, m]: query column j vs candidate column m
    idx = (np.arange(S)[:, None] + np.arange(S)[None, :]) % S  # idx[j, k] = (j + k) mod S
    cos_shift = np.take_along_axis(cos, idx, axis=1)  # [j, k] = cos(q_j, c_{j+k})
    valid = (nq[:, None] > 0) & (nc[idx] > 0)
    # Columns occupied in only one descriptor count as dissimilar: with a narrow field of view a shift
    # that overlaps one or two columns must not score as a perfect match.
    n_occ = max(int((nq > 0).sum()), int((nc > 0).sum()), 1)
    sim = (cos_shift * valid).sum(axis=0) / n_occ
    k = int(np.argmax(sim))
    return float(1.0 - sim[k]), k


def shift_to_yaw(shift: int, sectors: int) -> float:
    """Yaw (rad) of the query sensor in the candidate sensor's frame for a best column ``shift``.

    Query column ``j`` matched candidate column ``j + k``: a point at query azimuth ``a`` is at
    candidate azimuth ``a + k·Δ``, so ``R_cand_query`` is a rotation by ``+k·Δ`` about z.
    """
    return float(shift) * 2.0 * np.pi / sectors


class ScanContextDatabase:
    """Descriptors of a set of keyframes with a ring-key KD-tree for candidate retrieval."""

    def __init__(self, descriptors: np.ndarray, cfg: ScanContextConfig):
        self.desc = np.asarray(descriptors, np.float64)
        self.cfg = cfg
        self.tree = cKDTree(ring_key(self.desc)) if len(self.desc) else None

    def query(self, sc: np.ndarray, exclude: np.ndarray | None = None) -> list[tuple[int, float, int]]:
        """Best matches ``(index, distance, shift)`` among the ``n_candidates`` nearest ring keys,
        sorted by distance; ``exclude`` is a boolean mask of database entries not to return."""
        if self.tree is None:
            return []
        k = min(len(self.desc), self.cfg.n_candidates * (3 if exclude is not None else 1))
        _, idx = self.tree.query(ring_key(sc), k=k)
        idx = np.atleast_1d(idx)
        out = []
        for i in idx:
            if exclude is not None and exclude[i]:
                continue
            d, s = sc_distance(sc, self.desc[i])
            out.append((int(i), d, s))
            if len(out) == self.cfg.n_candidates:
                break
        return sorted(out, key=lambda m: m[1])
