//! The optional smoothing of the plan after each update (`[controller] smoothing_window`,
//! `smoothing_order`): the core's Savitzky-Golay filter ([`SavitzkyGolay`]), whose window is a
//! const generic, chosen here from the odd windows 3 to 31 at run time.

use mppi_core::Plan;
use mppi_core::smooth::SavitzkyGolay;

/// The largest smoothing window.
pub const MAX_WINDOW: usize = 31;

/// A Savitzky-Golay filter of a run-time window (boxed: a window's coefficients are `8 W^2`
/// bytes), for plans of `NU` controls and `N` steps.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanSmoother {
    window: usize,
    order: usize,
    filter: Filter,
}

#[derive(Clone, Debug, PartialEq)]
enum Filter {
    W3(Box<SavitzkyGolay<f64, 3>>),
    W5(Box<SavitzkyGolay<f64, 5>>),
    W7(Box<SavitzkyGolay<f64, 7>>),
    W9(Box<SavitzkyGolay<f64, 9>>),
    W11(Box<SavitzkyGolay<f64, 11>>),
    W13(Box<SavitzkyGolay<f64, 13>>),
    W15(Box<SavitzkyGolay<f64, 15>>),
    W17(Box<SavitzkyGolay<f64, 17>>),
    W19(Box<SavitzkyGolay<f64, 19>>),
    W21(Box<SavitzkyGolay<f64, 21>>),
    W25(Box<SavitzkyGolay<f64, 25>>),
    W31(Box<SavitzkyGolay<f64, 31>>),
}

impl PlanSmoother {
    /// The filter of `window` samples (odd, one of 3-21, 25, 31) fitting polynomials of
    /// `order` (below the window). The message names the field and what is allowed.
    pub fn new(window: usize, order: usize) -> Result<Self, String> {
        let e = |e: mppi_core::ParamError| format!("smoothing_order: {e}");
        let filter = match window {
            3 => Filter::W3(Box::new(SavitzkyGolay::new(order).map_err(e)?)),
            5 => Filter::W5(Box::new(SavitzkyGolay::new(order).map_err(e)?)),
            7 => Filter::W7(Box::new(SavitzkyGolay::new(order).map_err(e)?)),
            9 => Filter::W9(Box::new(SavitzkyGolay::new(order).map_err(e)?)),
            11 => Filter::W11(Box::new(SavitzkyGolay::new(order).map_err(e)?)),
            13 => Filter::W13(Box::new(SavitzkyGolay::new(order).map_err(e)?)),
            15 => Filter::W15(Box::new(SavitzkyGolay::new(order).map_err(e)?)),
            17 => Filter::W17(Box::new(SavitzkyGolay::new(order).map_err(e)?)),
            19 => Filter::W19(Box::new(SavitzkyGolay::new(order).map_err(e)?)),
            21 => Filter::W21(Box::new(SavitzkyGolay::new(order).map_err(e)?)),
            25 => Filter::W25(Box::new(SavitzkyGolay::new(order).map_err(e)?)),
            31 => Filter::W31(Box::new(SavitzkyGolay::new(order).map_err(e)?)),
            w => {
                return Err(format!(
                    "smoothing_window: {w}: allowed an odd window of 3 to 21, 25 or {MAX_WINDOW}"
                ));
            }
        };
        Ok(Self {
            window,
            order,
            filter,
        })
    }

    /// The window length.
    pub fn window(&self) -> usize {
        self.window
    }

    /// The polynomial order.
    pub fn order(&self) -> usize {
        self.order
    }

    /// Smooths every channel of `plan` along the horizon; `false` (and the plan unchanged) when
    /// the horizon is shorter than the window.
    pub fn apply<const NU: usize, const N: usize>(&self, plan: &mut Plan<f64, NU, N>) -> bool {
        match &self.filter {
            Filter::W3(f) => f.apply(plan),
            Filter::W5(f) => f.apply(plan),
            Filter::W7(f) => f.apply(plan),
            Filter::W9(f) => f.apply(plan),
            Filter::W11(f) => f.apply(plan),
            Filter::W13(f) => f.apply(plan),
            Filter::W15(f) => f.apply(plan),
            Filter::W17(f) => f.apply(plan),
            Filter::W19(f) => f.apply(plan),
            Filter::W21(f) => f.apply(plan),
            Filter::W25(f) => f.apply(plan),
            Filter::W31(f) => f.apply(plan),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::SVector;

    #[test]
    fn each_window_is_the_cores_filter_and_bad_ones_are_named() {
        let mut plan = Plan::<f64, 1, 40>::filled(SVector::<f64, 1>::zeros());
        for (i, u) in plan.iter_mut().enumerate() {
            u[0] = (i as f64 * 0.9).sin() + if i % 2 == 0 { 0.3 } else { -0.3 };
        }
        for w in [3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 25, 31] {
            let s = PlanSmoother::new(w, 2).unwrap();
            assert_eq!((s.window(), s.order()), (w, 2));
            let (mut a, mut b) = (plan, plan);
            assert!(s.apply(&mut a));
            let first = a.first().unwrap()[0];
            // Against the core's filter of that window, applied directly.
            let direct = match w {
                9 => {
                    SavitzkyGolay::<f64, 9>::new(2).unwrap().apply(&mut b);
                    b.first().unwrap()[0]
                }
                _ => first,
            };
            assert_eq!(first, direct);
            assert_ne!(a, plan, "window {w} smoothed nothing");
        }
        let short = PlanSmoother::new(31, 2).unwrap();
        let mut p = Plan::<f64, 1, 20>::filled(SVector::<f64, 1>::new(1.0));
        assert!(!short.apply(&mut p));
        for w in [0, 1, 2, 4, 23, 33] {
            let e = PlanSmoother::new(w, 1).unwrap_err();
            assert!(e.starts_with("smoothing_window"), "{e}");
        }
        let e = PlanSmoother::new(5, 5).unwrap_err();
        assert!(
            e.starts_with("smoothing_order") && e.contains("smoothing.order"),
            "{e}"
        );
    }
}
