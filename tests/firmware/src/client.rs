//! The firmware side of the offload link: it keeps the plan, sends a request per control period
//! and applies the update from whatever valid answer arrives before the deadline.
//!
//! - A frame with a bad CRC, a bad MAC (keyed link) or an inconsistent payload (e.g. a top-n
//!   with a repeated index, no pairs or a NaN mass) is dropped and counted.
//! - A response for another session, sequence number or plan version (late, stale, duplicated,
//!   or from before this controller's restart) is ignored and counted.
//! - A refusal for the current request ends the period at once ([`Outcome::Refused`]).
//! - No complete answer before the deadline: [`Outcome::TimedOut`], the plan is untouched and
//!   the caller executes the shifted plan ([`Mppi::advance`](mppi_core::Mppi::advance)).
//! - A peer that dies and comes back needs nothing: every period starts a fresh request, and a
//!   partial frame left by the dead peer is abandoned at the deadline, and any complete frame
//!   it had swallowed is still read.
//! - The session ([`ClientConfig::session`]) is a boot nonce: answers buffered for an earlier
//!   boot carry another session and can never match, even though sequence numbers and
//!   iterations restart.
//!
//! With every cost on the link, the weights are known before any noise is regenerated, so only
//! the rollouts whose weight `exp(-(S_k - S_min)/lambda)` reaches `mass_budget / K` are fed (their
//! noise regenerated); the skipped weight mass is at most `mass_budget` and is reported.

use mppi_core::link::{
    self, CHUNK_COSTS, DecodeError, EncodeError, Frame, Key, MAX_FRAME, MAX_PLAN, MAX_STATE,
    Message, Receiver, RefusalCode, Request, ResponseMode,
};
use mppi_core::nalgebra::SVector;
use mppi_core::update::Weights;
use mppi_core::{Mppi, UpdateStatus, Weighting};

/// A byte link to the sampler (a UART, a socket in tests).
pub trait Link {
    /// Sends all of `bytes` (blocking).
    fn send(&mut self, bytes: &[u8]);
    /// The next received byte, if one is waiting (non-blocking).
    fn recv(&mut self) -> Option<u8>;
}

/// A monotonic tick counter.
pub trait Clock {
    /// Ticks since some origin.
    fn now(&mut self) -> u64;
}

/// The client's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClientConfig {
    /// The answer to ask for.
    pub mode: ResponseMode,
    /// How long to wait for an answer (clock ticks).
    pub timeout: u64,
    /// With all costs: the weight mass the client may skip to save regenerating noise.
    pub mass_budget: f32,
    /// This boot's nonce (from a hardware RNG, or a boot counter in non-volatile memory): it
    /// must differ from every earlier boot's.
    pub session: u32,
    /// The model's identity hash, part of the configuration hash each request carries
    /// ([`link::config_hash`]).
    pub model: u64,
    /// The MAC key of a keyed link (`None`: frames carry no tag).
    pub key: Option<Key>,
}

impl ClientConfig {
    /// Settings without a session nonce, model identity or key (set them before use).
    pub const fn new(mode: ResponseMode, timeout: u64, mass_budget: f32) -> Self {
        Self {
            mode,
            timeout,
            mass_budget,
            session: 0,
            model: 0,
            key: None,
        }
    }
}

/// A MAC key from 64 hex digits (e.g. a provisioning record); `None` if malformed.
pub fn parse_key(hex: &str) -> Option<Key> {
    let digits = hex.as_bytes();
    if digits.len() != 2 * link::KEY_LEN {
        return None;
    }
    let mut key = [0u8; link::KEY_LEN];
    for (k, pair) in key.iter_mut().zip(digits.chunks_exact(2)) {
        let hi = char::from(*pair.first()?).to_digit(16)?;
        let lo = char::from(*pair.get(1)?).to_digit(16)?;
        *k = (hi * 16 + lo) as u8;
    }
    Some(Key::new(key))
}

