//! A plain-f64 reference of every formula the controller executes, written from the paper
//! (Sec. III.C, Eq. 34, Eq. 42, Algorithm 1) and the noise contract of `docs/noise.md`. It calls
//! nothing of `mppi-core`: vectors are `Vec<f64>`, matrices row-major `Vec<f64>`.
//!
//! ```text
//! du_i    = clamp(u_i + sqrt(nu/dt) L eps_i) - u_i            Sigma_u = L L^T
//! x_{i+1} = x_i + (f(x_i) + G(x_i)(u_i + du_i)) dt            (frozen once crashed)
//! c_i     = dt [ q(x_{i+1}) + (1-1/nu)/2 du^T R du + u^T R du + 1/2 u^T R u ],   R = lambda Sigma_u^-1
//! S_i     = phi(x_N) + sum_{j >= i} c_j
//! w_{i,k} = exp(-(S_{i,k} - min_k S_{i,k}) / lambda) / sum     (S_{0,k} at every i: total weighting)
//! u_i    <- clamp(u_i + sum_k w_{i,k} du_{i,k});  then execute u_0, shift, append u_init
//! ```

/// The controller's parameters, as the reference reads them.
#[derive(Clone, Debug)]
pub struct Problem {
    pub nu: usize,
    pub lambda: f64,
    pub explore: f64,
    pub dt: f64,
    /// `Sigma_u`, `nu x nu` row-major.
    pub sigma: Vec<f64>,
    pub u_min: Vec<f64>,
    pub u_max: Vec<f64>,
    pub u_init: Vec<f64>,
    /// Every step weighted by the total cost (otherwise by the cost-to-go, Eq. 34).
    pub total: bool,
}

/// A model and its cost in plain f64.
pub trait Model {
    fn nx(&self) -> usize;
    /// The drift `f(x, t)`.
    fn f(&self, x: &[f64], t: f64) -> Vec<f64>;
    /// `G(x, t)`, `nx x nu` row-major.
    fn g(&self, x: &[f64], t: f64) -> Vec<f64>;
    /// The running cost of the state that step `step` produced.
    fn q(&self, x: &[f64], step: usize) -> f64;
    fn phi(&self, x: &[f64]) -> f64;
    /// A crash at the state that step `step` produced (`None`: the initial state).
    fn crashed(&self, x: &[f64], step: Option<usize>) -> bool;
}

/// One rollout: its clamped perturbations, its step costs and its cost-to-go.
#[derive(Clone, Debug)]
pub struct Rollout {
    pub du: Vec<Vec<f64>>,
    pub cost_to_go: Vec<f64>,
}

pub fn mat_vec(a: &[f64], x: &[f64], rows: usize) -> Vec<f64> {
    let cols = x.len();
    (0..rows)
        .map(|r| (0..cols).map(|c| a[r * cols + c] * x[c]).sum())
        .collect()
}

pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Lower Cholesky factor (row-major) of an SPD matrix.
pub fn cholesky(c: &[f64], n: usize) -> Vec<f64> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = c[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            l[i * n + j] = if i == j {
                assert!(s > 0.0, "not SPD");
                s.sqrt()
            } else {
                s / l[j * n + j]
            };
        }
    }
    l
}

/// The inverse by Gauss-Jordan elimination with partial pivoting.
pub fn inverse(a: &[f64], n: usize) -> Vec<f64> {
    let mut m = a.to_vec();
    let mut inv = vec![0.0; n * n];
    for i in 0..n {
        inv[i * n + i] = 1.0;
    }
    for col in 0..n {
        let piv = (col..n)
            .max_by(|&r, &s| m[r * n + col].abs().total_cmp(&m[s * n + col].abs()))
            .unwrap();
        for c in 0..n {
            m.swap(col * n + c, piv * n + c);
            inv.swap(col * n + c, piv * n + c);
        }
        let d = m[col * n + col];
        assert!(d != 0.0, "singular");
        for c in 0..n {
            m[col * n + c] /= d;
            inv[col * n + c] /= d;
        }
        for r in 0..n {
            if r != col {
                let f = m[r * n + col];
                for c in 0..n {
                    m[r * n + c] -= f * m[col * n + c];
                    inv[r * n + c] -= f * inv[col * n + c];
                }
            }
        }
    }
    inv
}

/// `log|det A|` by elimination with partial pivoting.
pub fn log_abs_det(a: &[f64], n: usize) -> f64 {
    let mut m = a.to_vec();
    let mut s = 0.0;
    for col in 0..n {
        let piv = (col..n)
            .max_by(|&r, &q| m[r * n + col].abs().total_cmp(&m[q * n + col].abs()))
            .unwrap();
        for c in 0..n {
            m.swap(col * n + c, piv * n + c);
        }
        let d = m[col * n + col];
        s += d.abs().ln();
        for r in col + 1..n {
            let f = m[r * n + col] / d;
            for c in col..n {
                m[r * n + c] -= f * m[col * n + c];
            }
        }
    }
    s
}

