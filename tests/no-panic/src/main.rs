//! Link-time proof that no panic is reachable from mppi-core's public API.
//!
//! Every public entry point is called with inputs the optimiser cannot see (volatile reads), and
//! the panic handler calls a function that does not exist: if any panic path survives
//! optimisation, the link fails with `undefined symbol: mppi_core_panic_is_reachable`.
//! Build: `cargo build --release` in this directory (target thumbv7em-none-eabihf).
//!
//! The generic API is instantiated for `f32` and `f64`, `NU = 1..=4` and horizons
//! `N = 1, 8, 50` ([`scalar`]); the link (an `f32` protocol) for every `NU` and `N` too.
#![no_std]
#![no_main]

use core::fmt::Write;
use core::panic::PanicInfo;
use core::ptr::read_volatile;

use cortex_m_rt::entry;
use mppi_core::engine::{StoredCosts, update_from_costs};
use mppi_core::fastmath;
use mppi_core::likelihood::{control_terms, exploration_coeff};
use mppi_core::noise::{
    NormalStream, PerturbationStream, SeededNormals, box_muller, iteration_base, rollout_rng,
    rollout_state, splitmix64,
};
use mppi_core::params::lambda_from_control_weight;
use mppi_core::rollout::{KahanSum, RolloutBuffers, simulate, simulate_with};
use mppi_core::team::{agent_block, block_diagonal};
use mppi_core::theorem1::{
    ImportanceTerms, general_update, innovation, path_integral_sigma, substitution_matrix,
};
use mppi_core::update::{
    Accumulator, EssTarget, LogSumExp, Reduced, Temperature, UpdateStatus, Weights,
    effective_samples_at, fit_temperature, softmin_weights, weight_cutoff,
};
use mppi_core::{
    Cost, Dynamics, FeedSet, Mppi, MppiParams, NoiseSource, NoiseTensor, Plan, Real,
    ReferenceEngine, RolloutEngine, Sampler, SeededNoise, Weighting,
};
use nalgebra::{SMatrix, SVector};

mod link_api;
use link_api::link_api;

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

/// An opaque input in the scalar under test.
fn real<T: Real>(i: usize) -> T {
    T::c(f64::from(input(i)))
}

/// Sinks any scalar (`f64` is narrowed: the value only has to be observable).
fn sink_t<T: Real>(v: T) {
    sink(v.to_f64() as f32);
}

/// Writes an error's `Display` (every error type's formatting is on the proof too).
fn show(e: impl core::fmt::Display) {
    let _ = write!(Discard, "{e}");
}

struct Discard;
impl Write for Discard {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        sink(s.len() as f32);
        Ok(())
    }
}

/// A cart-pole-like plant with `NU` inputs on its two actuated states, through
/// `Real::fast_sin_cos` (`fastmath::sincos` in `f32`, nalgebra's `sin_cos` in `f64`).
struct Plant<const NU: usize>;
impl<T: Real, const NU: usize> Dynamics<T, 4, NU> for Plant<NU> {
    const ACTUATED_START: usize = 2;
    fn drift(&self, x: &SVector<T, 4>, _t: T) -> SVector<T, 4> {
        let (th, pd, thd) = (x[1], x[2], x[3]);
        let (s, c) = th.fast_sin_cos();
        let acc = -T::c(10.0) * pd;
        SVector::<T, 4>::new(pd, thd, acc, -(acc * c + T::c(9.81) * s) / T::c(0.25))
    }
    fn control_matrix(&self, x: &SVector<T, 4>, _t: T) -> SMatrix<T, 4, NU> {
        let (_, c) = x[1].fast_sin_cos();
        SMatrix::<T, 4, NU>::from_fn(|r, j| match r {
            2 => T::c(10.0) / T::of_usize(j + 1),
            3 => -T::c(40.0) * c / T::of_usize(j + 1),
            _ => T::zero(),
        })
    }
}
struct SwingUp;
impl<T: Real> Cost<T, 4> for SwingUp {
    fn running(&self, x: &SVector<T, 4>, _step: usize) -> T {
        let (_, c) = x[1].fast_sin_cos();
        let c = T::one() + c;
        x[0] * x[0] + T::c(500.0) * c * c + x[2] * x[2] + x[3] * x[3]
    }
    fn terminal(&self, x: &SVector<T, 4>) -> T {
        x.norm_squared()
    }
    fn terminated(&self, x: &SVector<T, 4>) -> bool {
        x[0].abs() > T::c(10.0)
    }
}

