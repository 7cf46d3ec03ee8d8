"""Real spherical harmonics of unit directions, degrees 0..3 (``deg`` = 4 bands → 16 values).

The orthonormal real basis used by instant-ngp / tiny-cuda-nn for view directions:
``∫_{S²} Y_i Y_j dω = δ_ij``.
"""

from __future__ import annotations

import jax.numpy as jnp

_C0 = 0.28209479177387814
_C1 = 0.4886025119029199
_C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)
_C3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
       -0.4570457994644658, 1.445305721320277, -0.5900435899266435)


def sh_encode(d: jnp.ndarray, deg: int = 4) -> jnp.ndarray:
    """``(..., deg²)`` real SH basis of unit vectors ``d (..., 3)``; ``deg`` in 1..4."""
    if not 1 <= deg <= 4:
        raise ValueError(f"SH degree must be 1..4 bands, got {deg}")
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    out = [jnp.full_like(x, _C0)]
    if deg > 1:
        out += [-_C1 * y, _C1 * z, -_C1 * x]
    if deg > 2:
        xx, yy, zz, xy, yz, xz = x * x, y * y, z * z, x * y, y * z, x * z
        out += [_C2[0] * xy, _C2[1] * yz, _C2[2] * (2.0 * zz - xx - yy), _C2[3] * xz, _C2[4] * (xx - yy)]
    if deg > 3:
        out += [_C3[0] * y * (3 * xx - yy), _C3[1] * xy * z, _C3[2] * y * (4 * zz - xx - yy),
                _C3[3] * z * (2 * zz - 3 * xx - 3 * yy), _C3[4] * x * (4 * zz - xx - yy),
                _C3[5] * z * (xx - yy), _C3[6] * x * (xx - 3 * yy)]
    return jnp.stack(out, axis=-1)
