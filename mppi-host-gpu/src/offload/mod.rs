//! The host side of the offload link: it answers a controller's requests with rollout costs.
//!
//! The controller (e.g. firmware, see `tests/firmware`) owns the plan; each request carries the
//! plan version, the seed, `K`, the state and the plan ([`mppi_core::link`]). The server
//! simulates the `K` rollouts with the core's reference rollout ([`mppi_core::rollout::simulate`],
//! the same noise streams the controller regenerates) and answers with every total cost or with
//! the largest-weight ones. It is generic over the model (`Dynamics + Cost`), so this crate does
//! not depend on any particular platform.
//!
//! [`Faults`] injects the link faults the controller must survive (corrupted CRCs, stale
//! duplicates, late answers, a host that exits), for tests.

use std::io::{self, Read, Write};
use std::time::Duration;

use mppi_core::link::{
    self, CHUNK_COSTS, CostChunk, DecodeError, MAX_FRAME, MAX_TOP, Message, Receiver, Request,
    ResponseMode, TopN,
};
use mppi_core::nalgebra::SVector;
use mppi_core::rollout::{RolloutBuffers, simulate};
use mppi_core::{Config, Cost, Dynamics, MppiParams, ParamError, Plan};

/// Why a request could not be answered.
#[derive(Debug)]
#[non_exhaustive]
pub enum OffloadError {
    /// The request's sizes do not match the model.
    Shape {
        /// The field.
        field: &'static str,
        /// Its length in the request.
        got: usize,
        /// The model's.
        expected: usize,
    },
    /// The parameters (with the request's seed and `K`) are invalid.
    Param(ParamError),
    /// An answer could not be encoded.
    Encode(link::EncodeError),
    /// The byte stream failed.
    Io(io::Error),
}

impl std::fmt::Display for OffloadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Shape {
                field,
                got,
                expected,
            } => write!(
                f,
                "request {field} has {got} values, the model needs {expected}"
            ),
            Self::Param(e) => write!(f, "parameters: {e}"),
            Self::Encode(e) => write!(f, "encoding the answer: {e}"),
            Self::Io(e) => write!(f, "link: {e}"),
        }
    }
}

impl std::error::Error for OffloadError {}

impl From<io::Error> for OffloadError {
    fn from(e: io::Error) -> Self {
        Self::Io(e)
    }
}

/// Faults to inject into the answers (all off by default). "Every n-th" counts requests from 1.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Faults {
    /// Flip a payload byte of the first frame of every n-th answer (0: never): a bad CRC.
    pub corrupt_every: u32,
    /// Before every n-th answer, resend the previous answer (0: never): a stale response.
    pub stale_every: u32,
    /// Delay every n-th answer by `delay` (0: never): a late response.
    pub delay_every: u32,
    /// The delay of a late answer.
    pub delay: Duration,
    /// Stop serving after this many requests (0: never): a host that dies.
    pub exit_after: u64,
}

/// What a [`OffloadServer::serve`] session did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServeSummary {
    /// Requests answered.
    pub requests: u64,
    /// Frames from the controller dropped as corrupt.
    pub bad_frames: u64,
    /// Requests refused (shape or parameters).
    pub refused: u64,
}

/// Answers offload requests for a model with `NX` states, `NU` controls and horizon `N`.
#[derive(Debug)]
pub struct OffloadServer<D, C, const NX: usize, const NU: usize, const N: usize> {
    dynamics: D,
    cost: C,
    params: MppiParams<f32, NU>,
    config: Config<f32, NU>,
    buf: RolloutBuffers<f32, NU, N>,
    costs: Vec<f32>,
    faults: Faults,
    answered: u64,
    previous: Vec<u8>,
}