/// Normals for a caller's tensor: two rollouts of the largest `N * NU` proven (50 * 4).
const TENSOR: usize = 2 * 50 * 4;

/// Every generic entry point of the core for one `(T, NU, N)`.
fn scalar<T: Real, const NU: usize, const N: usize>() {
    // Parameters and their validation, with opaque values everywhere.
    let mut params =
        MppiParams::<T, NU>::isotropic(real(0), real(1), real(2), usize::from(byte(0)), real(3));
    params.weighting = if input(4) > 0.5 {
        Weighting::Total
    } else {
        Weighting::CostToGo
    };
    params.u_min = SVector::<T, NU>::from_fn(|r, _| -real::<T>(5 + r));
    params.u_max = SVector::<T, NU>::from_fn(|r, _| real::<T>(6 + r));
    params.u_init = SVector::<T, NU>::from_fn(|r, _| real::<T>(9 + r));
    params.noise_cov = SMatrix::<T, NU, NU>::from_fn(|r, c| real::<T>(r * 4 + c));
    params.seed = input(7).to_bits().into();
    match params.validate(N) {
        Ok(cfg) => {
            sink_t(cfg.sample_scale() + cfg.exploration_coeff() + cfg.control_weight()[(0, 0)]);
            sink_t(cfg.clamp(&params.u_init)[0] + cfg.noise_cov_inv()[(0, 0)]);
            sink(cfg.horizon() as f32 + cfg.rollouts() as f32);
        }
        Err(e) => show(e),
    }
    match lambda_from_control_weight(&params.noise_cov, &params.noise_cov) {
        Ok(l) => sink_t(l),
        Err(e) => show(e),
    }

    let x0 = SVector::<T, 4>::from_fn(|r, _| real(8 + r));
    let mut ctrl = match Mppi::<T, 4, NU, N>::new(params) {
        Ok(c) => c,
        Err(e) => return show(e),
    };

    // The full step and improve, with seeded noise and with a caller's tensor.
    let mut engine = ReferenceEngine::<_, _, T, NU, N>::new(Plant::<NU>, SwingUp);
    let Ok(out) = ctrl.step(&mut engine, &x0, real(12));
    sink_t(out.control[0] + out.status.min_cost + out.status.effective_samples);
    #[cfg(feature = "defmt")]
    defmt::info!("{}", out.status.rollouts);
    let _ = ctrl.improve(&mut engine, &x0, T::zero());
    sink_t(engine.cost().running(&x0, 0) + engine.dynamics().drift(&x0, T::zero())[3]);
    let _ = engine.cost_mut();

    let data = [real::<T>(13); TENSOR];
    let len = usize::from(byte(1)).min(TENSOR);
    let tensor = NoiseTensor::<T, NU, N>::new(data.get(..len).unwrap_or(&[]));
    match tensor {
        Ok(tensor) => {
            sink(tensor.rollouts() as f32);
            let mut with =
                ReferenceEngine::<_, _, T, NU, N, _>::with_noise(Plant::<NU>, SwingUp, tensor);
            match ctrl.step(&mut with, &x0, T::zero()) {
                Ok(o) => sink_t(o.control[0]),
                Err(e) => show(e),
            }
            match ctrl.improve(&mut with, &x0, T::zero()) {
                Ok(s) => sink_t(s.min_cost),
                Err(e) => show(e),
            }
            if let Ok(mut normals) = tensor.normals(1, 2, u32::from(byte(2))) {
                sink_t(normals.next().map_or(T::zero(), |v| v[0]));
            }
            split_api(&mut ctrl, &x0, Some(&tensor));
        }
        Err(e) => {
            show(e);
            split_api::<T, NoiseTensor<'_, T, NU, N>, NU, N>(&mut ctrl, &x0, None);
        }
    }

    // Plan operations.
    ctrl.set_plan(Plan::filled(SVector::<T, NU>::from_fn(|r, _| real(14 + r))));
    let mut plan = Plan::<T, NU, N>::from_steps(*ctrl.plan().steps());
    if let Some(u) = plan.steps_mut().first_mut() {
        *u = SVector::<T, NU>::from_fn(|r, _| real(r));
    }
    for u in plan.iter_mut() {
        u[0] += real::<T>(2);
    }
    let mut flat = [T::zero(); 3];
    sink(plan.write_flat(&mut flat) as f32);
    sink_t(flat[2] + plan.first().map_or(T::zero(), |u| u[0]));
    sink_t(plan.get(usize::from(byte(3))).map_or(T::zero(), |u| u[0]));
    sink_t(plan.shift(SVector::<T, NU>::from_fn(|r, _| real(r)))[0]);
    sink_t((&plan).into_iter().fold(T::zero(), |a, u| a + u[0]));
    ctrl.set_plan(plan);
    sink(ctrl.iteration() as f32);

    // The accumulator and the update, directly.
    let cfg = *ctrl.config();
    let mut acc = Accumulator::<T, NU, N>::for_config(&cfg);
    let mut other = Accumulator::<T, NU, N>::new(cfg.params().weighting, real(1));
    let mut s = PerturbationStream::new(&cfg, 3, 4);
    acc.add_total(real(0), ctrl.plan().iter().map(|u| s.next_clamped(u)));
    let costs = [real::<T>(1); N];
    acc.add_cost_to_go(&costs, core::iter::repeat_n(s.next_raw(), N));
    let mut s2 = PerturbationStream::from_normals(&cfg, SeededNormals::new(1, 2, 3));
    other.add_cost_to_go(&costs, core::iter::from_fn(|| Some(s2.next_raw())));
    sink(u8::from(acc.merge(&other)).into());
    sink(u8::from(acc.weighting() == Weighting::Total).into());
    let mut plan = *ctrl.plan();
    sink_t(acc.apply(&mut plan, &cfg).effective_samples + acc.status().min_cost);
    sink_t(
        acc.mean_perturbation(usize::from(byte(4)))
            .map_or(T::zero(), |v| v[0]),
    );
    acc.reset();
    let st = UpdateStatus::<T>::degenerate(u32::from(byte(5)), u32::from(byte(6)));
    sink_t(st.min_cost);
    let mut step =
        RolloutEngine::<T, 4, NU, N>::improve(&mut engine, &cfg, &x0, T::zero(), &mut plan, 9);
    if let Ok(st) = step.as_mut() {
        sink_t(st.min_cost);
    }
    let costs = [real::<T>(0), real(1), real(2), real(3)];
    let mut w = [T::zero(); 4];
    sink(softmin_weights(&costs, real(4), &mut w) as f32);
    sink_t(w[3]);

    // The one weighting: its formula, the lane API and the sampler.
    let weights = Weights::new(real::<T>(5));
    sink_t(weights.relative(real(6), real(7)) + weights.exponent(real(8), real(9)));
    sink(u8::from(weights.accepts(real(10)) && weights.is_usable()).into());
    sink_t(weight_cutoff::<T>() + weights.cutoff() + weights.inv_lambda());
    let slot = LogSumExp::from_sums(real(11), real(12), real(13));
    sink_t(slot.effective_samples() + slot.min() + slot.sum() + slot.sum_sq());
    let mut reduced = Reduced::<T, NU, N>::empty();
    reduced.total = slot;
    reduced.rollouts = u32::from(byte(7));
    acc.add_reduced(&reduced);
    sink_t(acc.status().effective_samples + acc.weights().cutoff());
    let mut totals = [T::zero(); 3];
    if Sampler::<T, 4, NU, N>::sample_totals(
        &mut engine,
        &cfg,
        &x0,
        T::zero(),
        &plan,
        9,
        u32::from(byte(8)),
        &mut totals,
    )
    .is_ok()
    {
        sink_t(totals[2]);
    }

    // The weights' own temperature: the fit, the adaptive reference engine, the stored-cost
    // update and the split API's temper.
    let spread = [real::<T>(1), real(2), real(3), real(9)];
    if let Some(fit) = fit_temperature(&spread, real(2)) {
        sink_t(fit.temperature + fit.effective_samples);
    }
    sink_t(effective_samples_at(
        spread.iter().copied(),
        real(1),
        real(3),
    ));
    let mut tp = *cfg.params();
    tp.temperature = Temperature::Adaptive(EssTarget::Fraction(T::c(0.5)));
    if let Ok(tcfg) = tp.validate(N) {
        sink_t(tcfg.weight_temperature() + tcfg.ess_target().unwrap_or(T::zero()));
        let mut tplan = *ctrl.plan();
        let Ok(st) = RolloutEngine::<T, 4, NU, N>::improve(
            &mut engine,
            &tcfg,
            &x0,
            T::zero(),
            &mut tplan,
            2,
        );
        sink_t(st.temperature);
        let Ok(st) = update_from_costs(
            &tcfg,
            &SeededNoise,
            &mut tplan,
            2,
            StoredCosts::<T, N>::Totals(&spread),
            real(2),
        );
        sink_t(st.temperature);
        if let Ok(mut tctrl) = Mppi::<T, 4, NU, N>::new(tp) {
            tctrl.begin();
            if let Ok(Some(fit)) = tctrl.temper(&spread) {
                sink_t(fit.temperature);
            }
            let Ok(st) = tctrl.improve_pass(&mut engine, &x0, T::zero(), u16::from(byte(10)));
            sink_t(st.effective_samples);
        }
    }

    // Rollouts, with seeded noise and with a caller's normals.
    let mut buf = RolloutBuffers::<T, NU, N>::default();
    let total = simulate(
        &Plant::<NU>,
        &SwingUp,
        &cfg,
        &x0,
        T::zero(),
        ctrl.plan(),
        1,
        2,
        &mut buf,
    );
    sink_t(total + buf.cost_to_go[0] + buf.perturbations[0][0]);
    let Ok(t) = simulate_with(
        &Plant::<NU>,
        &SwingUp,
        &cfg,
        &SeededNoise,
        &x0,
        T::zero(),
        ctrl.plan(),
        1,
        u32::from(byte(7)),
        &mut buf,
    );
    sink_t(t);
    if let Ok(tensor) = NoiseTensor::<T, NU, N>::new(data.get(..len).unwrap_or(&[])) {
        match simulate_with(
            &Plant::<NU>,
            &SwingUp,
            &cfg,
            &tensor,
            &x0,
            T::zero(),
            ctrl.plan(),
            1,
            u32::from(byte(8)),
            &mut buf,
        ) {
            Ok(t) => sink_t(t),
            Err(e) => show(e),
        }
    }

    // Likelihood terms and Theorem 1 on opaque matrices.
    let u = SVector::<T, NU>::from_fn(|r, _| real(r));
    let du = SVector::<T, NU>::from_fn(|r, _| real(r + 4));
    let r_m = SMatrix::<T, NU, NU>::from_fn(|r, c| real(r + 4 * c));
    sink_t(control_terms(&u, &du, &r_m, exploration_coeff(real(8))));
    let m = SMatrix::<T, 2, 2>::new(real(4), real(5), real(6), real(7));
    let z = SVector::<T, 2>::new(real(0), real(1));
    let mu = SVector::<T, 2>::new(real(2), real(3));
    match ImportanceTerms::new(&m, &(m * real::<T>(9))) {
        Ok(t) => sink_t(
            t.log_ratio(&z, &mu, real(10))
                + t.q(&z, &mu)
                + t.running_cost(&z, &mu, real(1), real(2))
                + t.log_det_a()
                + t.sigma_inv()[(0, 0)]
                + t.lambda_inv()[(1, 1)]
                + t.gamma_inv()[(0, 1)],
        ),
        Err(e) => show(e),
    }
    let g_c = SMatrix::<T, 2, NU>::from_fn(|r, c| real(r + 2 * c));
    match substitution_matrix(&g_c, &r_m) {
        Ok(g) => sink_t(general_update(&g, &g_c, &u, &z)[0]),
        Err(e) => show(e),
    }
    sink_t(path_integral_sigma(real(11), &g_c, &r_m)[(1, 1)]);
    let xb = SVector::<T, 4>::from_fn(|r, _| real(r + 4));
    match innovation::<T, Plant<NU>, 4, NU, 2>(&Plant::<NU>, &x0, &xb, &u, T::zero(), real(12)) {
        Ok((z, mu)) => sink_t(z[0] + mu[1]),
        Err(e) => show(e),
    }

    // Team helpers: NU blocks of one control, and each agent's slice of the state.
    let blocks = [SMatrix::<T, 1, 1>::new(real(3)); NU];
    if let Some(b) = block_diagonal::<T, NU, 1, NU>(&blocks) {
        sink_t(b[(0, 0)]);
    }
    if let Some(b) = block_diagonal::<T, 2, 2, NU>(&[m, m]) {
        sink_t(b[(0, 0)]);
    }
    if let Some(v) = agent_block::<T, 4, NU>(&x0, usize::from(byte(9))) {
        sink_t(v[0]);
    }

    // Noise streams.
    let mut ns = NormalStream::<T>::new(1, 2, input(14).to_bits());
    sink_t(ns.next_normal() + ns.next_vector::<NU>()[0]);
    // The Box-Muller pair is the noise contract's `f32` for every `T` (docs/noise.md).
    let (a, b) = box_muller(u32::from(byte(10)), u32::from(byte(11)));
    sink(a + b);
    let mut k = KahanSum::new(real::<T>(5));
    k.add(real(6));
    sink_t(k.value());
}

