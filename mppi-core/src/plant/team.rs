//! Plants made of identical vehicles side by side, coupled only through the cost (Sec. IV's
//! teams): the per-vehicle view that lets the GPU engine give each vehicle of a rollout its own
//! invocation (Sec. V.A).

use super::{ModelScalar, Of, Plant};

/// Where vehicle `j`'s state `s` sits in the state of a team of `vehicles` vehicles of `nxv`
/// states each: every vehicle's first `leading` states, vehicle by vehicle, then the rest of
/// each, vehicle by vehicle (`leading = nxv` is plain stacking; a smaller `leading` keeps the
/// directly actuated states of every vehicle last, as Eq. 2 wants).
pub const fn team_state_index(
    vehicles: usize,
    nxv: usize,
    leading: usize,
    j: usize,
    s: usize,
) -> usize {
    if s < leading {
        leading * j + s
    } else {
        leading * vehicles + (nxv - leading) * j + (s - leading)
    }
}

/// A [`Plant`] of [`VEHICLES`](TeamPlant::VEHICLES) identical vehicles of `NXV` states and
/// `NUV` controls each (`NX = VEHICLES NXV`, `NU = VEHICLES NUV`; vehicle `j`'s controls are
/// `NUV j ..`, its states where [`team_state_index`] puts them), written a second time per
/// vehicle from the same pieces.
///
/// The contract, which each implementation should test against its [`Plant`] functions:
/// - each vehicle's dynamics read only its own state and controls: the plant's
///   [`vector_field`](Plant::vector_field) is [`vehicle_field`](TeamPlant::vehicle_field) for
///   every vehicle, side by side;
/// - the running and terminal costs are the sums of the vehicles' shares, in vehicle order (to
///   rounding), and the plant is terminated when any vehicle's
///   [`vehicle_terminated`](TeamPlant::vehicle_terminated) holds;
/// - a share reads its own vehicle's state and, of the others, only their positions: the first
///   three states of each vehicle, `team[l]` (its own included).
///
/// The vehicle index `j` arrives as a scalar (`0.0, 1.0, ..`): on the GPU it is the invocation's
/// vehicle, so a share that depends on it compares (`j.lt(..)`) and selects rather than
/// branching, and every vehicle of a rollout runs the same instructions.
pub trait TeamPlant<const NX: usize, const NU: usize, const NXV: usize, const NUV: usize>:
    Plant<NX, NU>
{
    /// Vehicles `M`.
    const VEHICLES: usize;
    /// Each vehicle's states that come first in the team's layout ([`team_state_index`]).
    const LEADING: usize = NXV;

    /// One vehicle's `dx/dt` under its controls `u`.
    fn vehicle_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; NXV], u: &[S; NUV], t: S)
    -> [S; NXV];

    /// One vehicle's step of length `dt`: explicit Euler on
    /// [`vehicle_field`](TeamPlant::vehicle_field), as [`Plant::step`]'s default.
    #[inline(always)]
    fn vehicle_step<S: ModelScalar>(
        p: &Of<Self, S>,
        x: &[S; NXV],
        u: &[S; NUV],
        t: S,
        dt: S,
    ) -> [S; NXV] {
        let f = Self::vehicle_field(p, x, u, t);
        let mut next = *x;
        for (n, d) in next.iter_mut().zip(f) {
            *n = d.mul_add(dt, *n);
        }
        next
    }

    /// Vehicle `j`'s share of the running cost at the end of step `step`, its state `x`, the
    /// team's positions `team`.
    fn vehicle_running<S: ModelScalar>(
        p: &Of<Self, S>,
        env: &Self::Env,
        j: S,
        x: &[S; NXV],
        team: &[[S; 3]],
        step: S,
    ) -> S;

    /// Vehicle `j`'s share of the terminal cost. Defaults to zero.
    #[inline(always)]
    fn vehicle_terminal<S: ModelScalar>(p: &Of<Self, S>, env: &Self::Env, j: S, x: &[S; NXV]) -> S {
        let _ = (p, env, j, x);
        S::constant(0.0)
    }

    /// Whether vehicle `j` ends the team's rollout at `x`, after `steps` steps. Defaults to
    /// never.
    #[inline(always)]
    fn vehicle_terminated<S: ModelScalar>(
        p: &Of<Self, S>,
        env: &Self::Env,
        j: S,
        x: &[S; NXV],
        team: &[[S; 3]],
        steps: S,
    ) -> S::Mask {
        let _ = (p, env, j, x, team, steps);
        S::never()
    }
}

