//! The core's math against independent references, in one test binary (so a mutation run builds
//! one executable per mutant).
//!
//! - `reference`: a plain-f64 implementation of every formula the controller executes, written
//!   apart from the core and calling none of its functions;
//! - `vectors`: reference vectors written by `tests/reference/make_vectors.py` (numpy);
//! - `noise_quality`: the statistics of the seeded normals (moments, Kolmogorov-Smirnov, tails,
//!   correlations) on 10^7 to 10^8 samples;
//! - `smoothing`: the Savitzky-Golay smoother against published coefficients and a direct fit;
//! - the property tests of Theorem 1, the update, the controller, numerics and regressions.
#![allow(clippy::needless_range_loop)] // index loops mirror the sums of the paper
#![allow(dead_code)]

mod against_reference;
mod colored;
mod common;
mod control_rate;
mod controller;
mod edges;
mod feed_once;
mod lane_api;
mod noise_quality;
mod numerics;
mod plant;
mod reference;
mod regressions;
mod smoothing;
mod temperature;
mod theorem1;
mod update_props;
mod validation;
mod vectors;
