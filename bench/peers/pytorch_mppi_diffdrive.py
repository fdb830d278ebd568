"""pytorch_mppi (PyPI `pytorch-mppi`) on the diff-drive protocol of `mppi-sim/src/models/diff_drive.rs` (map: `mppi-sim/src/env/costmap.rs`).

Times whole `MPPI.command(state)` calls (noise sampling, K rollouts of N = 100 steps, cost,
weights, update, shift) on the CPU, float32, 2 intra-op threads (`--threads`), in a closed loop from the
protocol's start state. See bench/peers/README.md for how this differs from our protocol.

    python bench/peers/pytorch_mppi_diffdrive.py [--ks 128 2048 16384] [--csv out.csv]
"""

import os
import sys
from importlib.metadata import version

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import protocol as P  # noqa: E402
from pytorch_mppi import MPPI  # noqa: E402

DTYPE = torch.float32

MAP = torch.from_numpy(P.MAP).reshape(-1)  # m[iy * cells + ix]
GOAL = torch.from_numpy(P.GOAL)
TOP = float(P.CELLS - 1)


def dynamics(x, u):
    """Batched Euler step of the unicycle: x (K, 3), u (K, 2) -> (K, 3)."""
    th = x[:, 2]
    vdt = u[:, 0] * P.DT
    return torch.stack(
        (x[:, 0] + vdt * torch.cos(th), x[:, 1] + vdt * torch.sin(th), th + u[:, 1] * P.DT), dim=1
    )


def map_lookup(px, py):
    """Costmap::lookup on a batch: bilinear between cell centres, clamped to the border."""
    gx = ((px - float(P.ORIGIN)) * float(P.INV_RES)).clamp(0.0, TOP)
    gy = ((py - float(P.ORIGIN)) * float(P.INV_RES)).clamp(0.0, TOP)
    ix, iy = gx.long(), gy.long()  # gx, gy >= 0: truncation is floor
    fx, fy = gx - ix, gy - iy
    jx, jy = (ix + 1).clamp(max=P.CELLS - 1), (iy + 1).clamp(max=P.CELLS - 1)
    r0, r1 = iy * P.CELLS, jy * P.CELLS
    m00, m10 = MAP[r0 + ix], MAP[r0 + jx]
    m01, m11 = MAP[r1 + ix], MAP[r1 + jx]
    a = m00 + fx * (m10 - m00)
    b = m01 + fx * (m11 - m01)
    return a + fy * (b - a)


def running_cost(x_next, u):
    """dt * q(x_{i+1}): pytorch_mppi calls the running cost on the state after the step."""
    e = x_next - GOAL
    q = P.W_POS * (e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1]) + P.W_ANG * e[:, 2] * e[:, 2]
    q = q + P.W_OBS * map_lookup(x_next[:, 0], x_next[:, 1])
    return P.DT * q


def make_command(k):
    ctrl = MPPI(
        dynamics,
        running_cost,
        nx=3,
        noise_sigma=torch.eye(2, dtype=DTYPE) * P.SAMPLE_VAR,  # per-step du ~ N(0, 2 I)
        num_samples=k,
        horizon=P.HORIZON,
        lambda_=P.LAMBDA,
        u_min=torch.from_numpy(P.U_MIN),
        u_max=torch.from_numpy(P.U_MAX),
        u_init=torch.zeros(2, dtype=DTYPE),
        U_init=torch.zeros(P.HORIZON, 2, dtype=DTYPE),  # our plan starts at u_init = 0
    )
    torch.manual_seed(1)

    def command(x):
        with torch.no_grad():
            return ctrl.command(torch.from_numpy(x)).numpy()

    return command


if __name__ == "__main__":
    ver = f"{version('pytorch-mppi')} (torch {torch.__version__})"
    sys.exit(P.run_peer("pytorch_mppi", ver, make_command, set_threads=torch.set_num_threads))