/// `R = lambda Sigma_u^{-1}`.
pub fn control_weight(p: &Problem) -> Vec<f64> {
    inverse(&p.sigma, p.nu)
        .iter()
        .map(|v| v * p.lambda)
        .collect()
}

fn clamp(v: f64, lo: f64, hi: f64) -> f64 {
    v.max(lo).min(hi)
}

/// The clamped perturbations of one rollout from its standard normals.
pub fn perturbations(p: &Problem, plan: &[Vec<f64>], eps: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let l = cholesky(&p.sigma, p.nu);
    let scale = (p.explore / p.dt).sqrt();
    plan.iter()
        .zip(eps)
        .map(|(u, e)| {
            let raw = mat_vec(&l, e, p.nu);
            (0..p.nu)
                .map(|j| clamp(u[j] + scale * raw[j], p.u_min[j], p.u_max[j]) - u[j])
                .collect()
        })
        .collect()
}

/// Simulates one rollout around `plan` with the perturbations `du`.
pub fn rollout(
    p: &Problem,
    model: &dyn Model,
    x0: &[f64],
    t0: f64,
    plan: &[Vec<f64>],
    du: &[Vec<f64>],
) -> Rollout {
    let r = control_weight(p);
    let coeff = 0.5 * (1.0 - 1.0 / p.explore);
    let nx = model.nx();
    let mut x = x0.to_vec();
    let mut frozen = model.crashed(&x, None);
    let mut t = t0;
    let mut step_cost = Vec::with_capacity(plan.len());
    for (i, (u, d)) in plan.iter().zip(du).enumerate() {
        if !frozen {
            let v: Vec<f64> = u.iter().zip(d).map(|(a, b)| a + b).collect();
            let f = model.f(&x, t);
            let gv = mat_vec(&model.g(&x, t), &v, nx);
            x = (0..nx).map(|s| x[s] + (f[s] + gv[s]) * p.dt).collect();
            frozen = model.crashed(&x, Some(i));
        }
        let r_du = mat_vec(&r, d, p.nu);
        let r_u = mat_vec(&r, u, p.nu);
        let control = coeff * dot(d, &r_du) + dot(u, &r_du) + 0.5 * dot(u, &r_u);
        step_cost.push(p.dt * (model.q(&x, i) + control));
        t += p.dt;
    }
    let mut cost_to_go = vec![0.0; plan.len()];
    let mut acc = model.phi(&x);
    for i in (0..plan.len()).rev() {
        acc += step_cost[i];
        cost_to_go[i] = acc;
    }
    Rollout {
        du: du.to_vec(),
        cost_to_go,
    }
}

/// Softmin weights `exp(-(S - min)/lambda) / sum` (non-finite costs weigh 0).
pub fn weights(costs: &[f64], lambda: f64) -> Vec<f64> {
    let min = costs
        .iter()
        .copied()
        .filter(|c| c.is_finite())
        .fold(f64::INFINITY, f64::min);
    let e: Vec<f64> = costs
        .iter()
        .map(|c| {
            if c.is_finite() {
                (-(c - min) / lambda).exp()
            } else {
                0.0
            }
        })
        .collect();
    let s: f64 = e.iter().sum();
    e.iter().map(|v| v / s).collect()
}

/// `1 / sum w^2`.
pub fn effective_samples(w: &[f64]) -> f64 {
    1.0 / w.iter().map(|v| v * v).sum::<f64>()
}

/// The updated plan of Eq. (34) (both weightings), clamped into the bounds.
pub fn update(p: &Problem, plan: &[Vec<f64>], rollouts: &[Rollout]) -> Vec<Vec<f64>> {
    let totals: Vec<f64> = rollouts.iter().map(|r| r.cost_to_go[0]).collect();
    plan.iter()
        .enumerate()
        .map(|(i, u)| {
            let w = if p.total {
                weights(&totals, p.lambda)
            } else {
                let at_i: Vec<f64> = rollouts
                    .iter()
                    .map(|r| {
                        if r.cost_to_go[0].is_finite() {
                            r.cost_to_go[i]
                        } else {
                            f64::NAN
                        }
                    })
                    .collect();
                weights(&at_i, p.lambda)
            };
            (0..p.nu)
                .map(|j| {
                    let mean: f64 = rollouts
                        .iter()
                        .zip(&w)
                        .filter(|(_, w)| **w > 0.0)
                        .map(|(r, w)| w * r.du[i][j])
                        .sum();
                    clamp(u[j] + mean, p.u_min[j], p.u_max[j])
                })
                .collect()
        })
        .collect()
}

/// Algorithm 1 lines 16-19: returns `u_0` and the shifted plan with `u_init` appended.
pub fn shift(plan: &[Vec<f64>], u_init: &[f64]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let mut next: Vec<Vec<f64>> = plan[1..].to_vec();
    next.push(u_init.to_vec());
    (plan[0].clone(), next)
}

