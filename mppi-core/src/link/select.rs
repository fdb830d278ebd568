//! Choosing the largest-weight rollouts for a top-n answer.

use crate::update::Weights;

/// The result of [`select_top`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TopSelection {
    /// Pairs written to the front of the output.
    pub count: usize,
    /// The normalised weight mass of the rollouts not selected, in `[0, 1]`.
    pub dropped_mass: f32,
    /// The smallest finite cost (`+inf` when none is finite).
    pub min_cost: f32,
    /// Costs that were NaN or infinite (never selected).
    pub non_finite: u32,
}

/// Picks the `out.len()` largest-weight rollouts of `costs` (the smallest costs), largest weight
/// first, as `(index, cost)` pairs, and the weight mass `sum_{k not picked} w_k` of the rest, with
/// `w_k = exp(-(c_k - min)/lambda) / sum` from [`Weights::relative`] in `f64` (an unusable
/// `lambda` gives every weight 0 and `dropped_mass` 0). `O(K * n)`, no allocation.
pub fn select_top(costs: &[f32], lambda: f32, out: &mut [(u32, f32)]) -> TopSelection {
    let min = costs
        .iter()
        .filter(|c| c.is_finite())
        .fold(f32::INFINITY, |m, c| m.min(*c));
    let non_finite = costs.iter().filter(|c| !c.is_finite()).count() as u32;
    // The core's weight formula and cutoff, in f64 (the mass of many small weights).
    let weights = Weights::new(f64::from(lambda));
    let weight = |c: f32| {
        if weights.accepts(f64::from(c)) {
            weights.relative(f64::from(c), f64::from(min))
        } else {
            0.0
        }
    };
    let total: f64 = costs.iter().map(|c| weight(*c)).sum();
    // Insertion into a sorted (ascending cost) prefix of `out`.
    let mut count = 0usize;
    for (k, &c) in costs.iter().enumerate() {
        if !c.is_finite() {
            continue;
        }
        let pos = out
            .get(..count)
            .unwrap_or(&[])
            .iter()
            .position(|(_, oc)| c < *oc)
            .unwrap_or(count);
        if pos >= out.len() {
            continue;
        }
        let end = (count + 1).min(out.len());
        // Shift pos..end-1 up by one (the last one falls off when full), then insert.
        for j in (pos + 1..end).rev() {
            let prev = out.get(j - 1).copied().unwrap_or((0, 0.0));
            if let Some(d) = out.get_mut(j) {
                *d = prev;
            }
        }
        if let Some(d) = out.get_mut(pos) {
            *d = (k as u32, c);
        }
        count = end;
    }
    let kept: f64 = out
        .get(..count)
        .unwrap_or(&[])
        .iter()
        .map(|(_, c)| weight(*c))
        .sum();
    let dropped = if total > 0.0 {
        ((total - kept) / total).max(0.0)
    } else {
        0.0
    };
    TopSelection {
        count,
        dropped_mass: dropped as f32,
        min_cost: min,
        non_finite,
    }
}
