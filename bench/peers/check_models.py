"""Checks the Python side of the protocol (not timed, not in CI; needs the peers' venv).

1. Prints the costmap checksum and lookups in the format of `peers_reference map`, so the two can be
   diffed: `diff <(python bench/peers/check_models.py --map) <(target/release/examples/peers_reference map)`.
2. Without `--map`: also checks that the torch and JAX batched map lookups and dynamics equal the
   scalar numpy reference of protocol.py on 2000 random points (prints the max errors).
"""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import protocol as P  # noqa: E402

POINTS = [(0.0, 0.0), (0.93, -0.41), (1.2, 0.3), (-0.9, 2.6), (2.1, -2.2), (2.9, 2.31), (-6.0, 7.0)]


def fmt(v):
    # Rust's `{}` for the f32 literals above.
    return repr(v).rstrip("0").rstrip(".") if v != int(v) else str(int(v))


def map_report():
    flat = P.MAP.reshape(-1).astype(np.float64)
    print(f"sum {flat.sum():.10f}")
    print(f"weighted {(flat * np.arange(1, flat.size + 1)).sum():.6f}")
    for x, y in POINTS:
        print(f"lookup {fmt(x)} {fmt(y)} {P.lookup(np.float32(x), np.float32(y)):.9f}")


def batched():
    import jax
    import jax.numpy as jnp
    import torch

    import jax_mppi_diffdrive as J
    import pytorch_mppi_diffdrive as T

    rng = np.random.default_rng(0)
    pts = rng.uniform(-7, 7, size=(2000, 2)).astype(np.float32)
    ref = np.array([P.lookup(x, y) for x, y in pts])
    t = T.map_lookup(torch.from_numpy(pts[:, 0]), torch.from_numpy(pts[:, 1])).numpy()
    j = np.asarray(jax.vmap(J.map_lookup)(jnp.asarray(pts[:, 0]), jnp.asarray(pts[:, 1])))
    print(f"lookup max error: torch {np.abs(t - ref).max():.3g}, jax {np.abs(j - ref).max():.3g}"
          f" ({(ref > 0).sum()} of {len(ref)} points on an obstacle's slope or inside)")
    xs = np.concatenate([pts, rng.uniform(-3, 3, size=(2000, 1)).astype(np.float32)], axis=1)
    us = rng.uniform(-0.5, 0.5, size=(2000, 2)).astype(np.float32)
    ref = np.stack([P.step_true(x, u) for x, u in zip(xs, us)])
    t = T.dynamics(torch.from_numpy(xs), torch.from_numpy(us)).numpy()
    j = np.asarray(jax.vmap(lambda x, u: J.dynamics(x, u, 0))(jnp.asarray(xs), jnp.asarray(us)))
    print(f"dynamics max error: torch {np.abs(t - ref).max():.3g}, jax {np.abs(j - ref).max():.3g}")


if __name__ == "__main__":
    map_report()
    if "--map" not in sys.argv:
        batched()
