// The core's noise streams (mppi-core/src/noise.rs) in 32-bit words.
// A u64 is vec2<u32>(lo, hi); all arithmetic is mod 2^64 like the Rust `wrapping_*` calls.

// Full 64-bit product of two u32 (WGSL has no mul-hi), by 16-bit halves.
fn mul32x32(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    let mid = (p00 >> 16u) + (p01 & 0xffffu) + (p10 & 0xffffu);
    let lo = (p00 & 0xffffu) | (mid << 16u);
    let hi = p11 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u);
    return vec2<u32>(lo, hi);
}

fn mul64(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    let p = mul32x32(a.x, b.x);
    return vec2<u32>(p.x, p.y + a.x * b.y + a.y * b.x);
}

fn add64(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    let lo = a.x + b.x;
    return vec2<u32>(lo, a.y + b.y + select(0u, 1u, lo < a.x));
}

// Right shift by 0 < s < 32.
fn shr64(a: vec2<u32>, s: u32) -> vec2<u32> {
    return vec2<u32>((a.x >> s) | (a.y << (32u - s)), a.y >> s);
}

fn splitmix64(z0: vec2<u32>) -> vec2<u32> {
    var z = add64(z0, vec2<u32>(0x7F4A7C15u, 0x9E3779B9u));
    z = mul64(z ^ shr64(z, 30u), vec2<u32>(0x1CE4E5B9u, 0xBF58476Du));
    z = mul64(z ^ shr64(z, 27u), vec2<u32>(0x133111EBu, 0x94D049BBu));
    return z ^ shr64(z, 31u);
}

const PCG_MUL: vec2<u32> = vec2<u32>(0x4C957F2Du, 0x5851F42Du);

struct Pcg {
    state: vec2<u32>,
    inc: vec2<u32>,
}

// rand_pcg::Pcg32::new(state, stream): inc = 2 stream + 1, state = (state + inc) * MUL + inc.
fn pcg_new(state: vec2<u32>, stream: vec2<u32>) -> Pcg {
    let inc = vec2<u32>((stream.x << 1u) | 1u, (stream.y << 1u) | (stream.x >> 31u));
    return Pcg(add64(mul64(add64(state, inc), PCG_MUL), inc), inc);
}

// PCG-XSH-RR 64/32 output of the current state, then one LCG step.
fn pcg_next(g: ptr<function, Pcg>) -> u32 {
    let old = (*g).state;
    (*g).state = add64(mul64(old, PCG_MUL), (*g).inc);
    let y = old ^ shr64(old, 18u);
    let xsh = (y.x >> 27u) | (y.y << 5u);
    let rot = old.y >> 27u;
    return (xsh >> rot) | (xsh << ((32u - rot) & 31u));
}

// The LCG map of `delta` steps of a stream, state -> mul * state + add (Brown, "Random number
// generation with arbitrary strides", 1994): what lets the vehicles of one rollout read their
// own channels of the rollout's stream.
struct Jump {
    mul: vec2<u32>,
    add: vec2<u32>,
}

fn lcg_jump(inc: vec2<u32>, delta: u32) -> Jump {
    var acc_mul = vec2<u32>(1u, 0u);
    var acc_add = vec2<u32>(0u, 0u);
    var cur_mul = PCG_MUL;
    var cur_add = inc;
    var d = delta;
    while (d > 0u) {
        if ((d & 1u) != 0u) {
            acc_mul = mul64(acc_mul, cur_mul);
            acc_add = add64(mul64(acc_add, cur_mul), cur_add);
        }
        cur_add = mul64(add64(cur_mul, vec2<u32>(1u, 0u)), cur_add);
        cur_mul = mul64(cur_mul, cur_mul);
        d = d >> 1u;
    }
    return Jump(acc_mul, acc_add);
}

fn jump_apply(j: Jump, state: vec2<u32>) -> vec2<u32> {
    return add64(mul64(j.mul, state), j.add);
}

// Advances the stream by `delta` outputs in O(log delta).
fn pcg_advance(g: ptr<function, Pcg>, delta: u32) {
    (*g).state = jump_apply(lcg_jump((*g).inc, delta), (*g).state);
}

