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
3. The seeded noise contract of docs/noise.md: splitmix64, PCG-XSH-RR 64/32 and the f32
   Box-Muller, every float operation a separate np.float32 operation (IEEE single, rounded to
   nearest, never fused), so the core must match these bit for bit.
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


# 3. The noise contract (docs/noise.md). Integers are Python ints reduced mod 2^64; every float
# operation is one np.float32 operation, in the order the page writes it.
M64 = (1 << 64) - 1
F = np.float32


def splitmix64(z):
    z = (z + 0x9E3779B97F4A7C15) & M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return z ^ (z >> 31)


def pcg_words(seed, it, k, n):
    state0 = splitmix64(splitmix64(seed ^ splitmix64(it)) ^ k)
    mul, inc = 6364136223846793005, ((k << 1) | 1) & M64
    s = (((state0 + inc) & M64) * mul + inc) & M64
    out = []
    for _ in range(n):
        old = s
        s = (old * mul + inc) & M64
        xsh = (((old >> 18) ^ old) >> 27) & 0xFFFFFFFF
        rot = old >> 59
        out.append(((xsh >> rot) | (xsh << ((32 - rot) & 31))) & 0xFFFFFFFF)
    return out


LN_P = [7.0376836e-2, -1.1514610e-1, 1.1676999e-1, -1.2420141e-1, 1.4249323e-1,
        -1.6668058e-1, 2.0000714e-1, -2.4999994e-1, 3.3333330e-1]


def ln32(x):
    bits = int(np.array(x, dtype=np.float32).view(np.uint32))
    e = ((bits >> 23) & 0xFF) - 126
    m = np.array((bits & 0x7FFFFF) | 0x3F000000, dtype=np.uint32).view(np.float32)[()]
    if m < F(0.70710677):
        e -= 1
        m = m + m
    f = m - F(1)
    z = f * f
    y = F(LN_P[0])
    for c in LN_P[1:]:
        y = y * f + F(c)
    y = y * f * z
    y = y + F(-2.1219444e-4) * F(e)
    y = y + F(-0.5) * z
    return (f + y) + F(0.69335938) * F(e)


def box_muller32(a, b):
    u1 = F((a >> 8) + 1) * F(2.0**-24)
    j = b >> 8
    q = j >> 22
    g = (F(j & 0x3FFFFF) - F(2**21)) + F(0.5)
    r = g * (F(np.pi) * F(2.0**-23))
    radius = np.sqrt(F(-2) * ln32(u1))
    z = r * r
    s = r + r * z * (F(-1.6666655e-1) + z * (F(8.332161e-3) + z * F(-1.9515296e-4)))
    c = F(1) - F(0.5) * z + z * z * (F(4.1666646e-2) + z * (F(-1.3887316e-3) + z * F(2.4433157e-5)))
    sin, cos = [(s, c), (c, -s), (-s, -c), (-c, s)][q]
    assert radius.dtype == np.float32 and sin.dtype == np.float32
    return radius * cos, radius * sin


def normals32(seed, it, k, n):
    words = pcg_words(seed, it, k, n + (n & 1))
    out = []
    for a, b in zip(words[0::2], words[1::2]):
        out.extend(box_muller32(a, b))
    return out[:n]


for seed, it, k in [(7, 3, 5), (0, 0, 0), (2**64 - 1, 2**40, 2**32 - 1), (42, 1, 1000)]:
    tag = f"noise.s{seed}.i{it}.k{k}"
    put(tag + ".words", pcg_words(seed, it, k, 8))
    put(tag + ".normals", normals32(seed, it, k, 64))
# Edge words: the smallest and largest u1, and the quadrant and octant boundaries of j.
EDGE = [(0, 0), (0xFFFFFFFF, 0xFFFFFFFF), (0x80000000, 0x00400000), (0x12345678, 0x003FFFFF << 8),
        (0xFFFFFF00, 0x00C00000 << 8), (0x00000100, 0x00200000 << 8), (0x7FFFFFFF, 0x80000000)]
put("noise.edge.words", [w for pair in EDGE for w in pair])
put("noise.edge.normals", [z for a, b in EDGE for z in box_muller32(a, b)])

with open(OUT, "w") as fh:
    fh.write("# Written by make_vectors.py (numpy " + np.__version__ + "); do not edit.\n")
    fh.write("\n".join(lines) + "\n")
print(f"wrote {len(lines)} vectors to {OUT}")