/// The split API (begin, the feeds with seeded and caller's noise, the `_once` feeds,
/// finish, advance, set_nu), then the link over this controller's plan.
fn split_api<T: Real, S, const NU: usize, const N: usize>(
    ctrl: &mut Mppi<T, 4, NU, N>,
    x0: &SVector<T, 4>,
    tensor: Option<&S>,
) where
    S: NoiseSource<T, NU>,
    S::Error: Into<mppi_core::FeedError>,
{
    if let Err(e) = ctrl.set_nu(real(13)) {
        show(e);
    }
    let t = ctrl.begin();
    let mut buf = RolloutBuffers::<T, NU, N>::default();
    let k_max = t.rollouts.min(u32::from(byte(12)));
    for k in 0..k_max {
        let total = simulate(
            &Plant::<NU>,
            &SwingUp,
            ctrl.config(),
            x0,
            T::zero(),
            ctrl.plan(),
            t.iteration,
            k,
            &mut buf,
        );
        if let Err(e) = ctrl.feed_total(t.iteration, k, total) {
            show(e);
        }
        if let Err(e) = ctrl.feed_cost_to_go(t.iteration, k, &buf.cost_to_go) {
            show(e);
        }
        if let Some(s) = tensor {
            let _ = ctrl.feed_total_with(s, t.iteration, k, total);
            let _ = ctrl.feed_cost_to_go_with(s, t.iteration, k, &buf.cost_to_go);
        }
    }
    let mut seen = FeedSet::<2>::new();
    for k in 0..k_max {
        if let Err(e) = ctrl.feed_total_once(&mut seen, t.iteration, k % 3, real(k as usize)) {
            show(e);
        }
        let _ = ctrl.feed_cost_to_go_once(&mut seen, t.iteration, k, &[real(1); N]);
    }
    sink(seen.duplicates() as f32 + FeedSet::<2>::CAPACITY as f32);
    sink_t(ctrl.pending_status().min_cost);
    let st = ctrl.finish();
    sink_t(st.min_cost + st.effective_samples);
    sink_t(ctrl.advance()[0]);
}

