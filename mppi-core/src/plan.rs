//! The open-loop control sequence and its receding-horizon shift (Algorithm 1, lines 16-19).

use nalgebra::SVector;

use crate::Real;

/// A plan `(u_0, ..., u_{N-1})` of `N` controls of size `NU`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plan<T: Real, const NU: usize, const N: usize> {
    steps: [SVector<T, NU>; N],
}

impl<T: Real, const NU: usize, const N: usize> Plan<T, NU, N> {
    /// A plan with every step equal to `u`.
    pub fn filled(u: SVector<T, NU>) -> Self {
        Self { steps: [u; N] }
    }

    /// A plan from its steps.
    pub fn from_steps(steps: [SVector<T, NU>; N]) -> Self {
        Self { steps }
    }

    /// The steps.
    pub fn steps(&self) -> &[SVector<T, NU>; N] {
        &self.steps
    }

    /// The steps, mutably.
    pub fn steps_mut(&mut self) -> &mut [SVector<T, NU>; N] {
        &mut self.steps
    }

    /// Iterates over the steps.
    pub fn iter(&self) -> core::slice::Iter<'_, SVector<T, NU>> {
        self.steps.iter()
    }

    /// Iterates mutably over the steps.
    pub fn iter_mut(&mut self) -> core::slice::IterMut<'_, SVector<T, NU>> {
        self.steps.iter_mut()
    }

    /// The control to execute now, `u_0` (`None` only for an empty horizon).
    pub fn first(&self) -> Option<&SVector<T, NU>> {
        self.steps.first()
    }

    /// Step `i`, if `i < N`.
    pub fn get(&self, i: usize) -> Option<&SVector<T, NU>> {
        self.steps.get(i)
    }

    /// The warm start: removes `u_0`, moves `u_{i+1}` to `u_i` and appends `u_init`
    /// (Algorithm 1 lines 17-19). Returns the removed `u_0` (`u_init` for an empty horizon).
    ///
    /// ```
    /// use mppi_core::{Plan, nalgebra::SVector};
    /// let v = |x: f32| SVector::<f32, 1>::new(x);
    /// let mut plan = Plan::from_steps([v(1.0), v(2.0), v(3.0)]);
    /// assert_eq!(plan.shift(v(0.0)), v(1.0));
    /// assert_eq!(plan, Plan::from_steps([v(2.0), v(3.0), v(0.0)]));
    /// ```
    pub fn shift(&mut self, u_init: SVector<T, NU>) -> SVector<T, NU> {
        let first = self.steps.first().copied().unwrap_or(u_init);
        self.steps.rotate_left(1.min(N));
        if let Some(last) = self.steps.last_mut() {
            *last = u_init;
        }
        first
    }

    /// Flattens the plan step-major into `out` (`out[i * NU + j] = u_i[j]`); returns how many
    /// values were written (`min(out.len(), N * NU)`).
    pub fn write_flat(&self, out: &mut [T]) -> usize {
        let mut n = 0;
        for (o, v) in out.iter_mut().zip(self.steps.iter().flat_map(|u| u.iter())) {
            *o = *v;
            n += 1;
        }
        n
    }
}

impl<'a, T: Real, const NU: usize, const N: usize> IntoIterator for &'a Plan<T, NU, N> {
    type Item = &'a SVector<T, NU>;
    type IntoIter = core::slice::Iter<'a, SVector<T, NU>>;
    fn into_iter(self) -> Self::IntoIter {
        self.steps.iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shift_moves_every_entry_and_appends_u_init() {
        let v = |x: f64| SVector::<f64, 1>::new(x);
        let mut p = Plan::from_steps([v(0.0), v(1.0), v(2.0), v(3.0)]);
        let u0 = p.shift(v(-7.0));
        assert_eq!(u0, v(0.0));
        assert_eq!(p, Plan::from_steps([v(1.0), v(2.0), v(3.0), v(-7.0)]));
    }

    #[test]
    fn flat_layout_is_step_major() {
        let p = Plan::<f64, 2, 2>::from_steps([
            SVector::<f64, 2>::new(1.0, 2.0),
            SVector::<f64, 2>::new(3.0, 4.0),
        ]);
        let mut out = [0.0; 5];
        assert_eq!(p.write_flat(&mut out), 4);
        assert_eq!(out, [1.0, 2.0, 3.0, 4.0, 0.0]);
    }
}
