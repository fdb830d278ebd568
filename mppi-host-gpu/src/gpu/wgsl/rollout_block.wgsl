// Per-vehicle mode (Sec. V.A, a block of threads per rollout): vehicle j of rollout k gets its
// own invocation; the RPW rollouts of a workgroup share their vehicles' positions and cost
// shares in workgroup memory. Each vehicle reads its own channels of the rollout's one noise
// stream by jumping ahead (pcg_advance), so the perturbations are those of the per-rollout
// mode and of the core, bit for bit in the integer stream.
// With CFG_GROUPS set (weights per vehicle), vehicle j also writes its own share of each step's
// cost to rows N (j + 1) .. N (j + 2) of `costs` and sums them backwards with its terminal share.

var<workgroup> team_pos_wg: array<vec3<f32>, WGB>;
var<workgroup> share_wg: array<f32, WGB>;
var<workgroup> term_wg: array<u32, WGB>;
var<private> my_slot: u32;

fn team_position(l: u32) -> vec3<f32> {
    return team_pos_wg[my_slot * M + l];
}

@compute @workgroup_size(WGB)
fn rollout(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let lane = lid.x;
    let j = lane % M;
    let slot = lane / M;
    my_slot = slot;
    let kk = inb[CFG_K];
    let k_raw = wid.x * RPW + slot;
    let live = k_raw < kk;
    let k = min(k_raw, kk - 1u);
    let dt = fin(CFG_DT);
    let scale = fin(CFG_SCALE);
    let coeff = fin(CFG_COEFF);
    let base = vec2<u32>(inb[OFF_STEP], inb[OFF_STEP + 1u]);
    var t = fin(OFF_STEP + 2u);
    var g = rollout_pcg(base, k);
    pcg_advance(&g, j * NUV);
    let jump = lcg_jump(g.inc, NU - NUV);
    var x: array<f32, NXV>;
    for (var s = 0u; s < NXV; s++) {
        x[s] = fin(OFF_X0 + vehicle_index(j, s));
    }
    team_pos_wg[lane] = vec3<f32>(x[0], x[1], x[2]);
    workgroupBarrier();
    term_wg[lane] = select(0u, 1u, vehicle_terminated(j, &x, 0u));
    workgroupBarrier();
    var frozen = false;
    for (var l = 0u; l < M; l++) {
        frozen = frozen || term_wg[slot * M + l] != 0u;
    }
    workgroupBarrier();
    let rate = fin(CFG_RATE);
    let corr = fin(CFG_CORR);
    let record = inb[CFG_GROUPS] != 0u;
    var previous: array<f32, NUV>;
    var z_prev: array<f32, NUV>;
    var du_prev: array<f32, NUV>;
    for (var i = 0u; i < N; i++) {
        var eps: array<f32, NUV>;
        for (var c = 0u; c < NUV; c += 2u) {
            let a = pcg_next(&g);
            let b = pcg_next(&g);
            let z = box_muller(a, b);
            eps[c] = z.x;
            eps[c + 1u] = z.y;
        }
        // Time-correlated noise (mppi_core::colored), per channel: z_i = a z_{i-1} + b eps_i.
        if (i > 0u && corr != 0.0) {
            for (var c = 0u; c < NUV; c++) {
                eps[c] = z_prev[c] * corr + eps[c] * fin(CFG_CORR_B);
            }
        }
        z_prev = eps;
        g.state = jump_apply(jump, g.state);
        var u: array<f32, NUV>;
        var du: array<f32, NUV>;
        var applied: array<f32, NUV>;
        for (var r = 0u; r < NUV; r++) {
            let gr = j * NUV + r;
            var raw = 0.0;
            for (var c = 0u; c <= r; c++) {
                raw += fin(CFG_CHOL + gr * NU + j * NUV + c) * eps[c];
            }
            raw = raw * scale;
            let ur = fin(OFF_PLAN + i * NU + gr);
            let vr = min(max(ur + raw, fin(CFG_UMIN + gr)), fin(CFG_UMAX + gr));
            u[r] = ur;
            du[r] = vr - ur;
            applied[r] = ur + du[r];
            if (live) {
                dus[(i * NU + gr) * kk + k] = du[r];
            }
        }
        if (!frozen) {
            vehicle_step(&x, applied, t, dt);
        }
        team_pos_wg[lane] = vec3<f32>(x[0], x[1], x[2]);
        workgroupBarrier();
        var a = 0.0;
        var b = 0.0;
        var cc = 0.0;
        for (var r = 0u; r < NUV; r++) {
            var rdu = 0.0;
            var ru = 0.0;
            for (var c = 0u; c < NUV; c++) {
                let w = fin(CFG_R + (j * NUV + r) * NU + j * NUV + c);
                rdu += w * du[c];
                ru += w * u[c];
            }
            a += du[r] * rdu;
            b += u[r] * rdu;
            cc += u[r] * ru;
        }
        // This vehicle's part of the control-rate penalty, in the share's units (times dt below).
        var rate_share = 0.0;
        if (i > 0u && rate != 0.0) {
            var sq = 0.0;
            for (var r = 0u; r < NUV; r++) {
                let d = applied[r] - previous[r];
                sq += d * d;
            }
            rate_share = rate * sq / dt;
        }
        previous = applied;
        // This vehicle's part of the likelihood ratio of time-correlated noise (R is
        // block-diagonal here, so the quadratic forms split by vehicle).
        var corr_share = 0.0;
        if (i > 0u && corr != 0.0) {
            var e: array<f32, NUV>;
            for (var r = 0u; r < NUV; r++) {
                e[r] = du[r] - du_prev[r] * corr;
            }
            var m = 0.0;
            for (var r = 0u; r < NUV; r++) {
                var re = 0.0;
                for (var c = 0u; c < NUV; c++) {
                    re += fin(CFG_R + (j * NUV + r) * NU + j * NUV + c) * e[c];
                }
                m += e[r] * re;
            }
            corr_share = (a - m * fin(CFG_CORR_INV_B2)) * fin(CFG_HALF_INV_NU);
        }
        du_prev = du;
        let share = vehicle_running(j, &x, i) + (coeff * a + b + 0.5 * cc) + rate_share
            + corr_share;
        share_wg[lane] = share;
        if (record && live) {
            costs[((j + 1u) * N + i) * kk + k] = dt * share;
        }
        term_wg[lane] = select(0u, 1u, !frozen && vehicle_terminated(j, &x, i + 1u));
        workgroupBarrier();
        var total = 0.0;
        for (var l = 0u; l < M; l++) {
            total += share_wg[slot * M + l];
            frozen = frozen || term_wg[slot * M + l] != 0u;
        }
        if (j == 0u && live) {
            costs[i * kk + k] = dt * total;
        }
        t += dt;
    }
    // Lane 0 has read the last step's shares before anyone overwrites them.
    workgroupBarrier();
    let phi_j = vehicle_terminal(j, &x);
    share_wg[lane] = phi_j;
    if (record && live) {
        cost_to_go_rows(k, kk, (j + 1u) * N, phi_j);
    }
    workgroupBarrier();
    var phi = 0.0;
    for (var l = 0u; l < M; l++) {
        phi += share_wg[slot * M + l];
    }
    if (j == 0u && live) {
        cost_to_go(k, kk, phi);
    }
}