/// `scalar` and `link_api` for one `NU` at every proven horizon.
fn horizons<T: Real, const NU: usize>(with_link: bool) {
    scalar::<T, NU, 1>();
    scalar::<T, NU, 8>();
    scalar::<T, NU, 50>();
    if with_link {
        link_api::<NU, 1>();
        link_api::<NU, 8>();
        link_api::<NU, 50>();
    }
}

/// Every `NU` from 1 to 4.
fn widths<T: Real>(with_link: bool) {
    horizons::<T, 1>(with_link);
    horizons::<T, 2>(with_link);
    horizons::<T, 3>(with_link);
    horizons::<T, 4>(with_link);
}

#[entry]
fn main() -> ! {
    widths::<f32>(true);
    widths::<f64>(false);

    // The f32-only elementary functions, and the non-generic noise helpers.
    let (s, c) = fastmath::sincos(input(0));
    sink(s + c + fastmath::cos(input(1)));
    sink(fastmath::exp(input(2)) + fastmath::ln(input(3)) + fastmath::ln_positive_normal(input(4)));
    sink(fastmath::sqrt(input(5)));
    let (s, c) = fastmath::quadrant(byte(3).into(), fastmath::sincos_reduced(input(6)));
    sink(s + c);
    sink(Real::fast_exp(input(7)) + Real::fast_ln(input(8)) + <f32 as Real>::of_f32(input(9)));
    let wide = f64::from(input(10));
    sink_t(Real::fast_exp(wide) + Real::fast_ln(wide) + <f64 as Real>::of_f32(input(11)));
    sink(splitmix64(byte(0).into()) as f32 + iteration_base(1, byte(1).into()) as f32);
    sink(rollout_state(1, 2, byte(2).into()) as f32);
    sink(rand_core::Rng::next_u32(&mut rollout_rng(5, 6, 7)) as f32);

    loop {
        core::hint::spin_loop();
    }
}
