//! The multi-vehicle formulation of Sec. IV (Eq. 35-42).
//!
//! A team of `M` vehicles is one model whose state and control are the stacked vehicles',
//! `x~ = (x^(1), ..., x^(M))`, `u~ = (u^(1), ..., u^(M))` (Eq. 36-37): `f~` stacks the drifts,
//! `G~` and `B~` are block diagonal, and the vehicles are coupled only through the cost. With
//! `Sigma_u` block diagonal, `R~ = lambda Sigma_u^{-1}` is block diagonal too (Eq. 35), so the
//! update of Eq. (34) applied to the stacked control computes, for each block `j`,
//!
//! ```text
//! u^(j)_i <- u^(j)_i + sum_k w_{i,k} du^(j)_{i,k}                                    (Eq. 42)
//! ```
//!
//! with the weights `w_{i,k}` of the whole team's cost `S~(tau_{i,k})`: the per-agent update
//! is the team update restricted to the agent's block (tested in `tests/`).
//!
//! Const generics cannot multiply on stable Rust, so a team model names its stacked sizes
//! (`NX = M * NXV`, `NU = M * NUV`); [`block_diagonal`] builds `Sigma_u` or `R~` from per-agent
//! blocks and checks the sizes.

use nalgebra::{SMatrix, SVector};

use crate::Real;
use crate::scalar::fixed;

/// The block-diagonal `NU x NU` matrix of `M` blocks of size `NB` (`NU` must be `M * NB`;
/// `None` otherwise).
///
/// ```
/// use mppi_core::nalgebra::SMatrix;
/// use mppi_core::team::block_diagonal;
/// let r: SMatrix<f64, 2, 2> =
///     block_diagonal(&[SMatrix::<f64, 1, 1>::new(1.0), SMatrix::<f64, 1, 1>::new(2.0)]).unwrap();
/// assert_eq!(r, SMatrix::<f64, 2, 2>::new(1.0, 0.0, 0.0, 2.0));
/// ```
pub fn block_diagonal<T: Real, const M: usize, const NB: usize, const NU: usize>(
    blocks: &[SMatrix<T, NB, NB>; M],
) -> Option<SMatrix<T, NU, NU>> {
    if M.checked_mul(NB) != Some(NU) {
        return None;
    }
    let mut out = fixed::zeros::<T, NU, NU>();
    for (j, b) in blocks.iter().enumerate() {
        for (r, c, v) in (0..NB)
            .flat_map(|r| (0..NB).map(move |c| (r, c)))
            .map(|(r, c)| (r, c, b.get((r, c))))
        {
            if let (Some(v), Some(dst)) = (v, out.get_mut((j * NB + r, j * NB + c))) {
                *dst = *v;
            }
        }
    }
    Some(out)
}

/// Agent `j`'s block of a stacked vector (`None` if `(j + 1) * NB > NS`).
pub fn agent_block<T: Real, const NS: usize, const NB: usize>(
    stacked: &SVector<T, NS>,
    j: usize,
) -> Option<SVector<T, NB>> {
    let start = j.checked_mul(NB)?;
    if start.checked_add(NB)? > NS {
        return None;
    }
    // Element-wise (not a view's `into_owned`, whose iterator assert can survive optimisation).
    Some(SVector::<T, NB>::from_fn(|r, _| {
        stacked.get(start + r).copied().unwrap_or_else(T::zero)
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_diagonal_places_blocks_and_checks_sizes() {
        let a = SMatrix::<f64, 2, 2>::new(1.0, 2.0, 2.0, 5.0);
        let b = SMatrix::<f64, 2, 2>::identity() * 3.0;
        let m: SMatrix<f64, 4, 4> = block_diagonal(&[a, b]).unwrap();
        assert_eq!(m.fixed_view::<2, 2>(0, 0), a);
        assert_eq!(m.fixed_view::<2, 2>(2, 2), b);
        assert_eq!(m.fixed_view::<2, 2>(0, 2), SMatrix::<f64, 2, 2>::zeros());
        assert!(block_diagonal::<f64, 2, 2, 5>(&[a, b]).is_none());
        let v = SVector::<f64, 4>::new(1.0, 2.0, 3.0, 4.0);
        assert_eq!(
            agent_block::<f64, 4, 2>(&v, 1),
            Some(SVector::<f64, 2>::new(3.0, 4.0))
        );
        assert_eq!(agent_block::<f64, 4, 2>(&v, 2), None);
    }
}
