//! Link-time proof that no panic is reachable from mppi-core's public API.
//!
//! Every public entry point is called with inputs the optimiser cannot see (volatile reads), and
//! the panic handler calls a function that does not exist: if any panic path survives
//! optimisation, the link fails with `undefined symbol: mppi_core_panic_is_reachable`.
//! Build: `cargo build --release` in this directory (target thumbv7em-none-eabihf).
#![no_std]
#![no_main]

use core::fmt::Write;
use core::panic::PanicInfo;
use core::ptr::read_volatile;

use cortex_m_rt::entry;
use mppi_core::likelihood::{control_terms, exploration_coeff};
use mppi_core::link::{
    self, CostChunk, Fnv64, Key, MAX_FRAME, Message, Receiver, Refusal, RefusalCode, Request,
    ResponseMode, TopN,
};
use mppi_core::noise::{NormalStream, PerturbationStream, rollout_rng};
use mppi_core::params::lambda_from_control_weight;
use mppi_core::rollout::{KahanSum, RolloutBuffers, simulate};
use mppi_core::team::{agent_block, block_diagonal};
use mppi_core::theorem1::{
    ImportanceTerms, general_update, innovation, path_integral_sigma, substitution_matrix,
};
use mppi_core::update::{Accumulator, softmin_weights};
use mppi_core::{
    Cost, Dynamics, FeedSet, Mppi, MppiParams, Plan, ReferenceEngine, RolloutEngine, Weighting,
};
use nalgebra::{SMatrix, SVector};

unsafe extern "C" {
    /// Deliberately undefined: referenced only by the panic handler.
    fn mppi_core_panic_is_reachable() -> !;
}

#[cfg(not(feature = "find-panics"))]
#[panic_handler]
fn panic(_: &PanicInfo) -> ! {
    unsafe { mppi_core_panic_is_reachable() }
}

/// With `--features find-panics` the binary links, and `llvm-objdump -d` shows which call
/// sites still reach `core::panicking` (see docs/embedded.md).
#[cfg(feature = "find-panics")]
#[panic_handler]
fn panic(_: &PanicInfo) -> ! {
    loop {
        core::hint::spin_loop();
    }
}

#[cfg(feature = "defmt")]
mod logger {
    //! A logger that drops everything: enough for defmt's derived `Format` code to link.
    #[defmt::global_logger]
    struct Null;
    unsafe impl defmt::Logger for Null {
        fn acquire() {}
        unsafe fn flush() {}
        unsafe fn release() {}
        unsafe fn write(_bytes: &[u8]) {}
    }
    defmt::timestamp!("{=u32}", 0);
}

static mut INPUTS: [f32; 16] = [0.1; 16];
static mut BYTES: [u8; 64] = [0xA5; 64];
static mut SINK: f32 = 0.0;

fn input(i: usize) -> f32 {
    // SAFETY: single-threaded firmware; volatile so the optimiser cannot fold the inputs.
    unsafe { read_volatile(core::ptr::addr_of!(INPUTS).cast::<f32>().add(i % 16)) }
}

fn byte(i: usize) -> u8 {
    // SAFETY: as above.
    unsafe { read_volatile(core::ptr::addr_of!(BYTES).cast::<u8>().add(i % 64)) }
}

fn sink(v: f32) {
    // SAFETY: as above.
    unsafe { core::ptr::write_volatile(core::ptr::addr_of_mut!(SINK), v) }
}

/// The paper's velocity-controlled cart-pole, inline so the proof depends on the core only.
struct CartPole;
impl Dynamics<f32, 4, 1> for CartPole {
    const ACTUATED_START: usize = 2;
    fn drift(&self, x: &SVector<f32, 4>, _t: f32) -> SVector<f32, 4> {
        let (th, pd, thd) = (x[1], x[2], x[3]);
        let acc = -10.0 * pd;
        SVector::<f32, 4>::new(
            pd,
            thd,
            acc,
            -(acc * libm_cos(th) + 9.81 * libm_sin(th)) / 0.25,
        )
    }
    fn control_matrix(&self, x: &SVector<f32, 4>, _t: f32) -> SMatrix<f32, 4, 1> {
        SMatrix::<f32, 4, 1>::new(0.0, 0.0, 10.0, -10.0 * libm_cos(x[1]) / 0.25)
    }
}
fn libm_cos(v: f32) -> f32 {
    nalgebra::ComplexField::cos(v)
}
fn libm_sin(v: f32) -> f32 {
    nalgebra::ComplexField::sin(v)
}
struct SwingUp;
impl Cost<f32, 4> for SwingUp {
    fn running(&self, x: &SVector<f32, 4>, _step: usize) -> f32 {
        let c = 1.0 + libm_cos(x[1]);
        x[0] * x[0] + 500.0 * c * c + x[2] * x[2] + x[3] * x[3]
    }
    fn terminated(&self, x: &SVector<f32, 4>) -> bool {
        x[0].abs() > 10.0
    }
}

