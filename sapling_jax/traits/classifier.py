"""Wood probability from point features: logistic regression on a quadratic expansion.

With ``x̂ = (x − μ) / σ`` the standardised features (``features.point_features``) and
``φ(x̂) = [1, x̂, x̂_i x̂_j (i ≤ j)]``, ``P(wood | x) = 1 / (1 + exp(−wᵀ φ(x̂)))``. The weights are fitted by
ridge-regularised Newton steps (IRLS) on labelled synthetic clouds of one sapling (``benchmarks/traits.py
fit``) and stored in ``configs/traits/wood/``. The quadratic terms let one linear model draw the curved
boundaries a twig (thin, linear, few neighbours) and a stem (a wide cylinder) need on the same side.
A second stage (auto-context) sees the features again beside the first stage's ``P`` at the point and its
mean over the 8/16/32/64 nearest neighbours (and its spread over 16): a twig point whose own neighbourhood
looks leafy is still wood when the points along it are. The final probabilities are averaged over each
point's ``k`` nearest neighbours (``rounds`` times): a leaf blade or a branch is a spatially coherent patch.
The ridge-IRLS fit is written here (a few lines of numpy) rather than taking scikit-learn as a dependency
for one logistic regression; inference is a matrix product and a sigmoid.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class WoodModel:
    names: list[str]  # feature names, in column order
    mean: np.ndarray  # (F,) μ
    scale: np.ndarray  # (F,) σ
    weights: np.ndarray  # (1 + F + F(F+1)/2,) w over φ

    def as_dict(self) -> dict:
        return {"names": list(self.names), "mean": self.mean.tolist(), "scale": self.scale.tolist(),
                "weights": self.weights.tolist()}


def model_from_config(cfg: Mapping) -> WoodModel:
    """:class:`WoodModel` from its config mapping; ValueError when the sizes do not agree."""
    m = WoodModel(list(cfg["names"]), np.asarray(cfg["mean"], np.float64), np.asarray(cfg["scale"], np.float64),
                  np.asarray(cfg["weights"], np.float64))
    f = len(m.names)
    if len(m.mean) != f or len(m.scale) != f or len(m.weights) != 1 + f + f * (f + 1) // 2:
        raise ValueError(f"wood model sizes disagree: {f} names, {len(m.mean)} means, {len(m.scale)} scales, "
                         f"{len(m.weights)} weights (need {1 + f + f * (f + 1) // 2})")
    return m


def quadratic(x: np.ndarray) -> np.ndarray:
    """φ(x) = [1, x, x_i x_j for i ≤ j]: (N, F) → (N, 1 + F + F(F+1)/2)."""
    i, j = np.triu_indices(x.shape[1])
    return np.hstack([np.ones((len(x), 1)), x, x[:, i] * x[:, j]])


def fit_wood_model(features: np.ndarray, is_wood: np.ndarray, names: list[str], ridge: float = 10.0,
                   iterations: int = 30) -> WoodModel:
    """Ridge-regularised logistic regression (Newton/IRLS): ``min −Σ log p(y|x) + ridge/2 ‖w‖²``."""
    mean = features.mean(axis=0)
    scale = features.std(axis=0) + 1e-9
    X = quadratic((features - mean) / scale)
    y = np.asarray(is_wood, np.float64)
    w = np.zeros(X.shape[1])
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-X @ w))
        H = X.T @ (X * (p * (1 - p))[:, None]) + ridge * np.eye(len(w))
        step = np.linalg.solve(H, X.T @ (p - y) + ridge * w)
        w -= step
        if np.max(np.abs(step)) < 1e-8:
            break
    return WoodModel(list(names), mean, scale, w)


def wood_probability(model: WoodModel, features: np.ndarray) -> np.ndarray:
    """(N,) P(wood) of each feature row: ``wᵀφ(x̂) = w₀ + w₁ᵀx̂ + x̂ᵀ W₂ x̂`` (W₂ upper triangular), which
    never builds the (N, F²/2) expansion."""
    x = (features - model.mean) / model.scale
    f = x.shape[1]
    i, j = np.triu_indices(f)
    W = np.zeros((f, f))
    W[i, j] = model.weights[1 + f:]
    z = model.weights[0] + x @ model.weights[1:1 + f] + np.einsum("ni,ni->n", x @ W, x)
    return 1.0 / (1.0 + np.exp(-np.clip(z, -50, 50)))


CONTEXT_K = (8, 16, 32, 64)


def context_names() -> list[str]:
    return ["p_wood"] + [f"p_wood_mean@{k}" for k in CONTEXT_K] + ["p_wood_std@16"]


def context_features(p: np.ndarray, xyz: np.ndarray, nbr: np.ndarray | None = None) -> np.ndarray:
    """(N, 6) the stage's ``P`` at each point, its mean over the ``CONTEXT_K`` nearest neighbours, its std
    over 16; ``nbr`` (N, ≥ 64) neighbour indices, nearest first (queried when None)."""
    j = nbr if nbr is not None else cKDTree(xyz).query(xyz, k=min(max(CONTEXT_K), len(xyz)), workers=-1)[1]
    j = j.reshape(len(xyz), -1)
    cols = [p] + [p[j[:, :k]].mean(axis=1) for k in CONTEXT_K] + [p[j[:, :16]].std(axis=1)]
    return np.stack(cols, axis=1)


def cascade_probability(stages: list[WoodModel], features: np.ndarray, xyz: np.ndarray,
                        nbr: np.ndarray | None = None) -> np.ndarray:
    """(N,) P(wood) of the last stage; stage ``s > 0`` sees ``[features, context_features(P_{s−1})]``."""
    p = wood_probability(stages[0], features)
    for model in stages[1:]:
        p = wood_probability(model, np.hstack([features, context_features(p, xyz, nbr)]))
    return p


def fit_cascade(clouds: list[tuple[np.ndarray, np.ndarray, np.ndarray]], names: list[str], n_stages: int = 2,
                ridge: float = 10.0) -> list[WoodModel]:
    """Stages fitted in turn on ``clouds`` = [(features, is_wood, xyz)], each on the previous one's output."""
    y = np.concatenate([w for _, w, _ in clouds])
    stages = [fit_wood_model(np.vstack([f for f, _, _ in clouds]), y, names, ridge)]
    for _ in range(1, n_stages):
        X = [np.hstack([f, context_features(cascade_probability(stages, f, xyz), xyz)]) for f, _, xyz in clouds]
        stages.append(fit_wood_model(np.vstack(X), y, names + context_names(), ridge))
    return stages


def smooth(values: np.ndarray, xyz: np.ndarray, k: int = 8, rounds: int = 2,
           nbr: np.ndarray | None = None) -> np.ndarray:
    """Mean of ``values`` over each point's ``k`` nearest neighbours (itself included), ``rounds`` times;
    ``nbr`` (N, ≥ k) neighbour indices, nearest first (queried when None)."""
    if k <= 1 or rounds <= 0:
        return values
    if nbr is not None and nbr.shape[1] >= k:
        j = nbr[:, :k]
    else:
        j = cKDTree(xyz).query(xyz, k=min(k, len(xyz)), workers=-1)[1].reshape(len(xyz), -1)
    for _ in range(rounds):
        values = values[j].mean(axis=1)
    return values
