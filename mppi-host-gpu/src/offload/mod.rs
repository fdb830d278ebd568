//! The host side of the offload link: it answers a controller's requests with rollout costs.
//!
//! The controller (e.g. firmware, see `tests/firmware`) owns the plan; each request carries the
//! plan version, the seed, `K`, a configuration hash, the state and the plan
//! ([`mppi_core::link`]). The server has any engine's [`Sampler`] compute the `K` total costs
//! (the core's `ReferenceEngine`, the threaded or SIMD CPU engines, the GPU engine: all with the
//! noise streams the controller regenerates) and answers with every total cost or with the
//! largest-weight ones. It is generic over the sampler, so this crate does not depend on any
//! particular platform.
//!
//! Every request is checked before any work: `K` against a bound ([`DEFAULT_MAX_ROLLOUTS`]),
//! the state and plan lengths against the model, the configuration hash against the server's
//! own, and on a keyed link the MAC and the sequence number (no replay within a session). A
//! request that fails is answered with a [`Refusal`] frame, so the controller learns why at
//! once, and the server goes on serving.
//!
//! [`Faults`] injects the link faults the controller must survive (corrupted CRCs, stale
//! duplicates, late answers, a host that exits), for tests.

mod serve;

use std::io;

use mppi_core::link::{
    self, CHUNK_COSTS, CostChunk, DecodeError, Frame, Key, MAX_FRAME, MAX_TOP, Message, Refusal,
    RefusalCode, Request, ResponseMode, TopN,
};
use mppi_core::nalgebra::SVector;
use mppi_core::{Config, MppiParams, ParamError, Plan, Sampler};

pub use serve::{Faults, ServeSummary};

/// The default bound on `K` per request: 64 Ki rollouts (the firmware client tracks at most
/// 8 Ki).
pub const DEFAULT_MAX_ROLLOUTS: u32 = 1 << 16;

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
    /// `K` exceeds the server's bound.
    TooManyRollouts {
        /// The request's `K`.
        got: u32,
        /// The bound.
        max: u32,
    },
    /// The request's configuration hash is not the server's.
    ConfigMismatch {
        /// The request's hash.
        got: u64,
        /// The server's.
        expected: u64,
    },
    /// The sequence number was already served in this session (keyed links only).
    Replay {
        /// The request's sequence number.
        seq: u32,
        /// The last one served.
        last: u32,
    },
    /// The parameters (with the request's seed and `K`) are invalid.
    Param(ParamError),
    /// An answer could not be encoded.
    Encode(link::EncodeError),
    /// The engine could not compute the costs (a lost GPU device, a noise source that ran out).
    Engine(Box<dyn std::error::Error + Send + Sync>),
    /// The byte stream failed.
    Io(io::Error),
}

