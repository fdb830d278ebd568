// One invocation per rollout (Fig. 1): the state lives in registers, the noise is regenerated
// from the seed, the per-step costs go to `costs[i * K + k]` and are turned into the cost-to-go
// with a compensated backward sum, exactly as mppi_core::rollout::simulate.

@compute @workgroup_size(WG)
fn rollout(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    let kk = inb[CFG_K];
    if (k >= kk) {
        return;
    }
    let dt = fin(CFG_DT);
    let scale = fin(CFG_SCALE);
    let coeff = fin(CFG_COEFF);
    let base = vec2<u32>(inb[OFF_STEP], inb[OFF_STEP + 1u]);
    var t = fin(OFF_STEP + 2u);
    var ns = normals_new(base, k);
    var x: array<f32, NX>;
    for (var j = 0u; j < NX; j++) {
        x[j] = fin(OFF_X0 + j);
    }
    var frozen = model_terminated(&x, 0u);
    let rate = fin(CFG_RATE);
    let corr = fin(CFG_CORR);
    var previous: array<f32, NU>;
    var z_prev: array<f32, NU>;
    var du_prev: array<f32, NU>;
    for (var i = 0u; i < N; i++) {
        var eps: array<f32, NU>;
        for (var c = 0u; c < NU; c++) {
            eps[c] = normal_next(&ns);
        }
        // Time-correlated noise (mppi_core::colored): z_i = a z_{i-1} + b eps_i.
        if (i > 0u && corr != 0.0) {
            for (var c = 0u; c < NU; c++) {
                eps[c] = z_prev[c] * corr + eps[c] * fin(CFG_CORR_B);
            }
        }
        z_prev = eps;
        var u: array<f32, NU>;
        var du: array<f32, NU>;
        var applied: array<f32, NU>;
        for (var r = 0u; r < NU; r++) {
            var raw = 0.0;
            for (var c = 0u; c <= r; c++) {
                raw += fin(CFG_CHOL + r * NU + c) * eps[c];
            }
            raw = raw * scale;
            let ur = fin(OFF_PLAN + i * NU + r);
            let vr = min(max(ur + raw, fin(CFG_UMIN + r)), fin(CFG_UMAX + r));
            u[r] = ur;
            du[r] = vr - ur;
            applied[r] = ur + du[r];
            dus[(i * NU + r) * kk + k] = du[r];
        }
        if (!frozen) {
            model_step(&x, applied, t, dt);
            frozen = model_terminated(&x, i + 1u);
        }
        var a = 0.0;
        var b = 0.0;
        var cc = 0.0;
        for (var r = 0u; r < NU; r++) {
            var rdu = 0.0;
            var ru = 0.0;
            for (var c = 0u; c < NU; c++) {
                let w = fin(CFG_R + r * NU + c);
                rdu += w * du[c];
                ru += w * u[c];
            }
            a += du[r] * rdu;
            b += u[r] * rdu;
            cc += u[r] * ru;
        }
        var c_i = dt * (model_running(&x, i) + (coeff * a + b + 0.5 * cc));
        // The control-rate penalty (w / dt) |v_i - v_{i-1}|^2 of steps i >= 1.
        if (i > 0u && rate != 0.0) {
            var sq = 0.0;
            for (var r = 0u; r < NU; r++) {
                let d = applied[r] - previous[r];
                sq += d * d;
            }
            c_i += rate * sq;
        }
        previous = applied;
        // Its likelihood ratio beyond the white terms: dt (du^T R du - e^T R e / (1 - a^2)) / (2 nu),
        // e = du_i - a du_{i-1}, for i >= 1.
        if (i > 0u && corr != 0.0) {
            var e: array<f32, NU>;
            for (var r = 0u; r < NU; r++) {
                e[r] = du[r] - du_prev[r] * corr;
            }
            var m = 0.0;
            for (var r = 0u; r < NU; r++) {
                var re = 0.0;
                for (var c = 0u; c < NU; c++) {
                    re += fin(CFG_R + r * NU + c) * e[c];
                }
                m += e[r] * re;
            }
            c_i += dt * ((a - m * fin(CFG_CORR_INV_B2)) * fin(CFG_HALF_INV_NU));
        }
        du_prev = du;
        costs[i * kk + k] = c_i;
        t += dt;
    }
    cost_to_go(k, kk, model_terminal(&x));
}