/// Vehicle `j`'s states out of team plant `P`'s state `x`.
#[inline(always)]
pub fn vehicle_state<P, S, const NX: usize, const NU: usize, const NXV: usize, const NUV: usize>(
    x: &[S; NX],
    j: usize,
) -> [S; NXV]
where
    P: TeamPlant<NX, NU, NXV, NUV>,
    S: ModelScalar,
{
    let zero = S::constant(0.0);
    let mut v = [zero; NXV];
    for (s, e) in v.iter_mut().enumerate() {
        let k = team_state_index(P::VEHICLES, NXV, P::LEADING, j, s);
        *e = x.get(k).copied().unwrap_or(zero);
    }
    v
}

/// Vehicle `l`'s position (its first three states) for every vehicle of team plant `P` at `x`,
/// written to `out` (as many as fit).
#[inline(always)]
pub fn team_positions<P, S, const NX: usize, const NU: usize, const NXV: usize, const NUV: usize>(
    x: &[S; NX],
    out: &mut [[S; 3]],
) where
    P: TeamPlant<NX, NU, NXV, NUV>,
    S: ModelScalar,
{
    let zero = S::constant(0.0);
    for (l, o) in out.iter_mut().enumerate().take(P::VEHICLES) {
        for (s, e) in o.iter_mut().enumerate() {
            let k = team_state_index(P::VEHICLES, NXV, P::LEADING, l, s);
            *e = x.get(k).copied().unwrap_or(zero);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{NoEnvironment, Parameters, PlantCost, PlantParams};

    crate::parameters! {
        /// The toy team's one constant.
        pub struct PairParams / PairParamsOf {
            /// Each vehicle's drag [1/s].
            pub drag = 0.5,
        }
    }

    /// Two vehicles of four states each: position (3, leading) and a speed-like state driven
    /// by the one control, laid out positions first.
    #[derive(Default)]
    struct Pair(PairParams);

    impl PlantParams for Pair {
        type Params = PairParams;
        type Env = NoEnvironment;
        const NAME: &'static str = "pair";
        fn params(&self) -> &PairParams {
            &self.0
        }
        fn env(&self) -> &NoEnvironment {
            &NoEnvironment
        }
    }

    impl PlantCost<8> for Pair {
        fn running<S: ModelScalar>(_: &Of<Self, S>, _: &NoEnvironment, x: &[S; 8], _: S) -> S {
            x.iter().fold(S::constant(0.0), |a, v| a + *v * *v)
        }
    }

    impl Plant<8, 2> for Pair {
        const ACTUATED_START: usize = 6;
        fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 8], u: &[S; 2], t: S) -> [S; 8] {
            let mut dx = [S::constant(0.0); 8];
            for j in 0..2 {
                let v = vehicle_state::<Self, S, 8, 2, 4, 1>(x, j);
                let f = Self::vehicle_field(p, &v, &[u[j]], t);
                for (s, fs) in f.into_iter().enumerate() {
                    dx[team_state_index(2, 4, 3, j, s)] = fs;
                }
            }
            dx
        }
    }

    impl TeamPlant<8, 2, 4, 1> for Pair {
        const VEHICLES: usize = 2;
        const LEADING: usize = 3;
        fn vehicle_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 4], u: &[S; 1], t: S) -> [S; 4] {
            [x[3], x[3] * t, S::constant(1.0), u[0] - p.drag * x[3]]
        }
        fn vehicle_running<S: ModelScalar>(
            _: &Of<Self, S>,
            _: &NoEnvironment,
            _: S,
            x: &[S; 4],
            _: &[[S; 3]],
            _: S,
        ) -> S {
            x.iter().fold(S::constant(0.0), |a, v| a + *v * *v)
        }
    }

    /// The team state whose entry `k` is `k + 1`.
    fn counting() -> [f64; 8] {
        core::array::from_fn(|k| k as f64 + 1.0)
    }

    #[test]
    fn each_vehicle_reads_its_own_states_and_the_teams_positions() {
        let x = counting();
        // Positions first (3 per vehicle), then each vehicle's fourth state.
        assert_eq!(
            vehicle_state::<Pair, f64, 8, 2, 4, 1>(&x, 0),
            [1.0, 2.0, 3.0, 7.0]
        );
        assert_eq!(
            vehicle_state::<Pair, f64, 8, 2, 4, 1>(&x, 1),
            [4.0, 5.0, 6.0, 8.0]
        );
        let mut team = [[0.0; 3]; 3];
        team_positions::<Pair, f64, 8, 2, 4, 1>(&x, &mut team);
        // Only as many as there are vehicles; the third slot is left alone.
        assert_eq!(team, [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [0.0; 3]]);
    }

    #[test]
    fn the_default_vehicle_step_is_euler_on_the_field_and_the_default_shares_are_zero() {
        let p = PairParams::default().lift(|_, v| v);
        let x = [1.0, -2.0, 0.5, 3.0];
        let (t, dt) = (2.0, 0.1);
        let next = Pair::vehicle_step(&p, &x, &[4.0], t, dt);
        let f = Pair::vehicle_field(&p, &x, &[4.0], t);
        assert_eq!(f, [3.0, 6.0, 1.0, 2.5]);
        for s in 0..4 {
            assert!((next[s] - (x[s] + dt * f[s])).abs() < 1e-12, "state {s}");
        }
        // The whole team's step is the vehicles' steps side by side.
        let team = counting();
        let stepped = Pair::step(&p, &team, &[4.0, -1.0], t, dt);
        for j in 0..2 {
            let v = vehicle_state::<Pair, f64, 8, 2, 4, 1>(&team, j);
            let own = Pair::vehicle_step(&p, &v, &[[4.0, -1.0][j]], t, dt);
            for (s, o) in own.into_iter().enumerate() {
                assert!((stepped[team_state_index(2, 4, 3, j, s)] - o).abs() < 1e-12);
            }
        }
        let positions = [[0.0; 3]; 2];
        assert_eq!(Pair::vehicle_terminal(&p, &NoEnvironment, 1.0, &x), 0.0);
        assert!(!Pair::vehicle_terminated(
            &p,
            &NoEnvironment,
            0.0,
            &x,
            &positions,
            3.0
        ));
    }

    #[test]
    fn plain_stacking_puts_each_vehicle_in_one_block() {
        for j in 0..3 {
            for s in 0..5 {
                assert_eq!(team_state_index(3, 5, 5, j, s), 5 * j + s);
            }
        }
    }

    #[test]
    fn a_partitioned_layout_is_a_permutation_with_the_trailing_states_last() {
        // Three vehicles of 16 states, 12 leading (the quadrotor team's layout).
        let (m, nxv, lead) = (3, 16, 12);
        let mut seen = [false; 48];
        for j in 0..m {
            for s in 0..nxv {
                let k = team_state_index(m, nxv, lead, j, s);
                assert!(k < 48);
                assert!(!seen[k], "({j}, {s}) lands on {k} twice");
                seen[k] = true;
                if s >= lead {
                    assert!(k >= lead * m, "trailing state ({j}, {s}) at {k}");
                }
            }
        }
        assert!(seen.iter().all(|&s| s));
        assert_eq!(team_state_index(m, nxv, lead, 1, 2), 14);
        assert_eq!(team_state_index(m, nxv, lead, 2, 13), 36 + 8 + 1);
    }
}
