#!/usr/bin/env python3
"""Reference vectors for mppi-core, computed with numpy from the paper's formulas.

Writes `vectors.txt` beside this file: one line per quantity, `name v0 v1 ...`, every float in
`repr` (shortest round-trip) form. `mppi-core/tests/math/vectors.rs` reads the file and compares;
CI needs no Python. Regenerate with `python3 mppi-core/tests/reference/make_vectors.py`.

1. Theorem 1 (Eq. 29-31) with general, non-symmetric A and full Sigma, for dimensions 1 to 4:
   Q, log|det A| and log p/q, checked here against the direct difference of the two Gaussian
   log-densities log N(z; 0, Sigma/dt) - log N(z; mu, A Sigma A^T/dt).
2. One full MPPI iteration (Sec. III.C, Eq. 34) on a fixed K x N x NU tensor of standard
   normals, for both weightings: perturbations du = clamp(u + sqrt(nu/dt) L eps) - u, rollouts
   of the unicycle below, costs with the likelihood-ratio terms and dt, cost-to-go, weights,
   and the updated plans.
"""
import os

import numpy as np

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "vectors.txt")
lines = []


def put(name, values):
    flat = np.asarray(values, dtype=np.float64).ravel()
    lines.append(name + " " + " ".join(repr(float(v)) for v in flat))


def log_normal(z, m, cov):
    d = z - m
    _, logdet = np.linalg.slogdet(cov)
    return -0.5 * d @ np.linalg.solve(cov, d) - 0.5 * logdet - 0.5 * len(z) * np.log(2 * np.pi)


rng = np.random.default_rng(20170123)

# --- 1. Theorem 1 ----------------------------------------------------------------------------
for n in range(1, 5):
    for case in range(3):
        m = rng.uniform(-1, 1, (n, n))
        sigma = m @ m.T + 0.3 * np.eye(n)
        a = rng.uniform(-0.6, 0.6, (n, n)) + np.diag(rng.uniform(1.0, 3.0, n))
        z = rng.uniform(-2, 2, n)
        mu = rng.uniform(-2, 2, n)
        dt = rng.uniform(0.01, 0.1)
        lam = a @ sigma @ a.T
        gamma_inv = np.linalg.inv(sigma) - np.linalg.inv(lam)
        e = z - mu
        sinv_mu = np.linalg.solve(sigma, mu)
        q = e @ gamma_inv @ e + 2 * sinv_mu @ e + mu @ sinv_mu
        log_det_a = np.log(abs(np.linalg.det(a)))
        log_ratio = log_det_a - 0.5 * dt * q
        direct = log_normal(z, np.zeros(n), sigma / dt) - log_normal(z, mu, lam / dt)
        assert abs(direct - log_ratio) < 1e-9 * (1 + abs(direct)), (direct, log_ratio)
        tag = f"theorem1.n{n}.c{case}"
        put(tag + ".sigma", sigma)  # row-major
        put(tag + ".a", a)
        put(tag + ".z", z)
        put(tag + ".mu", mu)
        put(tag + ".dt", [dt])
        put(tag + ".q", [q])
        put(tag + ".log_det_a", [log_det_a])
        put(tag + ".log_ratio", [log_ratio])

# --- 2. One MPPI iteration -------------------------------------------------------------------
K, N, NU, NX = 16, 8, 2, 3
LAMBDA, NU_EXPLORE, DT = 0.05, 1.5, 0.05
SIGMA = np.array([[0.4, 0.12], [0.12, 0.25]])
U_MIN = np.array([-np.inf, -2.0])
U_MAX = np.array([np.inf, 2.0])
FLOOR = 0.16  # py < -FLOOR is a crash: the state freezes, the running cost keeps being charged
X0 = np.array([0.2, -0.1, 0.3])
PLAN = np.array([[0.3 + 0.05 * i, 0.4 - 0.1 * i] for i in range(N)])
EPS = rng.standard_normal((K, N, NU))


def f(x, t):
    return np.array([-0.1 * x[0], 0.05 * t, -0.2 * x[2]])


def g(x, t):
    s, c = np.sin(x[2]), np.cos(x[2])
    return np.array([[c, 0.1], [s, 0.0], [0.0, 1.0]])


def q(x, step):
    return (x[0] - 1) ** 2 + 2 * (x[1] - 0.5) ** 2 + 0.1 * x[2] ** 2 + 0.01 * step


def phi(x):
    return 5 * ((x[0] - 1) ** 2 + (x[1] - 0.5) ** 2)


def crashed(x):
    return x[1] < -FLOOR


L = np.linalg.cholesky(SIGMA)
R = LAMBDA * np.linalg.inv(SIGMA)
COEFF = 0.5 * (1 - 1 / NU_EXPLORE)
scale = np.sqrt(NU_EXPLORE / DT)
du = np.clip(PLAN[None] + scale * np.einsum("ij,knj->kni", L, EPS), U_MIN, U_MAX) - PLAN[None]

cost_to_go = np.zeros((K, N))
for k in range(K):
    x, frozen, t = X0.copy(), crashed(X0), 0.0
    c = np.zeros(N)
    for i in range(N):
        u, d = PLAN[i], du[k, i]
        if not frozen:
            x = x + (f(x, t) + g(x, t) @ (u + d)) * DT
            frozen = crashed(x)
        c[i] = DT * (q(x, i) + COEFF * d @ R @ d + u @ R @ d + 0.5 * u @ R @ u)
        t += DT
    cost_to_go[k] = phi(x) + np.cumsum(c[::-1])[::-1]


def softmin(s):
    w = np.exp(-(s - s.min()) / LAMBDA)
    return w / w.sum()


w_total = softmin(cost_to_go[:, 0])
plan_total = np.clip(PLAN + np.einsum("k,kni->ni", w_total, du), U_MIN, U_MAX)
w_ctg = np.stack([softmin(cost_to_go[:, i]) for i in range(N)], axis=1)  # K x N
plan_ctg = np.clip(PLAN + np.einsum("kn,kni->ni", w_ctg, du), U_MIN, U_MAX)

put("iteration.params", [LAMBDA, NU_EXPLORE, DT, FLOOR])
put("iteration.sigma", SIGMA)
put("iteration.u_bound1", [U_MAX[1]])
put("iteration.x0", X0)
put("iteration.plan", PLAN)
put("iteration.eps", EPS)
put("iteration.du", du)
put("iteration.cost_to_go", cost_to_go)
put("iteration.weights_total", w_total)
put("iteration.ess_total", [1 / (w_total**2).sum()])
put("iteration.plan_total", plan_total)
put("iteration.plan_cost_to_go", plan_ctg)

with open(OUT, "w") as fh:
    fh.write("# Written by make_vectors.py (numpy " + np.__version__ + "); do not edit.\n")
    fh.write("\n".join(lines) + "\n")
print(f"wrote {len(lines)} vectors to {OUT}")
