// The update of Eq. (34) as reductions in workgroup memory:
// reduce_slots: per weight slot i, m_i = min_k S_{i,k}, s_i = sum_k e_{i,k}, s2_i = sum e^2,
//               e_{i,k} = weight(S_{i,k}, m_i) over finite costs, and the count of
//               non-finite ones;
// reduce_mean:  per (step i, channel j), a_ij = sum_k e_{i,k} du_{i,j,k};
// apply:        u_i <- clamp(u_i + a_i / s_i), the status from slot 0 (the total cost).
// Slot 0 also writes the mean finite total, as m_0 + sum_k (S_k - m_0) / count (no sum of
// costs near f32::MAX overflows before its differences do), into status word 5.
// Under total-cost weighting there is one slot (row 0, the totals) used by every step.
// fit_temperature (adaptive temperature only, before the reductions): one workgroup bisects for
// the temperature whose total-cost weights have the target ESS, as
// mppi_core::update::fit_temperature, and leaves it at W_TEMP, where the reductions read it.
//
// Weights per vehicle (CFG_GROUPS == 2, the per-vehicle launch; mppi_core::update::groups):
// each pass runs once per vehicle g (workgroup id y, or x for the fit) on vehicle g's rows of the
// cost buffer (its share, rows (g + 1) N ..), into its own slots, temperature and mean; vehicle
// g's channels move by its own weights, the vehicles in order, each step clamped as a whole as
// GroupedAccumulator::apply does. The status is the worst vehicle's (a degenerate one first,
// else the fewest effective samples, the lowest-numbered on a tie), with the sums of the
// vehicles' minima and means. With one group (the joint weights) every pass is the joint update.

var<workgroup> red_f: array<f32, RWG>;
var<workgroup> red_g: array<f32, RWG>;
var<workgroup> red_h: array<f32, RWG>;
var<workgroup> red_u: array<u32, RWG>;

const BIG: f32 = 3.4028235e38;

// The core's weight (mppi_core::update::Weights::relative): exp(-(c - mn)/lambda), exactly 0
// beyond WEIGHT_CUTOFF, which the engine takes from mppi_core::update::weight_cutoff.
fn weight(c: f32, mn: f32, inv_lambda: f32) -> f32 {
    let d = (c - mn) * inv_lambda;
    return select(exp(-clamp(d, 0.0, WEIGHT_CUTOFF)), 0.0, d > WEIGHT_CUTOFF);
}

fn total_weighting() -> bool {
    return inb[CFG_WEIGHTING] == 1u;
}

fn adaptive() -> bool {
    return fin(CFG_ESS_TARGET) > 0.0;
}

fn per_vehicle_weights() -> bool {
    return inb[CFG_GROUPS] == 2u;
}

// The groups weighed apart: the vehicles under weights per vehicle, else one.
fn weight_groups() -> u32 {
    return select(1u, GROUPS, per_vehicle_weights());
}

// Group g's first row of the cost buffer: the team's rows, or vehicle g's share.
fn row_base(g: u32) -> u32 {
    return select(0u, (g + 1u) * N, per_vehicle_weights());
}

// The group whose weights move channel j.
fn group_of(j: u32) -> u32 {
    return select(0u, j / GROUP_NU, per_vehicle_weights());
}

// Group g's slot i: min, sum, sum of squares, non-finite count.
fn slot(g: u32, i: u32) -> u32 {
    return W_SLOTS + 4u * (g * N + i);
}

// Group g's weights' 1/temperature: the configured one, or the one fit_temperature found.
fn inv_temperature(g: u32) -> f32 {
    if (adaptive()) {
        return 1.0 / work[W_TEMP + g];
    }
    return fin(CFG_INV_LAMBDA);
}

// The search's interval in u = ln(spread / tau), its tolerance and its step bound
// (mppi_core::update::{U_MIN, U_MAX, ESS_TOLERANCE, MAX_SEARCH_STEPS}).
const FIT_U_MIN: f32 = -17.0;
const FIT_U_MAX: f32 = 42.0;
const FIT_TOLERANCE: f32 = 1e-3;
const FIT_STEPS: u32 = 64u;

var<workgroup> fit_min: f32;
var<workgroup> fit_max: f32;
var<workgroup> fit_count: u32;
var<workgroup> fit_ess: f32;

