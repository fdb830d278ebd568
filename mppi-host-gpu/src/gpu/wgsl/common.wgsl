// Bindings and layout shared by every engine kernel. The engine prepends the size constants
// (NX, NU, N, WG, RWG and the CFG_/OFF_/W_ offsets).

@group(0) @binding(0) var<storage, read> inb: array<u32>;
@group(0) @binding(1) var<storage, read_write> costs: array<f32>;
@group(0) @binding(2) var<storage, read_write> dus: array<f32>;
@group(0) @binding(3) var<storage, read_write> work: array<f32>;
@group(0) @binding(4) var<storage, read> params: Params;
@group(0) @binding(5) var<storage, read> grid: array<f32>;

fn fin(i: u32) -> f32 {
    return bitcast<f32>(inb[i]);
}

// Compensated (Kahan-Babuska-Neumaier) backward sum of rollout k's step costs, in place:
// costs[i] <- phi + sum_{j >= i} c_j, as mppi_core::rollout::KahanSum.
fn cost_to_go(k: u32, kk: u32, terminal: f32) {
    cost_to_go_rows(k, kk, 0u, terminal);
}

// The same over the N rows from row0 (a vehicle's share of the cost, weights per vehicle).
fn cost_to_go_rows(k: u32, kk: u32, row0: u32, terminal: f32) {
    var s = terminal;
    var comp = 0.0;
    for (var i = N; i > 0u; i--) {
        let idx = (row0 + i - 1u) * kk + k;
        let c = costs[idx];
        let t = s + c;
        if (abs(s) >= abs(c)) {
            comp += (s - t) + c;
        } else {
            comp += (c - t) + s;
        }
        s = t;
        costs[idx] = s + comp;
    }
}
