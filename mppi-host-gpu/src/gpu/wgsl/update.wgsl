// The update of Eq. (34) as reductions in workgroup memory:
// reduce_slots: per weight slot i, m_i = min_k S_{i,k}, s_i = sum_k e_{i,k}, s2_i = sum e^2,
//               e_{i,k} = weight(S_{i,k}, m_i) over finite costs, and the count of
//               non-finite ones;
// reduce_mean:  per (step i, channel j), a_ij = sum_k e_{i,k} du_{i,j,k};
// apply:        u_i <- clamp(u_i + a_i / s_i), the status from slot 0 (the total cost).
// Slot 0 also writes the mean finite total, as m_0 + sum_k (S_k - m_0) / count (no sum of
// costs near f32::MAX overflows before its differences do), into status word 5.
// Under total-cost weighting there is one slot (row 0, the totals) used by every step.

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

@compute @workgroup_size(RWG)
fn reduce_slots(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = wid.x;
    let l = lid.x;
    let kk = inb[CFG_K];
    let inv_lambda = fin(CFG_INV_LAMBDA);
    var m = BIG;
    var bad = 0u;
    for (var k = l; k < kk; k += RWG) {
        let c = costs[i * kk + k];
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
        let c = costs[i * kk + k];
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
    if (l == 0u && i == 0u && kk > nbad) {
        work[W_STATUS + 5u] = mn + red_h[0] / f32(kk - nbad);
    }
    if (l == 0u) {
        work[W_SLOTS + 4u * i] = mn;
        work[W_SLOTS + 4u * i + 1u] = red_f[0];
        work[W_SLOTS + 4u * i + 2u] = red_g[0];
        work[W_SLOTS + 4u * i + 3u] = bitcast<f32>(nbad);
    }
}

@compute @workgroup_size(RWG)
fn reduce_mean(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = wid.x;
    let j = wid.y;
    let l = lid.x;
    let kk = inb[CFG_K];
    let inv_lambda = fin(CFG_INV_LAMBDA);
    let row = select(i, 0u, total_weighting());
    let mn = work[W_SLOTS + 4u * row];
    var a = 0.0;
    for (var k = l; k < kk; k += RWG) {
        let c = costs[row * kk + k];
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
    let sum0 = work[W_SLOTS + 1u];
    for (var i = l; i < N; i += 64u) {
        let row = select(i, 0u, total_weighting());
        let s = work[W_SLOTS + 4u * row + 1u];
        var ok = sum0 > 0.0 && s > 0.0;
        var next: array<f32, NU>;
        for (var j = 0u; j < NU; j++) {
            let u = fin(OFF_PLAN + i * NU + j);
            next[j] = min(max(u + work[W_MEAN + i * NU + j] / s, fin(CFG_UMIN + j)), fin(CFG_UMAX + j));
            ok = ok && is_finite_f32(next[j]);
        }
        for (var j = 0u; j < NU; j++) {
            work[W_OUT + i * NU + j] = select(fin(OFF_PLAN + i * NU + j), next[j], ok);
        }
    }
    if (l == 0u) {
        let degenerate = !(sum0 > 0.0);
        work[W_STATUS] = work[W_SLOTS];
        work[W_STATUS + 1u] = select(sum0 * sum0 / work[W_SLOTS + 2u], 0.0, degenerate);
        work[W_STATUS + 2u] = bitcast<f32>(inb[CFG_K]);
        work[W_STATUS + 3u] = work[W_SLOTS + 3u];
        work[W_STATUS + 4u] = bitcast<f32>(select(0u, 1u, degenerate));
    }
}
