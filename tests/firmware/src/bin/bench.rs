//! Instruction counts per control iteration, for `qemu -icount shift=0` (one instruction per
//! nanosecond of virtual time; SysTick at 25 MHz, so one tick is 40 instructions; a calibration
//! loop of exactly `2 n` instructions checks that).
//!
//! Cases: the local step (K = 64 and 256, N = 50), and the offloaded update for K = 1024, N = 50,
//! all costs (at the fixed temperature, and with an adaptive one that the firmware fits to the
//! K costs) and top-32: the answer frames are built here (unmeasured, as a host would), then the
//! measured part is what the firmware does with them: decode with CRC, weights, noise
//! regeneration, update. The request (encode, CRC) is measured apart.
#![cfg_attr(target_os = "none", no_std, no_main)]

// The image only exists for the MCU target; on a host (where `cargo build --workspace` sees this
// crate as a path dependency of `tests`) the binary is a stub that says so.
#[cfg(target_os = "none")]
mod mcu {
    use mppi_core::ReferenceEngine;
    use mppi_core::link::{self, CHUNK_COSTS, CostChunk, MAX_FRAME, Message, ResponseMode, TopN};
    use mppi_core::nalgebra::SVector;
    use mppi_core::rollout::{RolloutBuffers, simulate};
    use mppi_core::update::{EssTarget, Temperature};
    use mppi_firmware::board;
    use mppi_firmware::client::{ClientConfig, Link, OffloadClient, Outcome};
    use mppi_firmware::scenario::{self, CartPoleMppi, DT, HORIZON};

    const KMAX: usize = 1024;
    const TOP: usize = 32;

    struct NullLink;
    impl Link for NullLink {
        fn send(&mut self, _bytes: &[u8]) {}
        fn recv(&mut self) -> Option<u8> {
            None
        }
    }

    /// Ticks of exactly `2 n` instructions (`subs; bne` per iteration).
    #[allow(unsafe_code)]
    fn calibrate(n: u32) -> u64 {
        let t0 = board::ticks();
        // SAFETY: a register-only countdown loop.
        unsafe {
            core::arch::asm!("1:", "subs {0}, {0}, #1", "bne 1b", inout(reg) n => _, options(nomem, nostack));
        }
        board::ticks() - t0
    }

    /// A mid-swing state for iteration `i`.
    fn state(i: u32) -> SVector<f32, 4> {
        SVector::<f32, 4>::new(0.1 * i as f32, 1.0 + 0.5 * i as f32, 0.2, -0.5)
    }

    fn local(k: usize, iters: u32) {
        let Ok(mut mppi) = CartPoleMppi::new(scenario::params(k, 3)) else {
            board::exit(false)
        };
        let mut engine =
            ReferenceEngine::<_, _, f32, 1, HORIZON>::new(scenario::model(), scenario::cost());
        let (mut sum, mut max) = (0u64, 0u64);
        for i in 0..iters {
            let x = state(i);
            let t0 = board::ticks();
            let Ok(_) = mppi.step(&mut engine, &x, i as f32 * DT);
            let dt = board::ticks() - t0;
            sum += dt;
            max = max.max(dt);
        }
        defmt::info!(
            "BENCH local K={=usize} N={=usize} iters={=u32} ticks mean={=u64} max={=u64}",
            k,
            HORIZON,
            iters,
            sum / u64::from(iters),
            max
        );
    }