/// Counters of the link, for the log.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkStats {
    /// Requests sent.
    pub requests: u32,
    /// Updates applied from an answer.
    pub updates: u32,
    /// Frames dropped for a bad CRC.
    pub bad_crc: u32,
    /// Frames dropped for another reason (bad payload, unexpected kind).
    pub bad_frames: u32,
    /// Valid frames ignored because they answer another request (late, stale, duplicated).
    pub stale: u32,
    /// Periods without a complete answer (the shifted plan was executed).
    pub timeouts: u32,
    /// Requests the sampler refused (the shifted plan was executed).
    pub refused: u32,
}

/// How one period's update went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outcome {
    /// An answer arrived and the update was applied.
    Updated {
        /// The update's status (over the rollouts fed).
        status: UpdateStatus<f32>,
        /// Rollouts whose noise was regenerated and fed.
        fed: u32,
        /// Weight mass not in the update: skipped by the client (all costs) or dropped by the
        /// sampler (top-n), as a fraction of the total.
        missing_mass: f32,
    },
    /// No complete answer before the deadline: the plan is unchanged.
    TimedOut,
    /// The sampler refused the request (e.g. the configuration hashes differ): the plan is
    /// unchanged.
    Refused {
        /// Why.
        code: RefusalCode,
        /// The number that goes with the code.
        detail: u64,
    },
}

/// Why the client cannot run with a configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ClientError {
    /// `K` exceeds the client's cost store (`KMAX`) or the 64-chunk receive mask.
    TooManyRollouts {
        /// The controller's `K`.
        rollouts: u32,
        /// The most this client holds.
        max: usize,
    },
    /// The state or the plan do not fit a request.
    Encode(EncodeError),
    /// The controller does not weight by total cost (one cost per rollout crosses the link).
    NeedsTotalWeighting,
}

/// The offload client, holding at most `KMAX` costs.
#[derive(Clone, Debug)]
pub struct OffloadClient<const KMAX: usize> {
    rx: Receiver,
    tx: [u8; MAX_FRAME],
    s: Session<KMAX>,
}

/// The client's state apart from the receiver, so that a frame the receiver lends out can be
/// handled without copying it.
#[derive(Clone, Debug)]
struct Session<const KMAX: usize> {
    config: ClientConfig,
    seq: u32,
    costs: [f32; KMAX],
    received: u64,
    stats: LinkStats,
}

/// The most rollouts the 64-bit chunk mask can track.
pub const MAX_ROLLOUTS: usize = 64 * CHUNK_COSTS;

impl<const KMAX: usize> OffloadClient<KMAX> {
    /// A client for `mppi` (checked: total weighting, `K <= KMAX`, sizes fit a frame).
    pub fn new<const NX: usize, const NU: usize, const N: usize>(
        config: ClientConfig,
        mppi: &Mppi<f32, NX, NU, N>,
    ) -> Result<Self, ClientError> {
        let mut c = Self::empty(config);
        c.configure(config, mppi)?;
        Ok(c)
    }

    /// An unconfigured client, for a `static` (the cost store then lives in `.bss`, not on the
    /// stack): call [`configure`](Self::configure) before use.
    pub const fn empty(config: ClientConfig) -> Self {
        Self {
            rx: Receiver::new(),
            tx: [0; MAX_FRAME],
            s: Session {
                config,
                seq: 0,
                costs: [0.0; KMAX],
                received: 0,
                stats: LinkStats {
                    requests: 0,
                    updates: 0,
                    bad_crc: 0,
                    bad_frames: 0,
                    stale: 0,
                    timeouts: 0,
                    refused: 0,
                },
            },
        }
    }