impl<D, C, const NX: usize, const NU: usize, const N: usize> OffloadServer<D, C, NX, NU, N>
where
    D: Dynamics<f32, NX, NU>,
    C: Cost<f32, NX>,
{
    /// A server for a model and the controller's parameters (`seed` and `rollouts` are taken
    /// from each request; the rest must match the controller's).
    pub fn new(dynamics: D, cost: C, params: MppiParams<f32, NU>) -> Result<Self, ParamError> {
        let config = params.validate(N)?;
        Ok(Self {
            dynamics,
            cost,
            params,
            config,
            buf: RolloutBuffers::default(),
            costs: Vec::new(),
            faults: Faults::default(),
            answered: 0,
            previous: Vec::new(),
        })
    }

    /// Sets the faults to inject.
    pub fn with_faults(mut self, faults: Faults) -> Self {
        self.faults = faults;
        self
    }

    /// Requests answered so far.
    pub fn answered(&self) -> u64 {
        self.answered
    }

    /// The total cost of every rollout of `req` (the controller's plan version, seed and `K`).
    pub fn costs(&mut self, req: &Request) -> Result<&[f32], OffloadError> {
        let shape = |field, got: usize, expected| {
            (got != expected).then_some(OffloadError::Shape {
                field,
                got,
                expected,
            })
        };
        if let Some(e) = shape("state", req.state().len(), NX)
            .or_else(|| shape("plan", req.plan().len(), N * NU))
        {
            return Err(e);
        }
        if req.seed != self.params.seed || req.rollouts as usize != self.params.rollouts {
            self.params.seed = req.seed;
            self.params.rollouts = req.rollouts as usize;
            self.config = self.params.validate(N).map_err(OffloadError::Param)?;
        }
        let x0 = SVector::<f32, NX>::from_column_slice(req.state());
        let mut steps = [SVector::<f32, NU>::zeros(); N];
        for (u, chunk) in steps.iter_mut().zip(req.plan().chunks_exact(NU)) {
            *u = SVector::<f32, NU>::from_column_slice(chunk);
        }
        let plan = Plan::from_steps(steps);
        self.costs.clear();
        for k in 0..req.rollouts {
            let c = simulate(
                &self.dynamics,
                &self.cost,
                &self.config,
                &x0,
                req.t0,
                &plan,
                req.plan_version,
                k,
                &mut self.buf,
            );
            self.costs.push(c);
        }
        Ok(&self.costs)
    }

    /// The encoded answer to request `seq`: all cost chunks, or one top-n frame.
    pub fn answer(&mut self, seq: u32, req: &Request) -> Result<Vec<u8>, OffloadError> {
        let lambda = self.params.lambda;
        let costs = self.costs(req)?;
        let mut out = Vec::new();
        let mut frame = [0u8; MAX_FRAME];
        let mut push = |m: &Message| -> Result<(), OffloadError> {
            let n = link::encode(seq, m, &mut frame).map_err(OffloadError::Encode)?;
            out.extend_from_slice(frame.get(..n).unwrap_or(&[]));
            Ok(())
        };
        match req.mode {
            ResponseMode::AllCosts => {
                let non_finite = costs.iter().filter(|c| !c.is_finite()).count() as u32;
                for (i, chunk) in costs.chunks(CHUNK_COSTS).enumerate() {
                    let offset = (i * CHUNK_COSTS) as u32;
                    let c =
                        CostChunk::new(req.plan_version, req.rollouts, offset, non_finite, chunk)
                            .map_err(OffloadError::Encode)?;
                    push(&Message::Costs(c))?;
                }
            }
            ResponseMode::TopN(n) => {
                let mut pairs = [(0u32, 0.0f32); MAX_TOP];
                let n = usize::from(n).min(MAX_TOP);
                let sel = link::select_top(costs, lambda, &mut pairs[..n]);
                let t = TopN::new(
                    req.plan_version,
                    req.rollouts,
                    sel.non_finite,
                    sel.dropped_mass,
                    sel.min_cost,
                    &pairs[..sel.count],
                )
                .map_err(OffloadError::Encode)?;
                push(&Message::Top(t))?;
            }
        }
        Ok(out)
    }

    /// Serves one connection until it closes (or `faults.exit_after` requests were answered):
    /// reads requests, writes answers, with the configured faults.
    pub fn serve<S: Read + Write>(&mut self, mut stream: S) -> Result<ServeSummary, OffloadError> {
        let mut rx = Receiver::new();
        let mut summary = ServeSummary::default();
        let mut bytes = [0u8; 4096];
        loop {
            let n = match stream.read(&mut bytes) {
                Ok(0) => return Ok(summary),
                Ok(n) => n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e.into()),
            };
            for &b in bytes.get(..n).unwrap_or(&[]) {
                rx.push(b);
                while let Some(ev) = rx.poll() {
                    let frame = match ev {
                        Ok(f) => f,
                        Err(DecodeError::Incomplete { .. }) => continue,
                        Err(_) => {
                            summary.bad_frames += 1;
                            continue;
                        }
                    };
                    let Message::Request(req) = frame.message else {
                        summary.bad_frames += 1;
                        continue;
                    };
                    match self.answer(frame.seq, &req) {
                        Ok(out) => {
                            self.answered += 1;
                            summary.requests += 1;
                            self.send_with_faults(&mut stream, out)?;
                        }
                        Err(OffloadError::Io(e)) => return Err(OffloadError::Io(e)),
                        Err(_) => summary.refused += 1,
                    }
                    if self.faults.exit_after != 0 && self.answered >= self.faults.exit_after {
                        return Ok(summary);
                    }
                }
            }
        }
    }

    fn send_with_faults<S: Write>(&mut self, stream: &mut S, mut out: Vec<u8>) -> io::Result<()> {
        let n = self.answered;
        let every = |e: u32| e != 0 && n.is_multiple_of(u64::from(e));
        if every(self.faults.stale_every) && !self.previous.is_empty() {
            stream.write_all(&self.previous)?;
        }
        let clean = out.clone();
        if every(self.faults.corrupt_every) {
            // A payload byte of the first frame: its CRC no longer matches.
            if let Some(b) = out.get_mut(link::HEADER_LEN + 3) {
                *b ^= 0x40;
            }
        }
        if every(self.faults.delay_every) {
            std::thread::sleep(self.faults.delay);
        }
        stream.write_all(&out)?;
        stream.flush()?;
        self.previous = clean;
        Ok(())
    }
}
