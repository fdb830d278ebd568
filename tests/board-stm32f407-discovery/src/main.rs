//! The local cart-pole MPPI controller on an STM32F4-Discovery (STM32F407VG at 168 MHz): the
//! QEMU local scenario (`mppi_firmware::scenario`: `mppi-sim`'s no_std Sec. VI.A cart-pole,
//! K = 64, N = 50, seed 1) against the plant simulated on the MCU, each iteration timed with the
//! DWT cycle counter and logged over defmt on RTT. Then the QEMU bench's iterations (K = 64 and
//! K = 256, its three mid-swing states), so the board's cycles divide by the bench's instruction
//! counts into this loop's cycles per instruction.
//!
//! `cargo run --release` flashes and runs it through the on-board ST-LINK (probe-rs); nothing to
//! wire. See docs/embedded.md, "A real board".
#![no_std]
#![no_main]
#![deny(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::indexing_slicing
)]

mod clock;
mod rtt;

use cortex_m::peripheral::DWT;
use cortex_m_rt::{ExceptionFrame, entry, exception};
use mppi_core::ReferenceEngine;
use mppi_core::nalgebra::SVector;
use mppi_firmware::scenario::{
    self, CartPoleMppi, DT, HORIZON, SwingUpMonitor, angle_from_upright,
};
use stm32f4xx_hal::gpio::{ErasedPin, GpioExt, Output};
use stm32f4xx_hal::pac;

/// The core clock in MHz.
const SYSCLK_MHZ: u32 = clock::SYSCLK_HZ / 1_000_000;
/// The QEMU local scenario's rollout count.
const K_LOCAL: usize = 64;
/// The iterations of the bench's `BENCH local K=.. iters=3` lines.
const BENCH_ITERS: u32 = 3;
/// The scenario's period budget in cycles (20 ms at 168 MHz).
const PERIOD_CYCLES: u32 = SYSCLK_MHZ * 20_000;

#[entry]
fn main() -> ! {
    let (Some(mut dp), Some(mut cp)) = (pac::Peripherals::take(), cortex_m::Peripherals::take())
    else {
        halt();
    };
    clock::init_168mhz(&dp.RCC, &dp.FLASH);
    cp.DCB.enable_trace();
    cp.DWT.enable_cycle_counter();
    // The Discovery's LEDs: green toggles every iteration (a scope on PD12 sees the period),
    // blue lights when the pole is up, orange at the end, red on a failure.
    let gpiod = dp.GPIOD.split(&mut dp.RCC);
    let mut leds = Leds {
        green: gpiod.pd12.into_push_pull_output().erase(),
        orange: gpiod.pd13.into_push_pull_output().erase(),
        red: gpiod.pd14.into_push_pull_output().erase(),
        blue: gpiod.pd15.into_push_pull_output().erase(),
    };
    defmt::info!("board: STM32F407VG sysclk={=u32} Hz", clock::SYSCLK_HZ);

    let ok = run_local(K_LOCAL, 1, 500, &mut leds);
    time_iterations(64, BENCH_ITERS);
    time_iterations(256, BENCH_ITERS);
    defmt::info!("board done");
    if ok {
        leds.orange.set_high();
    } else {
        leds.red.set_high();
    }
    halt()
}

/// The Discovery's four user LEDs (PD12..PD15).
struct Leds {
    green: ErasedPin<Output>,
    orange: ErasedPin<Output>,
    red: ErasedPin<Output>,
    blue: ErasedPin<Output>,
}

/// Cycles to microseconds at the configured clock.
fn micros(cycles: u64) -> u64 {
    cycles / u64::from(SYSCLK_MHZ)
}