// The stream of rollout k: state = splitmix64(base ^ k), stream k.
fn rollout_pcg(base: vec2<u32>, k: u32) -> Pcg {
    return pcg_new(splitmix64(base ^ vec2<u32>(k, 0u)), vec2<u32>(k, 0u));
}

const TWO_POW_M24: f32 = 5.9604644775390625e-8;
// f32(pi) * 2^-23, the contract's angle step.
const ANGLE_STEP: f32 = 3.7450702e-7;

// The contract's ln for positive normal x (docs/noise.md): exponent split off, mantissa in
// [sqrt(1/2), sqrt(2)), Cephes' polynomial. The same operations as mppi_core::fastmath; a
// shader compiler may fuse a multiply and an add, so the bits can differ (the bound is tested).
fn contract_ln(x: f32) -> f32 {
    let bits = bitcast<u32>(x);
    var e = i32((bits >> 23u) & 0xffu) - 126;
    var m = bitcast<f32>((bits & 0x7fffffu) | 0x3f000000u);
    if (m < 0.70710677) {
        e = e - 1;
        m = m + m;
    }
    let f = m - 1.0;
    let z = f * f;
    var y = 7.0376836e-2;
    y = y * f - 1.1514610e-1;
    y = y * f + 1.1676999e-1;
    y = y * f - 1.2420141e-1;
    y = y * f + 1.4249323e-1;
    y = y * f - 1.6668058e-1;
    y = y * f + 2.0000714e-1;
    y = y * f - 2.4999994e-1;
    y = y * f + 3.3333330e-1;
    let fe = f32(e);
    y = y * f * z;
    y = y + -2.1219444e-4 * fe;
    y = y + -0.5 * z;
    return (f + y) + 0.69335938 * fe;
}

// Box-Muller on two words, the contract's f32 formula: the quadrant from the word's top bits,
// the Cephes sin/cos kernels on |r| < pi/4 (no range reduction, no built-in sin/cos/log).
fn box_muller(a: u32, b: u32) -> vec2<f32> {
    let u1 = f32((a >> 8u) + 1u) * TWO_POW_M24;
    let j = b >> 8u;
    let g = f32(i32(j & 0x3fffffu) - 0x200000) + 0.5;
    let r = g * ANGLE_STEP;
    let radius = sqrt(-2.0 * contract_ln(u1));
    let z = r * r;
    let s = r + r * z * (-1.6666655e-1 + z * (8.332161e-3 + z * -1.9515296e-4));
    let c = 1.0 - 0.5 * z + z * z * (4.1666646e-2 + z * (-1.3887316e-3 + z * 2.4433157e-5));
    // Quadrant q = j >> 22: (sin, cos) = (s, c), (c, -s), (-s, -c), (-c, s).
    let odd = (j & 0x400000u) != 0u;
    var sn = select(s, c, odd);
    var cs = select(c, s, odd);
    sn = select(sn, -sn, (j & 0x800000u) != 0u);
    cs = select(cs, -cs, (((j >> 22u) ^ (j >> 23u)) & 1u) != 0u);
    return vec2<f32>(radius * cs, radius * sn);
}

struct Normals {
    rng: Pcg,
    spare: f32,
    has_spare: bool,
}

fn normals_new(base: vec2<u32>, k: u32) -> Normals {
    return Normals(rollout_pcg(base, k), 0.0, false);
}

fn normal_next(s: ptr<function, Normals>) -> f32 {
    if ((*s).has_spare) {
        (*s).has_spare = false;
        return (*s).spare;
    }
    // A local copy: naga 30's SPIR-V writer mishandles pointers into struct fields.
    var g = (*s).rng;
    let a = pcg_next(&g);
    let b = pcg_next(&g);
    (*s).rng = g;
    let z = box_muller(a, b);
    (*s).spare = z.y;
    (*s).has_spare = true;
    return z.x;
}

fn is_finite_f32(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7f800000u) != 0x7f800000u;
}
