//! Scenario 2: the firmware keeps the plan, a host does the rollouts over UART0.
//! Command line (QEMU `-append`): `k=<rollouts> mode=all|top n=<top count> steps=<max>
//! min_steps=<run at least> timeout_ms=<answer deadline> seed=<u64> session=<boot nonce>
//! [key=<64 hex digits>]`. With `key`, every frame carries a MAC tag (see docs/embedded.md on
//! key handling: a real board reads its key from protected storage, never from a command line).
#![cfg_attr(target_os = "none", no_std, no_main)]

// The image only exists for the MCU target; on a host (where `cargo build --workspace` sees this
// crate as a path dependency of `tests`) the binary is a stub that says so.
#[cfg(target_os = "none")]
mod mcu {
    use mppi_core::link::ResponseMode;
    use mppi_firmware::board::{self, SysTickClock, Uart};
    use mppi_firmware::client::{self, ClientConfig, OffloadClient, Outcome};
    use mppi_firmware::scenario::{self, CartPoleMppi, DT, SwingUpMonitor, angle_from_upright};

    /// The cost store: up to 1024 rollouts (4 KiB).
    const KMAX: usize = 1024;

    #[cortex_m_rt::entry]
    fn main() -> ! {
        // In .bss (cortex-m-rt hands `static mut`s of the entry function out as `&'static mut`).
        static mut CLIENT: OffloadClient<KMAX> =
            OffloadClient::empty(ClientConfig::new(ResponseMode::AllCosts, 0, 0.0));
        board::init();
        let args = board::Args::read();
        let k = args.num("k", 1024) as usize;
        let max_steps = args.num("steps", 500) as u32;
        let min_steps = args.num("min_steps", 0) as u32;
        let timeout = board::ms(args.num("timeout_ms", 200));
        let mode = match args.get("mode") {
            Some("top") => ResponseMode::TopN(args.num("n", 32) as u16),
            _ => ResponseMode::AllCosts,
        };
        let Ok(mut mppi) = CartPoleMppi::new(scenario::params(k, args.num("seed", 1))) else {
            defmt::error!("invalid parameters");
            board::exit(false);
        };
        let key = match args.get("key") {
            None => None,
            Some(hex) => match client::parse_key(hex) {
                Some(k) => Some(k),
                None => {
                    defmt::error!("key= needs 64 hex digits");
                    board::exit(false);
                }
            },
        };
        let config = ClientConfig {
            // QEMU has no entropy source: CI passes a fresh nonce per boot.
            session: args.num("session", 1) as u32,
            model: scenario::model_id(),
            key,
            ..ClientConfig::new(mode, timeout, 1e-3)
        };
        let client: &'static mut OffloadClient<KMAX> = CLIENT;
        if client.configure(config, &mppi).is_err() {
            defmt::error!("the client cannot serve this controller");
            board::exit(false);
        }
        let mut uart = Uart::uart0();
        let mut clock = SysTickClock;
        defmt::info!(
            "offload: K={=usize} mode={=str} timeout={=u64} ticks; RAM: controller {=usize} B, client {=usize} B",
            k,
            if matches!(mode, ResponseMode::AllCosts) {
                "all"
            } else {
                "top"
            },
            timeout,
            core::mem::size_of::<CartPoleMppi>(),
            core::mem::size_of::<OffloadClient<KMAX>>()
        );
        let mut x = scenario::start();
        let mut mon = SwingUpMonitor::default();
        let mut step = 0u32;
        let (mut fed_max, mut missing_max) = (0u32, 0.0f32);
        let (mut wait_sum, mut wait_max) = (0u64, 0u64);
        while step < max_steps && !(mon.passed() && step >= min_steps) {
            let t = step as f32 * DT;
            let t_start = board::ticks();
            let outcome = client.iterate(&mut mppi, &x, t, &mut uart, &mut clock);
            let took = board::ticks() - t_start;
            wait_sum += took;
            wait_max = wait_max.max(took);
            match outcome {
                Ok(Outcome::Updated {
                    fed, missing_mass, ..
                }) => {
                    fed_max = fed_max.max(fed);
                    missing_max = missing_max.max(missing_mass);
                }
                Ok(Outcome::Refused { code, detail }) => {
                    defmt::warn!(
                        "step {=u32}: the host refused the request (code {=u8}, {=u64}), executing the shifted plan",
                        step,
                        code.as_u8(),
                        detail
                    );
                }
                Ok(Outcome::TimedOut) => {
                    defmt::warn!(
                        "step {=u32}: no answer in time, executing the shifted plan",
                        step
                    );
                }
                Err(_) => {
                    defmt::error!("request could not be built");
                    board::exit(false);
                }
            }
            let u = mppi.advance();
            x = scenario::plant_step(&x, u[0], t);
            mon.record(&x);
            if step.is_multiple_of(25) {
                let s = client.stats();
                defmt::info!(
                    "step {=u32} p={=f32} from_up={=f32} u={=f32} updates={=u32} timeouts={=u32}",
                    step,
                    x[0],
                    angle_from_upright(x[1]),
                    u[0],
                    s.updates,
                    s.timeouts
                );
            }
            step += 1;
        }
        let s = *client.stats();
        defmt::info!(
            "LINK requests={=u32} updates={=u32} bad_crc={=u32} bad_frames={=u32} stale={=u32} timeouts={=u32} refused={=u32} skipped_bytes={=u32} keyed={=bool}",
            s.requests,
            s.updates,
            s.bad_crc,
            s.bad_frames,
            s.stale,
            s.timeouts,
            s.refused,
            client.skipped_bytes(),
            key.is_some()
        );
        defmt::info!(
            "offload done: steps={=u32} round trip ticks mean={=u64} max={=u64} fed_max={=u32} missing_mass_max={=f32} stack_peak={=usize} B",
            step,
            wait_sum / u64::from(step.max(1)),
            wait_max,
            fed_max,
            missing_max,
            board::stack_peak()
        );
        if mon.passed() {
            defmt::info!(
                "SWINGUP OK: up since step {=u32}, held {=u32} steps",
                mon.upright_since.unwrap_or(0),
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