/// The QEMU local scenario: swing-up with `k` rollouts, every iteration timed. Whether it passed.
fn run_local(k: usize, seed: u64, max_steps: u32, leds: &mut Leds) -> bool {
    let Ok(mut mppi) = CartPoleMppi::new(scenario::params(k, seed)) else {
        defmt::error!("invalid parameters");
        return false;
    };
    let mut engine =
        ReferenceEngine::<_, _, f32, 1, HORIZON>::new(scenario::model(), scenario::cost());
    defmt::info!(
        "local: K={=usize} N={=usize} dt={=f32} controller RAM {=usize} B",
        k,
        HORIZON,
        DT,
        core::mem::size_of::<CartPoleMppi>() + core::mem::size_of_val(&engine)
    );
    let mut x = scenario::start();
    let mut mon = SwingUpMonitor::default();
    let (mut sum, mut max, mut over) = (0u64, 0u32, 0u32);
    let mut step = 0u32;
    while step < max_steps && !mon.passed() {
        let t = step as f32 * DT;
        let t0 = DWT::cycle_count();
        let Ok(out) = mppi.step(&mut engine, &x, t);
        // Wrapping difference: correct for iterations under 2^32 cycles (25 s).
        let cycles = DWT::cycle_count().wrapping_sub(t0);
        sum += u64::from(cycles);
        max = max.max(cycles);
        over += u32::from(cycles > PERIOD_CYCLES);
        x = scenario::plant_step(&x, out.control.x, t);
        mon.record(&x);
        leds.green.toggle();
        if mon.upright_since.is_some() {
            leds.blue.set_high();
        } else {
            leds.blue.set_low();
        }
        if step.is_multiple_of(25) {
            defmt::info!(
                "step {=u32} theta={=f32} from_up={=f32} u={=f32} cycles={=u32} us={=u64}",
                step,
                x.y,
                angle_from_upright(x.y),
                out.control.x,
                cycles,
                micros(u64::from(cycles))
            );
        }
        step += 1;
    }
    let mean = sum / u64::from(step.max(1));
    defmt::info!(
        "local done: K={=usize} steps={=u32} cycles/iter mean={=u64} max={=u32} us/iter mean={=u64} max={=u64} over 20 ms: {=u32}",
        k,
        step,
        mean,
        max,
        micros(mean),
        micros(u64::from(max)),
        over
    );
    match mon.swung_up_at {
        Some(at) if mon.passed() => {
            defmt::info!(
                "SWINGUP OK: up since step {=u32} (t={=f32} s), held {=u32} steps",
                at,
                at as f32 * DT,
                mon.held()
            );
            true
        }
        _ => {
            defmt::error!("SWINGUP FAILED after {=u32} steps", step);
            false
        }
    }
}

/// The bench's local figure (tests/firmware/src/bin/bench.rs): `iters` iterations with `k`
/// rollouts, seed 3, iteration `i` from the mid-swing state `(0.1 i, 1 + 0.5 i, 0.2, -0.5)`.
fn time_iterations(k: usize, iters: u32) {
    let Ok(mut mppi) = CartPoleMppi::new(scenario::params(k, 3)) else {
        defmt::error!("invalid parameters");
        return;
    };
    let mut engine =
        ReferenceEngine::<_, _, f32, 1, HORIZON>::new(scenario::model(), scenario::cost());
    let (mut sum, mut max) = (0u64, 0u32);
    for i in 0..iters {
        let x = SVector::<f32, 4>::new(0.1 * i as f32, 1.0 + 0.5 * i as f32, 0.2, -0.5);
        let t0 = DWT::cycle_count();
        let Ok(_) = mppi.step(&mut engine, &x, i as f32 * DT);
        let cycles = DWT::cycle_count().wrapping_sub(t0);
        sum += u64::from(cycles);
        max = max.max(cycles);
    }
    let mean = sum / u64::from(iters.max(1));
    defmt::info!(
        "timing: K={=usize} N={=usize} iters={=u32} cycles/iter mean={=u64} max={=u32} us/iter mean={=u64}",
        k,
        HORIZON,
        iters,
        mean,
        max,
        micros(mean)
    );
}

/// Stops here: `probe-rs run` ends when the core halts at the breakpoint.
fn halt() -> ! {
    loop {
        cortex_m::asm::bkpt();
    }
}

#[exception]
unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
    defmt::error!("HardFault at pc={=u32:#x}", frame.pc());
    halt()
}

#[cfg(not(feature = "no-panic"))]
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    defmt::error!("panic");
    halt()
}

#[cfg(feature = "no-panic")]
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    unsafe extern "C" {
        /// Deliberately undefined: referencing it fails the link when a panic is reachable.
        fn mppi_board_panic_is_reachable() -> !;
    }
    // SAFETY: never runs; the link fails if this is reachable.
    unsafe { mppi_board_panic_is_reachable() }
}