    fn offload(
        mode: ResponseMode,
        adaptive: bool,
        iters: u32,
        client: &mut OffloadClient<KMAX>,
        frames: &mut [u8; 8 * MAX_FRAME],
    ) {
        let k = 1024;
        let mut params = scenario::params(k, 3);
        if adaptive {
            // The main job's temperature: an effective sample size of 1% of K.
            params.temperature = Temperature::Adaptive(EssTarget::Fraction(0.01));
        }
        let Ok(mut mppi) = CartPoleMppi::new(params) else {
            board::exit(false)
        };
        let config = ClientConfig {
            model: scenario::model_id(),
            ..ClientConfig::new(mode, 0, 1e-3)
        };
        if client.configure(config, &mppi).is_err() {
            board::exit(false)
        }
        let mut costs = [0.0f32; KMAX];
        let mut buf = RolloutBuffers::<f32, 1, HORIZON>::default();
        let (mut req_sum, mut upd_sum, mut upd_max, mut fed_sum) = (0u64, 0u64, 0u64, 0u32);
        let mut missing_max = 0.0f32;
        for i in 0..iters {
            let x = state(i);
            let t0 = board::ticks();
            if client
                .send_request(&mut mppi, &x, 0.0, &mut NullLink)
                .is_err()
            {
                board::exit(false)
            }
            req_sum += board::ticks() - t0;
            // The host's part (unmeasured): costs of this plan version, then the answer frames.
            let it = mppi.iteration();
            for (kk, c) in costs.iter_mut().enumerate() {
                *c = simulate(
                    &scenario::model(),
                    &scenario::cost(),
                    mppi.config(),
                    &x,
                    0.0,
                    mppi.plan(),
                    it,
                    kk as u32,
                    &mut buf,
                );
            }
            let mut len = 0;
            let mut put = |m: &Message| {
                if let Ok(n) =
                    link::encode(0, client.seq(), m, frames.get_mut(len..).unwrap_or(&mut []))
                {
                    len += n;
                }
            };
            match mode {
                ResponseMode::AllCosts => {
                    for (j, chunk) in costs.chunks(CHUNK_COSTS).enumerate() {
                        if let Ok(c) =
                            CostChunk::new(it, k as u32, (j * CHUNK_COSTS) as u32, 0, chunk)
                        {
                            put(&Message::Costs(c));
                        }
                    }
                }
                ResponseMode::TopN(_) => {
                    let mut pairs = [(0u32, 0.0f32); TOP];
                    let sel = link::select_top(&costs, scenario::LAMBDA, &mut pairs);
                    if let Ok(t) =
                        TopN::new(it, k as u32, 0, sel.dropped_mass, sel.min_cost, &pairs)
                    {
                        put(&Message::Top(t));
                    }
                }
            }
            // The firmware's part (measured): decode, weights, noise, update.
            let t0 = board::ticks();
            let out = client.receive(frames.get(..len).unwrap_or(&[]), &mut mppi);
            let dt = board::ticks() - t0;
            match out {
                Some(Outcome::Updated {
                    fed, missing_mass, ..
                }) => {
                    fed_sum += fed;
                    missing_max = missing_max.max(missing_mass);
                }
                _ => {
                    defmt::error!("no update from the answer frames");
                    board::exit(false)
                }
            }
            upd_sum += dt;
            upd_max = upd_max.max(dt);
            mppi.advance();
        }
        defmt::info!(
            "BENCH offload mode={=str} K={=usize} N={=usize} iters={=u32} request ticks mean={=u64} update ticks mean={=u64} max={=u64} fed mean={=u32} missing_mass_max={=f32}",
            match (mode, adaptive) {
                (ResponseMode::AllCosts, false) => "all",
                (ResponseMode::AllCosts, true) => "all-adaptive",
                (_, false) => "top32",
                (_, true) => "top32-adaptive",
            },
            k,
            HORIZON,
            iters,
            req_sum / u64::from(iters),
            upd_sum / u64::from(iters),
            upd_max,
            fed_sum / iters,
            missing_max
        );
    }

