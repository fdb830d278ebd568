"""jax_mppi (PyPI `jax-mppi`) on the diff-drive protocol of `mppi-sim/src/models/diff_drive.rs` (map: `mppi-sim/src/env/costmap.rs`).

Times whole jitted `jax_mppi.mppi.command` calls (noise sampling, vmapped scan rollouts of
N = 100 steps, cost, weights, update, shift) on the CPU backend, float32, XLA's default CPU
threading, in a closed loop from the protocol's start state; the compilation happens in the
untimed warm-up steps. See bench/peers/README.md for how this differs from our protocol.

    python bench/peers/jax_mppi_diffdrive.py [--ks 128 2048 16384] [--csv out.csv]
"""

import os
import sys
from importlib.metadata import version

import jax

jax.config.update("jax_platforms", "cpu")

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax_mppi import mppi  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import protocol as P  # noqa: E402

MAP = jnp.asarray(P.MAP.reshape(-1), dtype=jnp.float32)
GOAL = jnp.asarray(P.GOAL)
TOP = float(P.CELLS - 1)


def dynamics(x, u, t):
    """Euler step of the unicycle for one sample (jax_mppi vmaps over samples)."""
    del t
    vdt = u[0] * P.DT
    return jnp.stack((x[0] + vdt * jnp.cos(x[2]), x[1] + vdt * jnp.sin(x[2]), x[2] + u[1] * P.DT))


def map_lookup(px, py):
    """Costmap::lookup: bilinear between cell centres, clamped to the border."""
    gx = jnp.clip((px - float(P.ORIGIN)) * float(P.INV_RES), 0.0, TOP)
    gy = jnp.clip((py - float(P.ORIGIN)) * float(P.INV_RES), 0.0, TOP)
    ix, iy = gx.astype(jnp.int32), gy.astype(jnp.int32)  # gx, gy >= 0: truncation is floor
    fx, fy = gx - ix, gy - iy
    jx, jy = jnp.minimum(ix + 1, P.CELLS - 1), jnp.minimum(iy + 1, P.CELLS - 1)
    r0, r1 = iy * P.CELLS, jy * P.CELLS
    m00, m10, m01, m11 = MAP[r0 + ix], MAP[r0 + jx], MAP[r1 + ix], MAP[r1 + jx]
    a = m00 + fx * (m10 - m00)
    b = m01 + fx * (m11 - m01)
    return a + fy * (b - a)


def q(x):
    """The protocol's running cost per unit time."""
    e = x - GOAL
    return (P.W_POS * (e[0] * e[0] + e[1] * e[1]) + P.W_ANG * e[2] * e[2]
            + P.W_OBS * map_lookup(x[0], x[1]))


def make_command(k):
    config, state0 = mppi.create(
        nx=3,
        nu=2,
        noise_sigma=jnp.eye(2, dtype=jnp.float32) * P.SAMPLE_VAR,  # per-step du ~ N(0, 2 I)
        num_samples=k,
        horizon=P.HORIZON,
        lambda_=P.LAMBDA,
        u_min=jnp.asarray(P.U_MIN),
        u_max=jnp.asarray(P.U_MAX),
        u_init=jnp.zeros(2, dtype=jnp.float32),
        step_dependent_dynamics=True,  # passes the step index t to dynamics and running cost
        key=jax.random.PRNGKey(1),
    )

    @jax.jit
    def step(s, x0):
        plan = s.U  # the nominal plan of this call (before the update)

        def running_cost(x_t, v, t):
            # jax_mppi evaluates the running cost on the state *before* the step, so step
            # t contributes q(x_t) (t >= 1; q(x_0) is masked out) and the terminal cost adds
            # q(x_N): the same sum as dt * q(x_{t+1}) over t = 0..N-1. Plus the likelihood-
            # ratio cross term dt u^T R du = lambda u^T Sigma^-1 (v - u) on the clamped du.
            state_term = jnp.where(t > 0, P.DT * q(x_t), 0.0)
            u = plan[t]
            return state_term + P.CROSS_WEIGHT * jnp.dot(u, v - u)

        def terminal_cost(x_n, v_last):
            del v_last
            return P.DT * q(x_n)

        return mppi.command(config, s, x0, dynamics, running_cost, terminal_cost, shift=True)

    holder = {"s": state0}

    def command(x):
        u, holder["s"] = step(holder["s"], jnp.asarray(x))
        return np.asarray(jax.block_until_ready(u))

    return command


if __name__ == "__main__":
    ver = f"{version('jax-mppi')} (jax {jax.__version__})"
    sys.exit(P.run_peer("jax_mppi", ver, make_command))