struct Discard;
impl Write for Discard {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        sink(s.len() as f32);
        Ok(())
    }
}

const N: usize = 8;

/// Every public entry point of the link: encoders, decoders (keyed and not), the receiver on
/// opaque bytes, `select_top` and the configuration hash.
fn link_api(ctrl: &Mppi<f32, 4, 1, N>) {
    let key = Key::new([byte(0); link::KEY_LEN]);
    let mut frame = [0u8; MAX_FRAME];
    let plan = [input(1); N];
    let x = [input(0); 4];
    let mode = if input(2) > 0.5 {
        ResponseMode::AllCosts
    } else {
        ResponseMode::TopN(u16::from(byte(3)))
    };
    let mut msgs = [Message::Refused(Refusal {
        plan_version: 1,
        code: RefusalCode::Replay,
        detail: 2,
    }); 4];
    match Request::new(1, 2, byte(4).into(), mode, input(5), &x, &plan) {
        Ok(mut r) => {
            r.config_hash = link::config_hash(ctrl.config(), Fnv64::new().f32(input(6)).finish());
            msgs[0] = Message::Request(r);
        }
        Err(e) => {
            let _ = write!(Discard, "{e}");
        }
    }
    let costs = [input(7); 16];
    if let Ok(c) = CostChunk::new(1, byte(5).into(), byte(6).into(), 0, &costs) {
        msgs[1] = Message::Costs(c);
    }
    let mut pairs = [(0u32, 0.0f32); 4];
    let sel = link::select_top(&costs, input(8), &mut pairs);
    let top = TopN::new(
        1,
        byte(7).into(),
        sel.non_finite,
        sel.dropped_mass,
        sel.min_cost,
        pairs.get(..sel.count).unwrap_or(&[]),
    );
    if let Ok(t) = top {
        msgs[2] = Message::Top(t);
    }
    let mut rx = Receiver::new();
    let mut keyed = Receiver::keyed(key);
    for (i, m) in msgs.iter().enumerate() {
        let n = if i % 2 == 0 {
            link::encode(3, i as u32, m, &mut frame)
        } else {
            link::encode_keyed(3, i as u32, m, &key, &mut frame)
        };
        if let Ok(n) = n {
            sink(m.encoded_len() as f32 + m.encoded_len_tagged() as f32);
            let bytes = frame.get(..n).unwrap_or(&[]);
            if let Ok((f, used)) = link::decode(bytes) {
                sink(f.seq as f32 + used as f32);
            }
            if let Err(e) = link::decode_keyed(bytes, &key) {
                let _ = write!(Discard, "{e}");
            }
        }
    }
    for i in 0..2 * MAX_FRAME {
        let b = if i < 4 * 64 {
            frame.get(i).copied().unwrap_or(0)
        } else {
            byte(i)
        };
        rx.push(b);
        keyed.push(b);
        for r in [&mut rx, &mut keyed] {
            while let Some(ev) = r.poll() {
                match ev {
                    Ok(f) => sink(f.session as f32),
                    Err(e) => {
                        let _ = write!(Discard, "{e}");
                        sink(e.frame_len().unwrap_or(0) as f32);
                    }
                }
            }
        }
    }
    if let Some(e) = rx.abandon_partial() {
        let _ = write!(Discard, "{e}");
    }
    sink((rx.skipped() + rx.bad_headers() + keyed.pending() as u32) as f32);
    keyed.clear();
    sink(link::crc32(&frame) as f32);
}

