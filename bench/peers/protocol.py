"""The diff-drive protocol of `mppi-sim/src/models/diff_drive.rs` (map: `mppi-sim/src/env/costmap.rs`), shared by the peer scripts.

Everything here is plain numpy (float32) so that each peer script only has to express the
same model in its own tensor/array API. The costmap is built with the same float32 operations
as `Costmap::benchmark()`, so the map values are the Rust ones.
"""

import csv
import math
import os
import platform
import statistics
import sys
import time

import numpy as np

# Protocol constants (DiffDrive::benchmark, DiffDrive::benchmark_params).
DT = 0.02
HORIZON = 100
LAMBDA = 1.0
NU_EXPLORATION = 1.0  # `nu` of the paper (Sec. III.C): natural noise, no exploration term
SIGMA_U = 0.2  # natural control std: Sigma_u = 0.2^2 I
U_MIN = np.array([-0.35, -0.5], dtype=np.float32)
U_MAX = np.array([0.5, 0.5], dtype=np.float32)
GOAL = np.array([4.0, 4.0, 0.0], dtype=np.float32)
START = np.array([-3.0, -3.0, 0.7], dtype=np.float32)
W_POS, W_ANG, W_OBS = 5.0, 5.0, 20.0
KS = (128, 2048, 16384)

# The per-step sampling covariance. The Rust core samples du ~ N(0, nu Sigma_u / dt)
# (continuous-time convention, `Config::sample_scale = sqrt(nu / dt)`), i.e. a per-step
# standard deviation of 0.2 / sqrt(0.02) = 1.414 on each control. Libraries that sample
# du ~ N(0, Sigma) per step get Sigma = nu Sigma_u^2 / dt = 2 I.
SAMPLE_VAR = NU_EXPLORATION * SIGMA_U**2 / DT

# The control weight R = lambda Sigma_u^-1 = 25 I. Per step the Rust rollout adds
# dt (u^T R du + 1/2 u^T R u) (exploration term zero for nu = 1); dt R = lambda / SAMPLE_VAR.
CROSS_WEIGHT = LAMBDA / SAMPLE_VAR  # 0.5

# Costmap (Costmap::benchmark): 110 x 110 cells of 0.1 m, centre of cell (0, 0) at -5.45.
CELLS = 110
RES = np.float32(0.1)
# The lookup multiplies by the inverse, as the Rust `Costmap::at` and its WGSL do.
INV_RES = np.float32(1.0) / RES
ORIGIN = np.float32(-5.5) + np.float32(0.05)
OBSTACLES = ((0.0, 0.0, 1.0), (-1.5, 1.8, 0.6), (1.8, -1.2, 0.7), (2.5, 2.0, 0.5))


def costmap() -> np.ndarray:
    """The map as `m[iy, ix]` (row-major like the Rust `values[iy * cells + ix]`), float32."""
    idx = np.arange(CELLS, dtype=np.float32)
    x = (ORIGIN + idx * RES).astype(np.float32)
    gx, gy = np.meshgrid(x, x)  # gx[iy, ix] = x(ix), gy[iy, ix] = y(iy)
    m = np.zeros((CELLS, CELLS), dtype=np.float32)
    for ox, oy, r in OBSTACLES:
        dx = gx - np.float32(ox)
        dy = gy - np.float32(oy)
        d = np.sqrt(dx * dx + dy * dy) - np.float32(r)
        v = np.clip(np.float32(1.0) - d / np.float32(0.5), 0.0, 1.0).astype(np.float32)
        m = np.maximum(m, v)
    return m


MAP = costmap()


def lookup(x: float, y: float) -> float:
    """`Costmap::at`: bilinear between cell centres, clamped to the border (scalar)."""
    top = CELLS - 1
    gx = min(max((np.float32(x) - ORIGIN) * INV_RES, 0.0), top)
    gy = min(max((np.float32(y) - ORIGIN) * INV_RES, 0.0), top)
    ix, iy = int(gx), int(gy)
    fx, fy = gx - ix, gy - iy
    jx, jy = min(ix + 1, top), min(iy + 1, top)
    a = MAP[iy, ix] + fx * (MAP[iy, jx] - MAP[iy, ix])
    b = MAP[jy, ix] + fx * (MAP[jy, jx] - MAP[jy, ix])
    return float(a + fy * (b - a))


