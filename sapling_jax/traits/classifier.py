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

from sapling_jax.traits.features import path_context, path_context_feature_names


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
                   iterations: int = 30, sample_weight: np.ndarray | None = None) -> WoodModel:
    """Ridge-regularised logistic regression (Newton/IRLS): ``min −Σ_n a_n log p(y_n|x_n) + ridge/2 ‖w‖²``
    with sample weights ``a_n`` (1 when None)."""
    a = np.ones(len(features)) if sample_weight is None else np.asarray(sample_weight, np.float64)
    mean = np.average(features, axis=0, weights=a)
    scale = np.sqrt(np.average((features - mean) ** 2, axis=0, weights=a)) + 1e-9
    X = quadratic((features - mean) / scale)
    y = np.asarray(is_wood, np.float64)
    w = np.zeros(X.shape[1])
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-np.clip(X @ w, -50, 50)))
        H = X.T @ (X * (a * p * (1 - p))[:, None]) + ridge * np.eye(len(w))
        step = np.linalg.solve(H, X.T @ (a * (p - y)) + ridge * w)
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


PATH_CONTEXT_M = (0.02, 0.08)  # path lengths ℓ of features.path_context


def path_context_names() -> list[str]:
    return path_context_feature_names(PATH_CONTEXT_M)


def uses_path_context(model) -> bool:
    """Whether a stage reads the previous stage's P along the path forest (its names end with those features)."""
    return list(model.names[-len(path_context_names()):]) == path_context_names()


def stage_context(p: np.ndarray, xyz: np.ndarray, nbr: np.ndarray | None, forest, path: bool) -> list[np.ndarray]:
    """The context columns of a stage after one that gave ``p``: :func:`context_features`, and with ``path``
    :func:`features.path_context` on ``forest`` (:func:`features.path_forest`'s (parent, root))."""
    cols = [context_features(p, xyz, nbr)]
    if path:
        if forest is None:
            raise ValueError("this wood model's stage reads P along the path forest: pass forest")
        cols.append(path_context(p, forest[0], xyz, PATH_CONTEXT_M))
    return cols


def cascade_probability(stages: list, features: np.ndarray, xyz: np.ndarray,
                        nbr: np.ndarray | None = None, forest=None) -> np.ndarray:
    """(N,) P(wood) of the last stage (:class:`WoodModel` or :class:`MlpWoodModel`); stage ``s > 0`` sees
    ``[features, context_features(P_{s−1})]`` and, where it was fitted so, the path context of ``P_{s−1}``
    on ``forest``."""
    p = stage_probability(stages[0], features)
    for model in stages[1:]:
        p = stage_probability(model, np.hstack([features, *stage_context(p, xyz, nbr, forest,
                                                                         uses_path_context(model))]))
    return p


def fit_cascade(clouds: list[tuple], names: list[str], n_stages: int = 2, ridge: float = 10.0) -> list[WoodModel]:
    """Stages fitted in turn on ``clouds`` = [(features, is_wood, xyz)] or [(features, is_wood, xyz, weight)]
    (weight (N,) per point: 0 leaves a point out of the fit but in its neighbours' context), each stage on
    the previous one's output."""
    y = np.concatenate([c[1] for c in clouds])
    a = np.concatenate([c[3] if len(c) > 3 else np.ones(len(c[1])) for c in clouds])
    stages = [fit_wood_model(np.vstack([c[0] for c in clouds]), y, names, ridge, sample_weight=a)]
    for _ in range(1, n_stages):
        X = [np.hstack([c[0], context_features(cascade_probability(stages, c[0], c[2]), c[2])]) for c in clouds]
        stages.append(fit_wood_model(np.vstack(X), y, names + context_names(), ridge, sample_weight=a))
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


@dataclass
class MlpWoodModel:
    """``P(wood | x) = σ(W_L h_{L−1} + b_L)``, ``h_l = relu(W_l h_{l−1} + b_l)``, ``h_0 = x̂ = (x − μ) / σ``."""

    names: list[str]
    mean: np.ndarray  # (F,) μ
    scale: np.ndarray  # (F,) σ
    layers: list[tuple[np.ndarray, np.ndarray]]  # (W_l (in, out), b_l (out,))

    def as_dict(self) -> dict:
        return {"kind": "mlp", "names": list(self.names), "mean": self.mean.tolist(), "scale": self.scale.tolist(),
                "layers": [{"W": w.tolist(), "b": b.tolist()} for w, b in self.layers]}