impl OffloadError {
    /// The refusal frame's code and detail for this error (`None` for I/O, encoding and the
    /// engine: no answer goes back).
    pub fn refusal(&self) -> Option<(RefusalCode, u64)> {
        Some(match *self {
            Self::Shape { expected, .. } => (RefusalCode::Shape, expected as u64),
            Self::TooManyRollouts { max, .. } => (RefusalCode::TooManyRollouts, u64::from(max)),
            Self::ConfigMismatch { expected, .. } => (RefusalCode::ConfigMismatch, expected),
            Self::Replay { last, .. } => (RefusalCode::Replay, u64::from(last)),
            Self::Param(_) => (RefusalCode::Params, 0),
            // No code fits a failed engine: the controller's timeout covers it.
            Self::Encode(_) | Self::Io(_) | Self::Engine(_) => return None,
        })
    }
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
            Self::TooManyRollouts { got, max } => {
                write!(
                    f,
                    "request asks for {got} rollouts, at most {max} are served"
                )
            }
            Self::ConfigMismatch { got, expected } => write!(
                f,
                "request configuration hash {got:#018x} is not this server's {expected:#018x}"
            ),
            Self::Replay { seq, last } => {
                write!(f, "request {seq} replayed (last served {last})")
            }
            Self::Param(e) => write!(f, "parameters: {e}"),
            Self::Encode(e) => write!(f, "encoding the answer: {e}"),
            Self::Engine(e) => write!(f, "engine: {e}"),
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

/// Answers offload requests for a model with `NX` states, `NU` controls and horizon `N`, with
/// the costs of a [`Sampler`] (any engine).
#[derive(Debug)]
pub struct OffloadServer<S, const NX: usize, const NU: usize, const N: usize> {
    sampler: S,
    params: MppiParams<f32, NU>,
    config: Config<f32, NU>,
    model: u64,
    max_rollouts: u32,
    key: Option<Key>,
    /// The last `(session, seq)` served on a keyed link.
    last: Option<(u32, u32)>,
    costs: Vec<f32>,
    faults: Faults,
    answered: u64,
    previous: Vec<u8>,
}

impl<S, const NX: usize, const NU: usize, const N: usize> OffloadServer<S, NX, NU, N>
where
    S: Sampler<f32, NX, NU, N>,
    S::Error: std::error::Error + Send + Sync + 'static,
{
    /// A server whose costs come from `sampler` (an engine of the controller's model, e.g.
    /// `ReferenceEngine::new(model, cost)` or a SIMD `BatchEngine`), for the controller's
    /// parameters (`seed` and `rollouts` are taken from each request; the rest must match the
    /// controller's, which the configuration hash checks). The model's identity is 0 until
    /// [`with_model_id`](Self::with_model_id).
    pub fn new(sampler: S, params: MppiParams<f32, NU>) -> Result<Self, ParamError> {
        let config = params.validate(N)?;
        Ok(Self {
            sampler,
            params,
            config,
            model: 0,
            max_rollouts: DEFAULT_MAX_ROLLOUTS,
            key: None,
            last: None,
            costs: Vec::new(),
            faults: Faults::default(),
            answered: 0,
            previous: Vec::new(),
        })
    }

    /// Sets the model's identity hash (the controller's must match, see [`link::config_hash`]).
    pub fn with_model_id(mut self, model: u64) -> Self {
        self.model = model;
        self
    }

    /// Sets the bound on `K` per request.
    pub fn with_max_rollouts(mut self, max: u32) -> Self {
        self.max_rollouts = max;
        self
    }

    /// Keys the link: requests must carry a valid MAC tag and a fresh sequence number, answers
    /// carry one.
    pub fn with_key(mut self, key: Key) -> Self {
        self.key = Some(key);
        self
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

    /// The configuration hash this server expects in a request for `rollouts` rollouts.
    pub fn config_hash(&self, rollouts: u32) -> Result<u64, ParamError> {
        let mut p = self.params;
        p.rollouts = rollouts as usize;
        Ok(link::config_hash(&p.validate(N)?, self.model))
    }

    /// Checks `req` before any work: `K`, the shape, the parameters and the hash.
    fn admit(&mut self, req: &Request) -> Result<(), OffloadError> {
        if req.rollouts > self.max_rollouts {
            return Err(OffloadError::TooManyRollouts {
                got: req.rollouts,
                max: self.max_rollouts,
            });
        }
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
            let mut p = self.params;
            p.seed = req.seed;
            p.rollouts = req.rollouts as usize;
            self.config = p.validate(N).map_err(OffloadError::Param)?;
            self.params = p;
        }
        let expected = link::config_hash(&self.config, self.model);
        if req.config_hash != expected {
            return Err(OffloadError::ConfigMismatch {
                got: req.config_hash,
                expected,
            });
        }
        Ok(())
    }

    /// The total cost of every rollout of `req` (the controller's plan version, seed and `K`),
    /// after the checks above.
    pub fn costs(&mut self, req: &Request) -> Result<&[f32], OffloadError> {
        self.admit(req)?;
        let x0 = SVector::<f32, NX>::from_column_slice(req.state());
        let mut steps = [SVector::<f32, NU>::zeros(); N];
        for (u, chunk) in steps.iter_mut().zip(req.plan().chunks_exact(NU)) {
            *u = SVector::<f32, NU>::from_column_slice(chunk);
        }
        let plan = Plan::from_steps(steps);
        self.costs.clear();
        self.costs.resize(req.rollouts as usize, 0.0);
        self.sampler
            .sample_totals(
                &self.config,
                &x0,
                req.t0,
                &plan,
                req.plan_version,
                0,
                &mut self.costs,
            )
            .map_err(|e| OffloadError::Engine(Box::new(e)))?;
        Ok(&self.costs)
    }

    fn push_frame(&self, out: &mut Vec<u8>, session: u32, seq: u32, m: &Message) {
        let mut frame = [0u8; MAX_FRAME];
        let n = match &self.key {
            Some(k) => link::encode_keyed(session, seq, m, k, &mut frame),
            None => link::encode(session, seq, m, &mut frame),
        };
        // The server builds only valid messages; one that is not is dropped, never sent.
        if let Ok(n) = n {
            out.extend_from_slice(frame.get(..n).unwrap_or(&[]));
        }
    }

    /// The encoded answer to request `seq` of `session`: all cost chunks, or one top-n frame.
    pub fn answer(
        &mut self,
        session: u32,
        seq: u32,
        req: &Request,
    ) -> Result<Vec<u8>, OffloadError> {
        if self.key.is_some() {
            if let Some((s, last)) = self.last
                && s == session
                && seq <= last
            {
                return Err(OffloadError::Replay { seq, last });
            }
            self.last = Some((session, seq));
        }
        let lambda = self.params.lambda;
        let costs = self.costs(req)?;
        let mut messages = Vec::new();
        match req.mode {
            ResponseMode::AllCosts => {
                let non_finite = costs.iter().filter(|c| !c.is_finite()).count() as u32;
                for (i, chunk) in costs.chunks(CHUNK_COSTS).enumerate() {
                    let offset = (i * CHUNK_COSTS) as u32;
                    let c =
                        CostChunk::new(req.plan_version, req.rollouts, offset, non_finite, chunk)
                            .map_err(OffloadError::Encode)?;
                    messages.push(Message::Costs(c));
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
                    sel.dropped_mass.clamp(0.0, 1.0),
                    sel.min_cost,
                    &pairs[..sel.count],
                )
                .map_err(OffloadError::Encode)?;
                messages.push(Message::Top(t));
            }
        }
        let mut out = Vec::new();
        for m in &messages {
            self.push_frame(&mut out, session, seq, m);
        }
        Ok(out)
    }

    /// A refusal frame for request `seq` of `session`.
    pub fn refusal(&self, session: u32, seq: u32, refusal: Refusal) -> Vec<u8> {
        let mut out = Vec::new();
        self.push_frame(&mut out, session, seq, &Message::Refused(refusal));
        out
    }

    /// What the server sends back for one received frame or decode error: the answer, a
    /// refusal, or nothing (a corrupt frame, whose sequence number cannot be trusted, or a
    /// frame that is not a request). Counts into `summary`. I/O errors cannot happen here.
    pub fn respond(
        &mut self,
        ev: Result<Frame, DecodeError>,
        summary: &mut ServeSummary,
    ) -> Option<Vec<u8>> {
        let frame = match ev {
            Ok(f) => f,
            Err(DecodeError::BadPayload { session, seq, .. }) => {
                summary.refused += 1;
                let r = Refusal {
                    plan_version: 0,
                    code: RefusalCode::BadRequest,
                    detail: 0,
                };
                return Some(self.refusal(session, seq, r));
            }
            Err(_) => {
                summary.bad_frames += 1;
                return None;
            }
        };
        let Message::Request(req) = frame.message else {
            summary.bad_frames += 1;
            return None;
        };
        match self.answer(frame.session, frame.seq, &req) {
            Ok(out) => {
                self.answered += 1;
                summary.requests += 1;
                Some(out)
            }
            Err(e) => {
                summary.refused += 1;
                let (code, detail) = e.refusal()?;
                let r = Refusal {
                    plan_version: req.plan_version,
                    code,
                    detail,
                };
                Some(self.refusal(frame.session, frame.seq, r))
            }
        }
    }
}