    /// Where a rollout step's instructions go: normals (Box-Muller, from the core), the model's
    /// Euler step, the running cost, and one whole rollout (N = 50 steps, noise, cost, likelihood
    /// terms, cost-to-go).
    fn parts() {
        use mppi_core::{Cost, Dynamics};
        let reps = 1000u32;
        let mut s = mppi_core::noise::NormalStream::<f32>::new(1, 2, 3);
        let mut acc = 0.0f32;
        let t0 = board::ticks();
        for _ in 0..reps {
            acc += s.next_normal();
        }
        let normals = board::ticks() - t0;
        let mut x = state(1);
        let u = SVector::<f32, 1>::new(0.5);
        let t0 = board::ticks();
        for _ in 0..reps {
            x = core::hint::black_box(scenario::model().step(&x, &u, 0.0, DT));
        }
        let model = board::ticks() - t0;
        let t0 = board::ticks();
        for i in 0..reps {
            acc += scenario::cost().running(&core::hint::black_box(x), i as usize);
        }
        let cost = board::ticks() - t0;
        let Ok(mppi) = CartPoleMppi::new(scenario::params(64, 3)) else {
            board::exit(false)
        };
        let mut buf = RolloutBuffers::<f32, 1, HORIZON>::default();
        let t0 = board::ticks();
        for k in 0..10 {
            acc += simulate(
                &scenario::model(),
                &scenario::cost(),
                mppi.config(),
                &state(1),
                0.0,
                mppi.plan(),
                0,
                k,
                &mut buf,
            );
        }
        let rollout = board::ticks() - t0;
        let bytes = [0x5Au8; 4000];
        let t0 = board::ticks();
        let crc = link::crc32(core::hint::black_box(&bytes));
        let crc_ticks = board::ticks() - t0;
        // Importance weights: costs within 37 lambda of the best, so every exp is evaluated (none
        // falls beyond the cutoff, which would cost nothing).
        let mut wcosts = [0.0f32; 1000];
        for (i, c) in wcosts.iter_mut().enumerate() {
            *c = 1000.0 + scenario::LAMBDA * (i % 37) as f32;
        }
        let mut w = [0.0f32; 1000];
        let t0 = board::ticks();
        let finite = mppi_core::update::softmin_weights(
            core::hint::black_box(&wcosts),
            scenario::LAMBDA,
            &mut w,
        );
        let weights = board::ticks() - t0;
        acc += w[7] + finite as f32;
        // Frame bytes: one all-costs chunk (128 costs) decoded as the client's Receiver does it
        // (after every byte) and once whole.
        let (fb, fticks, dticks) = frame_bytes(&wcosts);
        defmt::info!(
            "BENCH parts ticks per 1000: normals={=u64} model_steps={=u64} costs={=u64} weights={=u64}; per rollout of N=50: {=u64}; crc32 of 4000 B: {=u64}; cost frame of {=usize} B: decode after each byte {=u64}, one decode {=u64} (checksums {=f32} {=u32})",
            normals,
            model,
            cost,
            weights,
            rollout / 10,
            crc_ticks,
            fb,
            fticks,
            dticks,
            acc,
            crc
        );
    }

    /// Ticks to decode one 128-cost chunk frame as a byte-at-a-time reader does (a decode of the
    /// growing prefix after every byte) and in one `link::decode` of the whole frame; its length.
    fn frame_bytes(costs: &[f32; 1000]) -> (usize, u64, u64) {
        let mut frame = [0u8; MAX_FRAME];
        let chunk = costs.get(..CHUNK_COSTS).unwrap_or(&[]);
        let Ok(c) = CostChunk::new(0, 1024, 0, 0, chunk) else {
            board::exit(false)
        };
        let Ok(len) = link::encode(0, 1, &Message::Costs(c), &mut frame) else {
            board::exit(false)
        };
        let bytes = frame.get(..len).unwrap_or(&[]);
        // What `Receiver::poll` does after each pushed byte: decode the bytes held so far (all
        // but the last call stop at `Incomplete`). Called here through `decode` rather than a
        // second `Receiver`, which would change how the client's copy is inlined.
        let mut frames = 0u32;
        let t0 = board::ticks();
        for n in 1..=len {
            frames += u32::from(
                link::decode(core::hint::black_box(bytes.get(..n).unwrap_or(&[]))).is_ok(),
            );
        }
        let fticks = board::ticks() - t0;
        let t0 = board::ticks();
        let ok = link::decode(core::hint::black_box(bytes)).is_ok();
        let dticks = board::ticks() - t0;
        if frames != 1 || !ok {
            board::exit(false)
        }
        (len, fticks, dticks)
    }

