//! Scenario 1: MPPI swing-up of the cart-pole entirely on the MCU (the plant is simulated here
//! too). Command line (QEMU `-append`): `k=<rollouts, 64..256> steps=<max steps> seed=<u64>`.
#![cfg_attr(target_os = "none", no_std, no_main)]

// The image only exists for the MCU target; on a host (where `cargo build --workspace` sees this
// crate as a path dependency of `tests`) the binary is a stub that says so.
#[cfg(target_os = "none")]
mod mcu {
    use mppi_core::ReferenceEngine;
    use mppi_firmware::board;
    use mppi_firmware::scenario::{
        self, CartPoleMppi, DT, HORIZON, SwingUpMonitor, angle_from_upright,
    };

    #[cortex_m_rt::entry]
    fn main() -> ! {
        board::init();
        let args = board::Args::read();
        let k = args.num("k", 128) as usize;
        let max_steps = args.num("steps", 500) as u32;
        let seed = args.num("seed", 1);
        let Ok(mut mppi) = CartPoleMppi::new(scenario::params(k, seed)) else {
            defmt::error!("invalid parameters");
            board::exit(false);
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
        let (mut sum, mut max) = (0u64, 0u64);
        let mut step = 0u32;
        while step < max_steps && !mon.passed() {
            let t = step as f32 * DT;
            let t0 = board::ticks();
            let Ok(out) = mppi.step(&mut engine, &x, t);
            let dt = board::ticks() - t0;
            sum += dt;
            max = max.max(dt);
            x = scenario::plant_step(&x, out.control[0], t);
            mon.record(&x);
            if step.is_multiple_of(25) {
                defmt::info!(
                    "step {=u32} p={=f32} theta={=f32} from_up={=f32} u={=f32} ess={=f32} ticks={=u64}",
                    step,
                    x[0],
                    x[1],
                    angle_from_upright(x[1]),
                    out.control[0],
                    out.status.effective_samples,
                    dt
                );
            }
            step += 1;
        }
        defmt::info!(
            "local done: K={=usize} steps={=u32} ticks/iter mean={=u64} max={=u64} stack_peak={=usize} B",
            k,
            step,
            sum / u64::from(step.max(1)),
            max,
            board::stack_peak()
        );
        if mon.passed() {
            defmt::info!(
                "SWINGUP OK: up since step {=u32} (t={=f32} s), held {=u32} steps",
                mon.swung_up_at.unwrap_or(0),
                mon.swung_up_at.unwrap_or(0) as f32 * DT,
                mon.held()
            );
            board::exit(true)
        } else {
            defmt::error!("SWINGUP FAILED after {=u32} steps", step);
            board::exit(false)
        }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("this image runs on thumbv7em-none-eabihf under QEMU: see scripts/firmware-ci.sh");
}