def step_true(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The true system: one explicit Euler step of the unicycle (float32)."""
    x = x.astype(np.float32)
    v, w = np.float32(u[0]), np.float32(u[1])
    return np.array(
        [x[0] + DT * v * math.cos(x[2]), x[1] + DT * v * math.sin(x[2]), x[2] + DT * w],
        dtype=np.float32,
    )


def goal_distance(x: np.ndarray) -> float:
    return float(math.hypot(x[0] - GOAL[0], x[1] - GOAL[1]))


def quantile(sorted_ms, q):
    """Linear interpolation between order statistics (same as the Rust bench's `quantile`)."""
    if not sorted_ms:
        return float("nan")
    pos = q * (len(sorted_ms) - 1)
    lo, hi = math.floor(pos), math.ceil(pos)
    return sorted_ms[lo] + (sorted_ms[hi] - sorted_ms[lo]) * (pos - lo)


def machine() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def load1() -> float:
    return os.getloadavg()[0]


def closed_loop(command, steps, warmup, max_loop_s=None, min_timed=15):
    """Runs `command(x) -> u` in closed loop from the start state for up to `steps` steps.

    The first `warmup` steps are untimed (compilation, allocator warm-up), every later step
    is timed. For slow cases the loop ends early once it has run `max_loop_s` seconds and
    has `min_timed` timed steps (or 5 timed steps after 3 `max_loop_s`). Returns (times in
    ms, steps run, final state, max map value along the path, first step at which the
    robot was within 0.2 m of the goal or None, goal distance after 200 steps or nan).
    """
    x = START.copy()
    times = []
    worst_map = lookup(x[0], x[1])
    reached = None
    d200 = float("nan")
    begin = time.perf_counter()
    done = 0
    for i in range(steps):
        t0 = time.perf_counter()
        u = command(x)
        took = time.perf_counter() - t0
        if i >= warmup:
            times.append(took * 1e3)
        u = np.asarray(u, dtype=np.float32)
        if not np.all(np.isfinite(u)):
            raise RuntimeError(f"non-finite control {u} at step {i}")
        x = step_true(x, u)
        done = i + 1
        worst_map = max(worst_map, lookup(x[0], x[1]))
        if reached is None and goal_distance(x) < 0.2:
            reached = done
        if done == 200:
            d200 = goal_distance(x)
        if max_loop_s is not None:
            wall = time.perf_counter() - begin
            if (wall > max_loop_s and len(times) >= min_timed) or (
                wall > 3 * max_loop_s and len(times) >= 5
            ):
                break
    return times, done, x, worst_map, reached, d200


def summary(times):
    s = sorted(times)
    return statistics.median(s), quantile(s, 0.9)


CSV_COLUMNS = [
    "peer", "version", "K", "N", "median_ms", "p90_ms", "rollout_steps_per_s",
    "final_goal_distance", "machine", "timed_steps", "closed_loop_steps", "threads", "load_1m",
]


def run_peer(peer, version, make_command, set_threads=None, argv=None):
    """Shared driver: timing per K (closed loop of `--steps` steps), then an optional long
    closed-loop run (`--reach-steps`, `--reach-k`) that must reach the goal."""
    import argparse

    ap = argparse.ArgumentParser(description=f"{peer} on the diff-drive protocol")
    ap.add_argument("--ks", type=int, nargs="+", default=list(KS))
    ap.add_argument("--steps", type=int, default=200, help="closed-loop steps per K")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--max-loop-s", type=float, default=40.0,
                    help="end a slow K's closed loop early after this long (>= 15 timed steps)")
    ap.add_argument("--csv", default=None, help="append rows to this CSV")
    ap.add_argument("--reach-steps", type=int, default=0)
    ap.add_argument("--reach-k", type=int, default=2048)
    ap.add_argument("--reach-csv", default=None)
    ap.add_argument("--threads", type=int, default=2,
                    help="intra-op threads (peers whose runtime takes a thread count)")
    args = ap.parse_args(argv)
    threads = "xla-default"
    if set_threads is not None:
        set_threads(args.threads)
        threads = str(args.threads)
    cpu = machine()
    rows = []
    for k in args.ks:
        command = make_command(k)
        load = load1()
        times, done, x, worst, _, _ = closed_loop(command, args.steps, args.warmup, args.max_loop_s)
        med, p90 = summary(times)
        row = {
            "peer": peer, "version": version, "K": k, "N": HORIZON,
            "median_ms": f"{med:.4g}", "p90_ms": f"{p90:.4g}",
            "rollout_steps_per_s": f"{k * HORIZON / (med * 1e-3):.4g}",
            "final_goal_distance": f"{goal_distance(x):.4f}", "machine": cpu,
            "timed_steps": len(times), "closed_loop_steps": done, "threads": threads,
            "load_1m": f"{load:.2f}",
        }
        rows.append(row)
        print(f"{peer} K={k}: median {med:.3f} ms, p90 {p90:.3f} ms, "
              f"{k * HORIZON / (med * 1e-3) / 1e6:.2f} M rollout-steps/s, "
              f"{len(times)} timed; after {done} steps x = {x.tolist()}, "
              f"goal distance {goal_distance(x):.3f} m (start {goal_distance(START):.3f}), "
              f"max map value {worst:.3f}, load {load:.2f}", flush=True)
    if args.csv:
        new = not os.path.exists(args.csv)
        with open(args.csv, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
            if new:
                w.writeheader()
            w.writerows(rows)
    if args.reach_steps > 0:
        command = make_command(args.reach_k)
        _, _, x, worst, reached, d200 = closed_loop(command, args.reach_steps, 0)
        d = goal_distance(x)
        print(f"{peer} reach K={args.reach_k}: after {args.reach_steps} steps goal distance "
              f"{d:.3f} m, heading {x[2]:.3f}, within 0.2 m at step {reached}, "
              f"max map value on the path {worst:.3f}, distance after 200 steps {d200:.3f}",
              flush=True)
        if args.reach_csv:
            new = not os.path.exists(args.reach_csv)
            with open(args.reach_csv, "a", newline="") as f:
                w = csv.writer(f)
                if new:
                    w.writerow(["peer", "version", "K", "steps", "weighting", "final_goal_distance",
                                "final_heading", "first_step_within_0.2m", "max_map_value",
                                "distance_at_200", "load_1m"])
                w.writerow([peer, version, args.reach_k, args.reach_steps, "total", f"{d:.4f}",
                            f"{x[2]:.4f}", reached if reached is not None else "",
                            f"{worst:.3f}", f"{d200:.4f}", f"{load1():.2f}"])
    return 0


if __name__ == "__main__":
    # Self-check of the map against the values the Rust tests pin.
    assert abs(lookup(0.0, 0.0) - 1.0) < 1e-6, lookup(0.0, 0.0)
    assert lookup(-4.5, 4.5) == 0.0
    print("map ok; sum of values", float(MAP.sum(dtype=np.float64)), file=sys.stderr)