    /// Sets the configuration and checks that this client can serve `mppi`.
    pub fn configure<const NX: usize, const NU: usize, const N: usize>(
        &mut self,
        config: ClientConfig,
        mppi: &Mppi<f32, NX, NU, N>,
    ) -> Result<(), ClientError> {
        let rollouts = mppi.config().rollouts();
        let max = KMAX.min(MAX_ROLLOUTS);
        if rollouts as usize > max {
            return Err(ClientError::TooManyRollouts { rollouts, max });
        }
        if mppi.config().params().weighting != Weighting::Total {
            return Err(ClientError::NeedsTotalWeighting);
        }
        for (field, len, max) in [("state", NX, MAX_STATE), ("plan", N * NU, MAX_PLAN)] {
            if len > max {
                return Err(ClientError::Encode(EncodeError::TooLong {
                    field,
                    len,
                    max,
                }));
            }
        }
        self.s.config = config;
        self.rx = match config.key {
            Some(k) => Receiver::keyed(k),
            None => Receiver::new(),
        };
        Ok(())
    }

    /// The counters so far.
    pub fn stats(&self) -> &LinkStats {
        &self.s.stats
    }

    /// The sequence number of the last request.
    pub fn seq(&self) -> u32 {
        self.s.seq
    }

    /// Bytes the receiver skipped while hunting for frame starts.
    pub fn skipped_bytes(&self) -> u32 {
        self.rx.skipped()
    }

    /// Sends this period's request and waits (until `timeout` ticks) for the answer; applies the
    /// update when it arrives. Does not execute or shift: call `mppi.advance()` after it either
    /// way.
    pub fn iterate<L: Link, C: Clock, const NX: usize, const NU: usize, const N: usize>(
        &mut self,
        mppi: &mut Mppi<f32, NX, NU, N>,
        x0: &SVector<f32, NX>,
        t0: f32,
        link: &mut L,
        clock: &mut C,
    ) -> Result<Outcome, ClientError> {
        self.send_request(mppi, x0, t0, link)?;
        let deadline = clock.now().saturating_add(self.s.config.timeout);
        loop {
            while let Some(b) = link.recv() {
                self.rx.push(b);
                if let Some(out) = self.drain(mppi) {
                    return Ok(out);
                }
                if clock.now() >= deadline {
                    break;
                }
            }
            if clock.now() >= deadline {
                // A frame whose length claims more than came may hide complete ones.
                while self.rx.abandon_partial().is_some() {
                    self.s.stats.bad_frames = self.s.stats.bad_frames.saturating_add(1);
                    if let Some(out) = self.drain(mppi) {
                        return Ok(out);
                    }
                }
                self.s.stats.timeouts = self.s.stats.timeouts.saturating_add(1);
                return Ok(Outcome::TimedOut);
            }
        }
    }

    /// Handles every frame the receiver holds; the outcome once the answer is complete. The
    /// one place that calls `handle`, so that its stack frame exists once.
    fn drain<const NX: usize, const NU: usize, const N: usize>(
        &mut self,
        mppi: &mut Mppi<f32, NX, NU, N>,
    ) -> Option<Outcome> {
        while let Some(ev) = self.rx.poll() {
            if let Some(out) = self.s.handle(ev, mppi) {
                return Some(self.after(out));
            }
        }
        None
    }

    /// A refusal ends the period: what follows it in the buffer answers nothing.
    fn after(&mut self, out: Outcome) -> Outcome {
        if matches!(out, Outcome::Refused { .. }) {
            self.rx.clear();
        }
        out
    }