def stage_from_config(cfg: Mapping) -> WoodModel | MlpWoodModel:
    """A cascade stage from its config mapping: ``kind: mlp`` or the quadratic logistic model."""
    if cfg.get("kind") != "mlp":
        return model_from_config(cfg)
    layers = [(np.asarray(x["W"], np.float32), np.asarray(x["b"], np.float32)) for x in cfg["layers"]]
    m = MlpWoodModel(list(cfg["names"]), np.asarray(cfg["mean"], np.float32), np.asarray(cfg["scale"], np.float32),
                     layers)
    sizes = [len(m.names)] + [w.shape[1] for w, _ in layers]
    if layers[0][0].shape[0] != len(m.names) or sizes[-1] != 1 or any(
            w.shape != (a, b) or len(bias) != b for (w, bias), a, b in zip(layers, sizes[:-1], sizes[1:])):
        raise ValueError(f"wood MLP sizes disagree: {len(m.names)} names, layers "
                         f"{[tuple(w.shape) for w, _ in layers]}")
    return m


def mlp_probability(model: MlpWoodModel, features: np.ndarray) -> np.ndarray:
    h = ((features - model.mean) / model.scale).astype(np.float32)
    for w, b in model.layers[:-1]:
        h = np.maximum(h @ w + b, 0.0)
    z = (h @ model.layers[-1][0] + model.layers[-1][1])[:, 0]
    return 1.0 / (1.0 + np.exp(-np.clip(z.astype(np.float64), -50, 50)))


def fit_mlp(features: np.ndarray, is_wood: np.ndarray, names: list[str], sample_weight: np.ndarray | None = None,
            hidden=(64, 64), steps: int = 4000, batch: int = 4096, lr: float = 3e-3, l2: float = 1e-4,
            seed: int = 0) -> MlpWoodModel:
    """Weighted cross-entropy + ``l2 Σ ‖W_l‖²`` minimised by Adam (optax) on minibatches (JAX, CPU is enough)."""
    import jax
    import jax.numpy as jnp
    import optax

    x = np.asarray(features, np.float32)
    a = np.ones(len(x), np.float32) if sample_weight is None else np.asarray(sample_weight, np.float32)
    a = a / a.mean()
    mean, scale = x.mean(axis=0), x.std(axis=0) + 1e-6
    x = (x - mean) / scale
    y = np.asarray(is_wood, np.float32)
    key = jax.random.PRNGKey(seed)
    sizes = [x.shape[1], *hidden, 1]
    params = []
    for n_in, n_out in zip(sizes[:-1], sizes[1:]):
        key, k = jax.random.split(key)
        params.append((jax.random.normal(k, (n_in, n_out)) * np.sqrt(2.0 / n_in), jnp.zeros(n_out)))

    def loss(ps, xb, yb, ab):
        h = xb
        for w, b in ps[:-1]:
            h = jax.nn.relu(h @ w + b)
        z = (h @ ps[-1][0] + ps[-1][1])[:, 0]
        ce = jnp.sum(ab * optax.sigmoid_binary_cross_entropy(z, yb)) / jnp.sum(ab)
        return ce + l2 * sum(jnp.sum(w**2) for w, _ in ps)

    opt = optax.adam(lr)
    state = opt.init(params)

    @jax.jit
    def step(ps, st, xb, yb, ab):
        g = jax.grad(loss)(ps, xb, yb, ab)
        updates, st = opt.update(g, st)
        return optax.apply_updates(ps, updates), st

    rng = np.random.default_rng(seed)
    for _ in range(steps):
        i = rng.integers(0, len(x), batch)
        params, state = step(params, state, x[i], y[i], a[i])
    layers = [(np.asarray(w, np.float32), np.asarray(b, np.float32)) for w, b in params]
    return MlpWoodModel(list(names), mean, scale, layers)


def stage_probability(model: WoodModel | MlpWoodModel, features: np.ndarray) -> np.ndarray:
    return mlp_probability(model, features) if isinstance(model, MlpWoodModel) else wood_probability(model, features)


def fit_mlp_cascade(clouds: list[tuple], names: list[str], n_stages: int = 2, path: bool = False,
                    **mlp) -> list[MlpWoodModel]:
    """:func:`fit_cascade` with :func:`fit_mlp` stages; with ``path`` the stages after the first see the path
    context too (``clouds`` then carry each cloud's path forest fifth)."""
    y = np.concatenate([c[1] for c in clouds])
    a = np.concatenate([c[3] if len(c) > 3 else np.ones(len(c[1])) for c in clouds])
    stages = [fit_mlp(np.vstack([c[0] for c in clouds]), y, names, a, **mlp)]
    later = names + context_names() + (path_context_names() if path else [])
    for _ in range(1, n_stages):
        X = []
        for c in clouds:
            forest = c[4] if len(c) > 4 else None
            p = cascade_probability(stages, c[0], c[2], forest=forest)
            X.append(np.hstack([c[0], *stage_context(p, c[2], None, forest, path)]))
        stages.append(fit_mlp(np.vstack(X), y, later, a, **mlp))
    return stages