/// One explicit Euler step of the plant under `u`.
pub fn euler(model: &dyn Model, x: &[f64], u: &[f64], t: f64, dt: f64) -> Vec<f64> {
    let f = model.f(x, t);
    let gu = mat_vec(&model.g(x, t), u, model.nx());
    (0..x.len()).map(|s| x[s] + (f[s] + gu[s]) * dt).collect()
}

/// The seeded noise contract of `docs/noise.md`, written out from its text.
pub mod seeded {
    const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;
    const PCG_MUL: u64 = 6_364_136_223_846_793_005;

    fn mix(mut z: u64) -> u64 {
        z = z.wrapping_add(GOLDEN);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// `ln m` of docs/noise.md, step by step in `f32` (`m` positive normal).
    fn ln(x: f32) -> f32 {
        const P: [f32; 9] = [
            7.037_683_6e-2,
            -1.151_461e-1,
            1.167_699_9e-1,
            -1.242_014_1e-1,
            1.424_932_3e-1,
            -1.666_805_8e-1,
            2.000_071_4e-1,
            -2.499_999_4e-1,
            3.333_333e-1,
        ];
        let bits = x.to_bits();
        let mut e = ((bits >> 23) & 255) as i32 - 126;
        let mut m = f32::from_bits((bits & 0x7f_ffff) | 0x3f00_0000);
        if m < 0.707_106_77 {
            e -= 1;
            m = m + m;
        }
        let f = m - 1.0;
        let z = f * f;
        let mut y = P[0];
        for c in &P[1..] {
            y = y * f + c;
        }
        let e = e as f32;
        let y = y * f * z + e * -2.121_944_4e-4 + z * -0.5;
        (f + y) + e * 0.693_359_4
    }

    /// Box-Muller of docs/noise.md on one pair of words, in `f32`.
    pub fn pair(a: u32, b: u32) -> (f32, f32) {
        let u1 = ((a >> 8) + 1) as f32 / 16_777_216.0;
        let j = b >> 8;
        let q = j >> 22;
        let g = (j & 0x3f_ffff) as f32 - 2_097_152.0 + 0.5;
        let r = g * (std::f32::consts::PI / 8_388_608.0);
        let radius = (-2.0 * ln(u1)).sqrt();
        let z = r * r;
        let s = r + r * z * (-1.666_665_5e-1 + z * (8.332_161e-3 + z * -1.951_529_6e-4));
        let c =
            1.0 - 0.5 * z + z * z * (4.166_664_6e-2 + z * (-1.388_731_6e-3 + z * 2.443_315_7e-5));
        let (sin, cos) = [(s, c), (c, -s), (-s, -c), (-c, s)][q as usize];
        (radius * cos, radius * sin)
    }

    /// The `n` first standard normals of rollout `k` in `iteration`.
    pub fn normals(seed: u64, iteration: u64, k: u32, n: usize) -> Vec<f64> {
        let state0 = mix(mix(seed ^ mix(iteration)) ^ u64::from(k));
        let inc = (u64::from(k) << 1) | 1;
        // rand_pcg's Pcg32::new(state, stream): one step after adding the increment.
        let mut s = state0
            .wrapping_add(inc)
            .wrapping_mul(PCG_MUL)
            .wrapping_add(inc);
        let mut next = || {
            let old = s;
            s = s.wrapping_mul(PCG_MUL).wrapping_add(inc);
            let xsh = (((old >> 18) ^ old) >> 27) as u32;
            xsh.rotate_right((old >> 59) as u32)
        };
        let mut out = Vec::with_capacity(n + 1);
        while out.len() < n {
            let (z0, z1) = pair(next(), next());
            out.push(f64::from(z0));
            out.push(f64::from(z1));
        }
        out.truncate(n);
        out
    }
}

/// A unicycle with a slow drift and a state-dependent `G`: `x = (px, py, heading)`,
/// `u = (speed, turn rate)`, so `G(x)` mixes both channels into the position rows. The cost
/// pulls it to `(1, 0.5)`; `py < -floor` is a crash (the state then freezes).
#[derive(Clone, Copy, Debug)]
pub struct Unicycle {
    pub floor: f64,
}

impl Model for Unicycle {
    fn nx(&self) -> usize {
        3
    }
    fn f(&self, x: &[f64], t: f64) -> Vec<f64> {
        vec![-0.1 * x[0], 0.05 * t, -0.2 * x[2]]
    }
    fn g(&self, x: &[f64], _t: f64) -> Vec<f64> {
        let (s, c) = x[2].sin_cos();
        vec![c, 0.1, s, 0.0, 0.0, 1.0]
    }
    fn q(&self, x: &[f64], step: usize) -> f64 {
        (x[0] - 1.0).powi(2) + 2.0 * (x[1] - 0.5).powi(2) + 0.1 * x[2] * x[2] + 0.01 * step as f64
    }
    fn phi(&self, x: &[f64]) -> f64 {
        5.0 * ((x[0] - 1.0).powi(2) + (x[1] - 0.5).powi(2))
    }
    fn crashed(&self, x: &[f64], _step: Option<usize>) -> bool {
        x[1] < -self.floor
    }
}