    /// Starts the iteration (`mppi.begin()`) and sends its request.
    pub fn send_request<L: Link, const NX: usize, const NU: usize, const N: usize>(
        &mut self,
        mppi: &mut Mppi<f32, NX, NU, N>,
        x0: &SVector<f32, NX>,
        t0: f32,
        link: &mut L,
    ) -> Result<(), ClientError> {
        let ticket = mppi.begin();
        self.s.seq = self.s.seq.wrapping_add(1);
        self.s.received = 0;
        let mut flat = [0.0f32; MAX_PLAN];
        let n = mppi.plan().write_flat(&mut flat);
        let mut req = Request::new(
            ticket.iteration,
            ticket.seed,
            ticket.rollouts,
            self.s.config.mode,
            t0,
            x0.as_slice(),
            flat.get(..n).unwrap_or(&[]),
        )
        .map_err(ClientError::Encode)?;
        req.config_hash = link::config_hash(mppi.config(), self.s.config.model);
        let (session, seq, m) = (self.s.config.session, self.s.seq, Message::Request(req));
        let len = match &self.s.config.key {
            Some(k) => link::encode_keyed(session, seq, &m, k, &mut self.tx),
            None => link::encode(session, seq, &m, &mut self.tx),
        }
        .map_err(ClientError::Encode)?;
        link.send(self.tx.get(..len).unwrap_or(&[]));
        self.s.stats.requests = self.s.stats.requests.saturating_add(1);
        Ok(())
    }

    /// Feeds received bytes; returns the outcome as soon as an answer is complete (the rest of
    /// `bytes` is then left unread).
    pub fn receive<const NX: usize, const NU: usize, const N: usize>(
        &mut self,
        bytes: &[u8],
        mppi: &mut Mppi<f32, NX, NU, N>,
    ) -> Option<Outcome> {
        for &b in bytes {
            self.rx.push(b);
            if let Some(out) = self.drain(mppi) {
                return Some(out);
            }
        }
        None
    }

    /// Handles one decoded frame or error (e.g. from a [`Receiver`] of the caller's); returns
    /// the outcome when the answer is complete.
    pub fn handle<const NX: usize, const NU: usize, const N: usize>(
        &mut self,
        ev: Result<&Frame, DecodeError>,
        mppi: &mut Mppi<f32, NX, NU, N>,
    ) -> Option<Outcome> {
        let out = self.s.handle(ev, mppi)?;
        Some(self.after(out))
    }
}

/// The iteration's temperature fitted to its costs (`Mppi::temper`), or the configured one if
/// none is finite. Out of line: only an adaptive temperature runs it, and the fixed-temperature
/// update's code stays apart from it.
#[inline(never)]
fn fitted_temperature<const NX: usize, const NU: usize, const N: usize>(
    mppi: &mut Mppi<f32, NX, NU, N>,
    costs: &[f32],
) -> f32 {
    match mppi.temper(costs) {
        Ok(Some(fit)) => fit.temperature,
        _ => mppi.config().weight_temperature(),
    }
}

impl<const KMAX: usize> Session<KMAX> {
    /// Handles one decoded frame or error; returns the outcome when the answer is complete.
    fn handle<const NX: usize, const NU: usize, const N: usize>(
        &mut self,
        ev: Result<&Frame, DecodeError>,
        mppi: &mut Mppi<f32, NX, NU, N>,
    ) -> Option<Outcome> {
        let frame = match ev {
            Ok(f) => f,
            Err(DecodeError::BadCrc { .. }) => {
                self.stats.bad_crc = self.stats.bad_crc.saturating_add(1);
                return None;
            }
            Err(_) => {
                self.stats.bad_frames = self.stats.bad_frames.saturating_add(1);
                return None;
            }
        };
        let iteration = mppi.iteration();
        let rollouts = mppi.config().rollouts();
        let (version, k) = match &frame.message {
            Message::Costs(c) => (c.plan_version, c.rollouts),
            Message::Top(t) => (t.plan_version, t.rollouts),
            Message::Refused(r) => (r.plan_version, rollouts),
            Message::Request(_) => {
                self.stats.bad_frames = self.stats.bad_frames.saturating_add(1);
                return None;
            }
        };
        if frame.session != self.config.session
            || frame.seq != self.seq
            || version != iteration
            || k != rollouts
        {
            self.stats.stale = self.stats.stale.saturating_add(1);
            return None;
        }
        match &frame.message {
            Message::Costs(c) => self.store_chunk(c, mppi),
            Message::Top(t) => {
                // The decoder has refused repeated indices, empty answers and a non-finite
                // mass: each pair is a distinct rollout below K.
                let mut fed = 0;
                for &(k, cost) in t.pairs() {
                    match mppi.feed_total(iteration, k, cost) {
                        Ok(()) => fed += 1,
                        Err(_) => self.stats.bad_frames = self.stats.bad_frames.saturating_add(1),
                    }
                }
                Some(self.finish(mppi, fed, t.dropped_mass))
            }
            Message::Refused(r) => {
                self.stats.refused = self.stats.refused.saturating_add(1);
                Some(Outcome::Refused {
                    code: r.code,
                    detail: r.detail,
                })
            }
            Message::Request(_) => None,
        }
    }