    /// The frame MAC's cost: keyed minus unkeyed encode of a request (tagging, N = 50), keyed
    /// minus unkeyed decode of a top-32 answer and of one all-costs chunk (verifying), each
    /// averaged over `REPS` runs.
    fn mac() {
        const REPS: u32 = 20;
        let key = link::Key::new([0x42; link::KEY_LEN]);
        let Ok(mut mppi) = CartPoleMppi::new(scenario::params(1024, 3)) else {
            board::exit(false)
        };
        let mut flat = [0.0f32; link::MAX_PLAN];
        let n = mppi.plan().write_flat(&mut flat);
        let t = mppi.begin();
        let Ok(req) = link::Request::new(
            t.iteration,
            t.seed,
            t.rollouts,
            ResponseMode::TopN(TOP as u16),
            0.0,
            state(1).as_slice(),
            flat.get(..n).unwrap_or(&[]),
        ) else {
            board::exit(false)
        };
        let mut pairs = [(0u32, 0.0f32); TOP];
        for (i, p) in pairs.iter_mut().enumerate() {
            *p = (i as u32, 1.0 + i as f32);
        }
        let Ok(top) = TopN::new(0, 1024, 0, 0.0, 1.0, &pairs) else {
            board::exit(false)
        };
        let Ok(chunk) = CostChunk::new(0, 1024, 0, 0, &[1.0; CHUNK_COSTS]) else {
            board::exit(false)
        };
        let mut buf = [0u8; MAX_FRAME];
        let mut ticks = |keyed: bool, m: &Message| -> (u64, u64, usize) {
            let t0 = board::ticks();
            let mut len = 0;
            for _ in 0..REPS {
                let r = if keyed {
                    link::encode_keyed(1, 2, m, &key, &mut buf)
                } else {
                    link::encode(1, 2, m, &mut buf)
                };
                len = r.unwrap_or(0);
            }
            let enc = board::ticks() - t0;
            let frame = core::hint::black_box(buf);
            let t0 = board::ticks();
            for _ in 0..REPS {
                let bytes = frame.get(..len).unwrap_or(&[]);
                let r = if keyed {
                    link::decode_keyed(bytes, &key)
                } else {
                    link::decode(bytes)
                };
                if r.is_err() {
                    board::exit(false)
                }
            }
            (enc, board::ticks() - t0, len)
        };
        // Instructions per operation: ticks * 40 / REPS.
        let per = |t: u64| t * 40 / u64::from(REPS);
        for (name, m) in [
            ("request", Message::Request(req)),
            ("top32", Message::Top(top)),
            ("chunk", Message::Costs(chunk)),
        ] {
            let (e0, d0, l0) = ticks(false, &m);
            let (e1, d1, l1) = ticks(true, &m);
            defmt::info!(
                "BENCH mac frame={=str} bytes={=usize}->{=usize} encode instructions={=u64}->{=u64} (+{=u64}) decode instructions={=u64}->{=u64} (+{=u64})",
                name,
                l0,
                l1,
                per(e0),
                per(e1),
                per(e1).saturating_sub(per(e0)),
                per(d0),
                per(d1),
                per(d1).saturating_sub(per(d0))
            );
        }
    }

    #[cortex_m_rt::entry]
    fn main() -> ! {
        // In .bss, like the offload firmware's.
        static mut CLIENT: OffloadClient<KMAX> =
            OffloadClient::empty(ClientConfig::new(ResponseMode::AllCosts, 0, 0.0));
        static mut FRAMES: [u8; 8 * MAX_FRAME] = [0; 8 * MAX_FRAME];
        board::init();
        let args = board::Args::read();
        let iters = (args.num("iters", 5) as u32).max(1);
        let n = 5_000_000;
        defmt::info!(
            "BENCH calibration instructions={=u32} ticks={=u64}",
            2 * n,
            calibrate(n)
        );
        parts();
        mac();
        local(64, iters);
        local(256, iters);
        offload(ResponseMode::AllCosts, false, iters, CLIENT, FRAMES);
        offload(ResponseMode::AllCosts, true, iters, CLIENT, FRAMES);
        offload(ResponseMode::TopN(TOP as u16), false, iters, CLIENT, FRAMES);
        defmt::info!("BENCH stack_peak={=usize} B", board::stack_peak());
        board::exit(true)
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("this image runs on thumbv7em-none-eabihf under QEMU: see scripts/firmware-ci.sh");
}
