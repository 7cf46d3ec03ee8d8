"""Loop candidates proposed by odometry / a frame hypothesis, against hand-computed answers."""

from __future__ import annotations

import numpy as np

from sapling_jax.geometry import make_T, se3_exp, se3_inverse, so3_exp
from sapling_jax.slam.loops import Loop, LoopConfig, predicted, proximity_candidates


def _walk(xy: np.ndarray, yaw: float) -> np.ndarray:
    return np.stack([make_T(so3_exp(np.array([0.0, 0.0, yaw])), np.r_[p, 0.0]) for p in xy])


def test_proximity_candidates_under_a_frame_hypothesis_and_within_a_session():
    # session 0 walks x = 0…9 m; session 1 walks the same line back in its own frame M1' = H⁻¹ · M0
    xs = np.arange(10.0)
    T0 = _walk(np.c_[xs, np.zeros(10)], 0.0)
    H = se3_exp(np.array([3.0, -2.0, 0.0, 0.0, 0.0, 0.7]))  # T_M0_M1'
    T1 = se3_inverse(H) @ _walk(np.c_[xs[::-1] + 0.4, np.full(10, 1.0)], np.pi)
    T_local = np.concatenate([T0, T1])
    session = np.r_[np.zeros(10, int), np.ones(10, int)]
    t_ns = np.arange(20, dtype=np.int64) * 10**9
    cfg = LoopConfig(proximity_m=1.5)
    got = proximity_candidates(1, 0, T_local, session, t_ns, cfg, H)
    # query j of session 1 is at x = 9.4 − j, y = 1: the nearest session-0 keyframe is x = round(9.4 − j)
    assert [(lp.s, lp.t) for lp in got] == [(10 + j, int(round(9.4 - j))) for j in range(10)]
    assert proximity_candidates(1, 0, T_local, session, t_ns, LoopConfig(proximity_m=0.9), H) == []
    # the predicted T_t_s is the true relative pose when H is the truth
    T_W = np.concatenate([T0, H @ T1])
    lp = got[3]
    np.testing.assert_allclose(predicted(lp, T_local, H), se3_inverse(T_W[lp.t]) @ T_W[lp.s], atol=1e-12)

    # within one session: only earlier keyframes outside ± exclusion_s; a loop back to the start at the end
    T = _walk(np.c_[np.r_[xs, xs[::-1][1:]], np.zeros(19)], 0.0)
    got = proximity_candidates(0, 0, T, np.zeros(19, int), np.arange(19, dtype=np.int64) * 10**9,
                               LoopConfig(intra_proximity_m=0.5, exclusion_s=6.5))
    # keyframe i ≥ 10 is at x = 18 − i; the keyframe there earlier is 18 − i, more than 6.5 s before when i > 12
    assert [(lp.s, lp.t) for lp in got] == [(i, 18 - i) for i in range(13, 19)]
    assert all(isinstance(lp, Loop) and np.isnan(lp.sc_distance) for lp in got)


def test_within_a_session_the_adjacent_lawnmower_row_is_a_candidate():
    # two 40 m rows 10 m apart, walked out and back at 1 m/s: row 2's keyframe at x is 10 m from row 1's at x
    xs = np.arange(41.0)
    T = np.concatenate([_walk(np.c_[xs, np.zeros(41)], 0.0), _walk(np.c_[xs[::-1], np.full(41, 10.0)], np.pi)])
    session, t_ns = np.zeros(82, int), np.arange(82, dtype=np.int64) * 10**9
    got = proximity_candidates(0, 0, T, session, t_ns, LoopConfig())  # intra_proximity_m = 15 m
    # row 2's keyframe 41 + j lies at x = 40 − j, 10 m from row 1's keyframe 40 − j, 2j + 1 s earlier: that one
    # once 2j + 1 ≥ 30 s; before, the nearest earlier keyframe outside the exclusion, i = 11 + j (Δt = 30 s), while
    # within 15 m: |(40 − j) − (11 + j)| ≤ √(15² − 10²) = 11.2 m ⇔ j ≥ 9
    want = [(41 + j, 11 + j) for j in range(9, 15)] + [(41 + j, 40 - j) for j in range(15, 41)]
    assert [(lp.s, lp.t) for lp in got] == want
    assert proximity_candidates(0, 0, T, session, t_ns, LoopConfig(intra_proximity_m=8.0)) == []