#[entry]
fn main() -> ! {
    let mut params = MppiParams::<f32, 1>::isotropic(input(0), input(1), input(2), 16, input(3));
    params.weighting = if input(4) > 0.5 {
        Weighting::Total
    } else {
        Weighting::CostToGo
    };
    params.u_min = SVector::<f32, 1>::new(-input(5));
    params.u_max = SVector::<f32, 1>::new(input(6));
    params.seed = input(7).to_bits() as u64;

    match Mppi::<f32, 4, 1, N>::new(params) {
        Err(e) => {
            let _ = write!(Discard, "{e}");
        }
        Ok(mut ctrl) => {
            let x0 = SVector::<f32, 4>::from_fn(|r, _| input(8 + r));
            let mut engine = ReferenceEngine::<_, _, f32, 1, N>::new(CartPole, SwingUp);
            let Ok(out) = ctrl.step(&mut engine, &x0, input(12));
            {
                sink(out.control[0] + out.status.min_cost + out.status.effective_samples);
                #[cfg(feature = "defmt")]
                defmt::info!("{}", out.status);
            }
            let _ = ctrl.improve(&mut engine, &x0, 0.0);
            let _ = ctrl.set_nu(input(13));
            let t = ctrl.begin();
            let mut buf = RolloutBuffers::<f32, 1, N>::default();
            for k in 0..t.rollouts {
                let total = simulate(
                    &CartPole,
                    &SwingUp,
                    ctrl.config(),
                    &x0,
                    0.0,
                    ctrl.plan(),
                    t.iteration,
                    k,
                    &mut buf,
                );
                if let Err(e) = ctrl.feed_total(t.iteration, k, total) {
                    let _ = write!(Discard, "{e}");
                }
                let _ = ctrl.feed_cost_to_go(t.iteration, k, &buf.cost_to_go);
            }
            let mut seen = FeedSet::<1>::new();
            for k in 0..t.rollouts {
                if let Err(e) =
                    ctrl.feed_total_once(&mut seen, t.iteration, k % 3, input(k as usize))
                {
                    let _ = write!(Discard, "{e}");
                }
                let _ = ctrl.feed_cost_to_go_once(&mut seen, t.iteration, k, &[input(1); N]);
            }
            sink(seen.duplicates() as f32);
            link_api(&ctrl);
            let st = ctrl.finish();
            sink(st.min_cost + ctrl.pending_status().min_cost);
            sink(ctrl.advance()[0]);
            ctrl.set_plan(Plan::filled(SVector::<f32, 1>::new(input(14))));
            let mut flat = [0.0f32; 3];
            sink(ctrl.plan().write_flat(&mut flat) as f32 + flat[2]);
            if let Some(u) = ctrl.plan().get(input(15) as usize) {
                sink(u[0]);
            }
            let cfg = *ctrl.config();
            let mut acc = Accumulator::<f32, 1, N>::for_config(&cfg);
            let mut s = PerturbationStream::new(&cfg, 3, 4);
            acc.add_total(input(0), ctrl.plan().iter().map(|u| s.next_clamped(u)));
            acc.add_cost_to_go(&[input(1); N], core::iter::repeat_n(s.next_raw(), N));
            let mut plan = *ctrl.plan();
            sink(acc.apply(&mut plan, &cfg).effective_samples);
            sink(
                acc.mean_perturbation(input(2) as usize)
                    .map_or(0.0, |v| v[0]),
            );
            let mut step =
                RolloutEngine::<f32, 4, 1, N>::improve(&mut engine, &cfg, &x0, 0.0, &mut plan, 9);
            if let Ok(st) = step.as_mut() {
                sink(st.min_cost);
            }
        }
    }

    // Likelihood terms: special case and Theorem 1 on opaque matrices.
    let u = SVector::<f32, 2>::new(input(0), input(1));
    let du = SVector::<f32, 2>::new(input(2), input(3));
    let m = SMatrix::<f32, 2, 2>::new(input(4), input(5), input(6), input(7));
    sink(control_terms(&u, &du, &m, exploration_coeff(input(8))));
    match ImportanceTerms::new(&m, &(m * input(9))) {
        Ok(t) => sink(
            t.log_ratio(&u, &du, input(10))
                + t.q(&u, &du)
                + t.running_cost(&u, &du, 0.1, 0.2)
                + t.log_det_a(),
        ),
        Err(e) => {
            let _ = write!(Discard, "{e}");
        }
    }
    if let Ok(g) = substitution_matrix(&m, &m) {
        sink(general_update(&g, &m, &u, &du)[0]);
    }
    sink(path_integral_sigma(input(11), &m, &m)[(1, 1)]);
    let xa = SVector::<f32, 4>::from_fn(|r, _| input(r));
    let xb = SVector::<f32, 4>::from_fn(|r, _| input(r + 4));
    match innovation::<f32, CartPole, 4, 1, 2>(
        &CartPole,
        &xa,
        &xb,
        &SVector::<f32, 1>::new(input(3)),
        0.0,
        input(12),
    ) {
        Ok((z, mu)) => sink(z[0] + mu[1]),
        Err(e) => {
            let _ = write!(Discard, "{e}");
        }
    }
    match lambda_from_control_weight(&m, &m) {
        Ok(l) => sink(l),
        Err(e) => {
            let _ = write!(Discard, "{e}");
        }
    }
    if let Some(b) = block_diagonal::<f32, 2, 2, 4>(&[m, m]) {
        sink(b[(3, 3)]);
    }
    if let Some(v) = agent_block::<f32, 4, 2>(&xa, input(13) as usize) {
        sink(v[1]);
    }

    // Noise and the update helpers.
    let mut ns = NormalStream::<f32>::new(1, 2, input(14).to_bits());
    sink(ns.next_normal() + ns.next_vector::<3>()[2]);
    sink(rand_core::Rng::next_u32(&mut rollout_rng(5, 6, 7)) as f32);
    let costs = [input(0), input(1), input(2), input(3)];
    let mut w = [0.0f32; 4];
    sink(softmin_weights(&costs, input(4), &mut w) as f32 + w[3]);
    let mut k = KahanSum::new(input(5));
    k.add(input(6));
    sink(k.value());

    loop {
        core::hint::spin_loop();
    }
}