// The ESS (sum w)^2 / sum w^2 of the totals at temperature tau; uniform across the workgroup.
fn ess_at(l: u32, kk: u32, base: u32, mn: f32, tau: f32) -> f32 {
    let inv = 1.0 / tau;
    var s1 = 0.0;
    var s2 = 0.0;
    for (var k = l; k < kk; k += RWG) {
        let c = costs[base + k];
        if (is_finite_f32(c)) {
            let e = weight(c, mn, inv);
            s1 += e;
            s2 += e * e;
        }
    }
    red_f[l] = s1;
    red_g[l] = s2;
    workgroupBarrier();
    for (var s = RWG / 2u; s > 0u; s = s >> 1u) {
        if (l < s) {
            red_f[l] = red_f[l] + red_f[l + s];
            red_g[l] = red_g[l] + red_g[l + s];
        }
        workgroupBarrier();
    }
    if (l == 0u) {
        fit_ess = select(0.0, red_f[0] * red_f[0] / red_g[0], red_f[0] > 0.0);
    }
    return workgroupUniformLoad(&fit_ess);
}

fn tau_at(spread: f32, u: f32) -> f32 {
    let t = spread * exp(-u);
    return select(spread, t, is_finite_f32(t));
}

@compute @workgroup_size(RWG)
fn fit_temperature(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let g = wid.x;
    let l = lid.x;
    let kk = inb[CFG_K];
    // Group g's totals.
    let base = row_base(g) * kk;
    var mn = BIG;
    var mx = -BIG;
    var nf = 0u;
    for (var k = l; k < kk; k += RWG) {
        let c = costs[base + k];
        if (is_finite_f32(c)) {
            mn = min(mn, c);
            mx = max(mx, c);
            nf += 1u;
        }
    }
    red_f[l] = mn;
    red_g[l] = mx;
    red_u[l] = nf;
    workgroupBarrier();
    for (var s = RWG / 2u; s > 0u; s = s >> 1u) {
        if (l < s) {
            red_f[l] = min(red_f[l], red_f[l + s]);
            red_g[l] = max(red_g[l], red_g[l + s]);
            red_u[l] = red_u[l] + red_u[l + s];
        }
        workgroupBarrier();
    }
    if (l == 0u) {
        fit_min = red_f[0];
        fit_max = red_g[0];
        fit_count = red_u[0];
    }
    let lo_cost = workgroupUniformLoad(&fit_min);
    let hi_cost = workgroupUniformLoad(&fit_max);
    let finite = f32(workgroupUniformLoad(&fit_count));
    let goal = fin(CFG_ESS_TARGET);
    // No finite cost: the update is degenerate; the configured temperature stands.
    var tau = 1.0 / fin(CFG_INV_LAMBDA);
    if (finite > 0.0) {
        // Costs near the largest float can differ by more than it: halve both first.
        var spread = hi_cost - lo_cost;
        if (!is_finite_f32(spread)) {
            spread = hi_cost * 0.5 - lo_cost * 0.5;
        }
        var lo = FIT_U_MIN;
        var hi = FIT_U_MAX;
        if (spread <= 0.0 || goal >= finite) {
            // Equal costs, or a target no temperature exceeds: the flattest weights.
            tau = select(1.0, tau_at(spread, lo), spread > 0.0);
        } else {
            let tol = FIT_TOLERANCE * goal;
            tau = tau_at(spread, hi);
            let e_sharpest = ess_at(l, kk, base, lo_cost, tau);
            if (e_sharpest < goal - tol) {
                for (var step = 1u; step < FIT_STEPS; step++) {
                    let mid = (lo + hi) * 0.5;
                    tau = tau_at(spread, mid);
                    let e = ess_at(l, kk, base, lo_cost, tau);
                    if (abs(e - goal) <= tol) {
                        break;
                    }
                    // ESS falls as u grows: too many samples means too flat, so sharpen.
                    if (e > goal) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
            }
        }
    }
    if (l == 0u) {
        work[W_TEMP + g] = tau;
    }
}

@compute @workgroup_size(RWG)
fn reduce_slots(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = wid.x;
    let g = wid.y;
    let l = lid.x;
    let kk = inb[CFG_K];
    let inv_lambda = inv_temperature(g);
    let row = (row_base(g) + i) * kk;
    var m = BIG;
    var bad = 0u;
    for (var k = l; k < kk; k += RWG) {
        let c = costs[row + k];
        if (is_finite_f32(c)) {
            m = min(m, c);
        } else {
            bad += 1u;
        }
    }
    red_f[l] = m;
    red_u[l] = bad;
    workgroupBarrier();
    for (var s = RWG / 2u; s > 0u; s = s >> 1u) {
        if (l < s) {
            red_f[l] = min(red_f[l], red_f[l + s]);
            red_u[l] = red_u[l] + red_u[l + s];
        }
        workgroupBarrier();
    }
    let mn = red_f[0];
    let nbad = red_u[0];
    workgroupBarrier();
    var s1 = 0.0;
    var s2 = 0.0;
    var s3 = 0.0;
    for (var k = l; k < kk; k += RWG) {
        let c = costs[row + k];
        if (is_finite_f32(c)) {
            let e = weight(c, mn, inv_lambda);
            s1 += e;
            s2 += e * e;
            s3 += c - mn;
        }
    }
    red_f[l] = s1;
    red_g[l] = s2;
    red_h[l] = s3;
    workgroupBarrier();
    for (var s = RWG / 2u; s > 0u; s = s >> 1u) {
        if (l < s) {
            red_f[l] = red_f[l] + red_f[l + s];
            red_g[l] = red_g[l] + red_g[l + s];
            red_h[l] = red_h[l] + red_h[l + s];
        }
        workgroupBarrier();
    }
    if (l == 0u && i == 0u) {
        work[W_GMEAN + g] = select(0.0, mn + red_h[0] / f32(kk - nbad), kk > nbad);
    }
    if (l == 0u) {
        let at = slot(g, i);
        work[at] = mn;
        work[at + 1u] = red_f[0];
        work[at + 2u] = red_g[0];
        work[at + 3u] = bitcast<f32>(nbad);
    }
}

@compute @workgroup_size(RWG)
fn reduce_mean(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = wid.x;
    let j = wid.y;
    let l = lid.x;
    let kk = inb[CFG_K];
    let g = group_of(j);
    let inv_lambda = inv_temperature(g);
    let srow = select(i, 0u, total_weighting());
    let mn = work[slot(g, srow)];
    let row = (row_base(g) + srow) * kk;
    var a = 0.0;
    for (var k = l; k < kk; k += RWG) {
        let c = costs[row + k];
        if (is_finite_f32(c)) {
            a += weight(c, mn, inv_lambda) * dus[(i * NU + j) * kk + k];
        }
    }
    red_f[l] = a;
    workgroupBarrier();
    for (var s = RWG / 2u; s > 0u; s = s >> 1u) {
        if (l < s) {
            red_f[l] = red_f[l] + red_f[l + s];
        }
        workgroupBarrier();
    }
    if (l == 0u) {
        work[W_MEAN + i * NU + j] = red_f[0];
    }
}

@compute @workgroup_size(64)
fn apply(@builtin(local_invocation_id) lid: vec3<u32>) {
    let l = lid.x;
    let groups = weight_groups();
    for (var i = l; i < N; i += 64u) {
        let srow = select(i, 0u, total_weighting());
        var cur: array<f32, NU>;
        for (var j = 0u; j < NU; j++) {
            cur[j] = fin(OFF_PLAN + i * NU + j);
        }
        // Group by group, as GroupedAccumulator::apply: a group's channels move by its mean,
        // the whole step is clamped, and a degenerate group or a non-finite result moves none.
        for (var g = 0u; g < groups; g++) {
            let s = work[slot(g, srow) + 1u];
            var ok = work[slot(g, 0u) + 1u] > 0.0 && s > 0.0;
            var next: array<f32, NU>;
            for (var j = 0u; j < NU; j++) {
                let d = select(0.0, work[W_MEAN + i * NU + j] / s, group_of(j) == g);
                next[j] = min(max(cur[j] + d, fin(CFG_UMIN + j)), fin(CFG_UMAX + j));
                ok = ok && is_finite_f32(next[j]);
            }
            if (ok) {
                cur = next;
            }
        }
        for (var j = 0u; j < NU; j++) {
            work[W_OUT + i * NU + j] = cur[j];
        }
    }
    if (l == 0u) {
        var worst = 0u;
        var worst_ess = 0.0;
        var worst_degenerate = false;
        var min_sum = 0.0;
        var mean_sum = 0.0;
        for (var g = 0u; g < groups; g++) {
            let at = slot(g, 0u);
            let sum0 = work[at + 1u];
            let degenerate = !(sum0 > 0.0);
            let ess = select(sum0 * sum0 / work[at + 2u], 0.0, degenerate);
            min_sum += work[at];
            mean_sum += work[W_GMEAN + g];
            if (g == 0u || (!worst_degenerate && (degenerate || ess < worst_ess))) {
                worst = g;
                worst_ess = ess;
                worst_degenerate = degenerate;
            }
        }
        work[W_STATUS] = min_sum;
        work[W_STATUS + 1u] = worst_ess;
        work[W_STATUS + 2u] = bitcast<f32>(inb[CFG_K]);
        work[W_STATUS + 3u] = work[slot(worst, 0u) + 3u];
        work[W_STATUS + 4u] = bitcast<f32>(select(0u, 1u, worst_degenerate));
        work[W_STATUS + 5u] = mean_sum;
        work[W_STATUS + 6u] = work[W_TEMP + worst];
    }
}
