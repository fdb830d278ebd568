//! WGSL versions of the paper's platforms (and the diff-drive benchmark robot), each with its
//! parameter block. Their Rust twins, against which the tests cross-check them, are mppi-sim's
//! models (and the mirrors in `tests/tests/gpu_common`).

mod cartpole;
pub use cartpole::{CartPole, CartPoleParams};