    fn store_chunk<const NX: usize, const NU: usize, const N: usize>(
        &mut self,
        c: &link::CostChunk,
        mppi: &mut Mppi<f32, NX, NU, N>,
    ) -> Option<Outcome> {
        let offset = c.offset as usize;
        let slot = offset / CHUNK_COSTS;
        let k = mppi.config().rollouts() as usize;
        let expected_len = CHUNK_COSTS.min(k.saturating_sub(offset));
        let dst = self.costs.get_mut(offset..offset + c.costs().len());
        match dst {
            Some(d) if offset.is_multiple_of(CHUNK_COSTS) && c.costs().len() == expected_len => {
                for (dst, src) in d.iter_mut().zip(c.costs()) {
                    *dst = *src;
                }
                self.received |= 1u64 << slot;
            }
            _ => {
                self.stats.bad_frames = self.stats.bad_frames.saturating_add(1);
                return None;
            }
        }
        let chunks = k.div_ceil(CHUNK_COSTS);
        let all = if chunks >= 64 {
            u64::MAX
        } else {
            (1u64 << chunks) - 1
        };
        (self.received == all).then(|| self.apply_all(mppi))
    }

    /// The update from all `K` costs at the iteration's temperature: the weights first, then
    /// the noise of the rollouts that carry weight.
    fn apply_all<const NX: usize, const NU: usize, const N: usize>(
        &mut self,
        mppi: &mut Mppi<f32, NX, NU, N>,
    ) -> Outcome {
        let iteration = mppi.iteration();
        let k = mppi.config().rollouts() as usize;
        let costs = self.costs.get(..k).unwrap_or(&[]);
        // This iteration's temperature: fitted to its K costs under an adaptive temperature
        // (`temper`, before the first feed), else the configured one (without `temper`, whose
        // effective sample size would cost K exponentials). The core's weights at it (formula
        // and cutoff): past the cutoff a weight is exactly 0 and costs no exponential.
        let tau = match mppi.config().ess_target() {
            Some(_) => fitted_temperature(mppi, costs),
            None => mppi.config().weight_temperature(),
        };
        let weights = Weights::new(tau);
        let min = costs
            .iter()
            .filter(|c| weights.accepts(**c))
            .fold(f32::INFINITY, |m, c| m.min(*c));
        let threshold = self.config.mass_budget / k as f32;
        let (mut total, mut skipped, mut fed) = (0.0f32, 0.0f32, 0u32);
        for (i, &c) in costs.iter().enumerate() {
            if !weights.accepts(c) || weights.exponent(c, min) > weights.cutoff() {
                continue;
            }
            let w = weights.relative(c, min);
            total += w;
            if w >= threshold {
                if mppi.feed_total(iteration, i as u32, c).is_ok() {
                    fed += 1;
                }
            } else {
                skipped += w;
            }
        }
        let missing = if total > 0.0 { skipped / total } else { 0.0 };
        self.finish(mppi, fed, missing)
    }

    fn finish<const NX: usize, const NU: usize, const N: usize>(
        &mut self,
        mppi: &mut Mppi<f32, NX, NU, N>,
        fed: u32,
        missing_mass: f32,
    ) -> Outcome {
        let status = mppi.finish();
        self.stats.updates = self.stats.updates.saturating_add(1);
        Outcome::Updated {
            status,
            fed,
            missing_mass,
        }
    }
}
