//! Tests of the parent module.
use super::*;
use crate::costs::quadrotor::ForestScene;
use crate::costs::team::TeamForestCost;
use crate::env::obstacles::{GridLayout, ObstacleGrid, Rect};
use crate::models::forest_flight::tests::{Scan, state, trunks};
use crate::models::quadrotor::Quadrotor;
use crate::models::team::Team;
use mppi_core::plant::PlantModel;
use mppi_core::{Cost, Dynamics};
use nalgebra::{SVector, Vector3};

type Three = TeamFlight<Scan, 3, 48, 12>;

#[test]
fn a_team_of_the_wrong_shape_is_refused() {
    let p = TeamFlightParams::formation(ForestFlightParams::default(), 3);
    assert!(TeamFlight::<(), 3, 48, 12>::new(p, ()).is_ok());
    let e = TeamFlight::<(), 3, 48, 8>::new(p, ()).unwrap_err();
    assert_eq!((e.vehicles, e.nx, e.nu), (3, 48, 8));
    assert!(e.to_string().contains("48 states and 12 controls"), "{e}");
    assert!(TeamFlight::<(), 0, 0, 0>::new(p, ()).is_err());
    let e = TeamFlight::<(), 10, 160, 40>::new(p, ()).unwrap_err();
    assert!(e.to_string().contains("1 to 9 quadrotors, not 10"), "{e}");
}

/// The parameter block: the vehicle's names, then the team's, each once, each value where
/// `lift` reads it.
#[test]
fn the_parameters_are_the_vehicles_then_the_teams_in_one_order() {
    let mut p = TeamFlightParams::formation(ForestFlightParams::default(), 9);
    p.separation_weight = 812.0;
    p.goals[7] = [41.0, -3.5, 2.25];
    let names = <TeamFlightParams as Parameters>::NAMES;
    let vehicle = <ForestFlightParams as Parameters>::NAMES;
    assert_eq!(names.len(), vehicle.len() + 2 + 27);
    assert_eq!(&names[..vehicle.len()], vehicle);
    for (i, a) in names.iter().enumerate() {
        assert!(!a.is_empty() && !names[..i].contains(a), "{a} twice");
    }
    let mut seen = Vec::new();
    let lifted = p.lift(|i, v| {
        seen.push(i);
        assert_eq!(p.value(i), Some(v), "parameter {i} ({})", names[i]);
        v
    });
    assert_eq!(seen, (0..names.len()).collect::<Vec<_>>());
    assert_eq!(p.value(names.len()), None);
    assert_eq!(lifted.vehicle, p.vehicle.lift(|_, v| v));
    assert_eq!(lifted.separation_weight, 812.0);
    assert_eq!(lifted.goals, p.goals);
    let at = |n: &str| names.iter().position(|x| *x == n).unwrap();
    assert_eq!(p.value(at("goal_7_y")), Some(-3.5));
    assert_eq!(p.value(at("separation_distance")), Some(1.0));
    // The formation: vehicle i to the goal plus its slot.
    assert_eq!(
        p.goals[4],
        [p.vehicle.goal_x - 2.0, p.vehicle.goal_y, p.vehicle.goal_z]
    );
}

/// The per-vehicle view is the team: the vehicles' fields side by side, the shares adding
/// up to `q` (to rounding), the team terminated when a vehicle is, on states with pairs in
/// the separation band and touching, a vehicle on the ground and one in a trunk.
#[test]
fn the_vehicles_shares_make_up_the_team() {
    use mppi_core::plant::{team_positions, vehicle_state};
    type P = TeamFlight<Scan, 3, 48, 12>;
    let mut params = TeamFlightParams::formation(ForestFlightParams::default().hover_relative(), 3);
    params.goals[2] = [30.0, 4.0, 1.0];
    let plant = P::new(params, Scan(trunks())).unwrap();
    let p = params.lift(|_, v| v);
    let team = Team::<f64, 3, 48, 12>::new(Quadrotor::default().hover_relative()).unwrap();
    let (mut touching, mut crashed) = (0, 0);
    for k in 0..80 {
        let s = f64::from(k);
        let lead = state(s);
        let mut second = state(s + 0.5);
        let gap = 0.9 * (s * 0.37).sin().abs() + 0.05;
        (second[0], second[1], second[2]) = (lead[0] + gap, lead[1], lead[2]);
        let mut third = state(s + 20.0);
        if k % 9 == 0 {
            third[2] = -0.05;
        }
        let x: [f64; 48] = team.stack(&[lead, second, third]).into();
        let u: [f64; 12] = core::array::from_fn(|i| 40.0 * (s + i as f64).sin());
        let t = 0.01 * s;
        let f = <P as Plant<48, 12>>::vector_field(&p, &x, &u, t);
        let mut positions = [[0.0; 3]; 3];
        team_positions::<P, f64, 48, 12, 16, 4>(&x, &mut positions);
        let step = f64::from(k % 7);
        let (mut q, mut any) = (0.0, false);
        for j in 0..3 {
            let v = vehicle_state::<P, f64, 48, 12, 16, 4>(&x, j);
            assert_eq!(positions[j], [v[0], v[1], v[2]]);
            let uj: [f64; 4] = core::array::from_fn(|c| u[4 * j + c]);
            let fj = P::vehicle_field(&p, &v, &uj, t);
            for (sv, fv) in fj.iter().enumerate() {
                assert_eq!(
                    *fv,
                    f[team_state_index(3, 16, 12, j, sv)],
                    "vehicle {j} state {sv}"
                );
            }
            let jf = j as f64;
            q += P::vehicle_running(&p, plant.env(), jf, &v, &positions, step);
            any |= P::vehicle_terminated(&p, plant.env(), jf, &v, &positions, step + 1.0);
        }
        let want = P::running(&p, plant.env(), &x, step);
        assert!((q - want).abs() <= 1e-12 * want.abs(), "{k}: {q} vs {want}");
        let done = P::terminated(&p, plant.env(), &x, step + 1.0);
        assert_eq!(any, done, "{k}");
        touching += usize::from(gap < 0.3);
        crashed += usize::from(done);
    }
    assert!(
        touching > 5 && crashed > touching,
        "{touching} touching, {crashed} crashed"
    );
}

/// A vehicle's goal out of the team's by its index as a number, as the GPU's vehicles read
/// it.
#[test]
fn each_vehicle_finds_its_own_goal() {
    let mut p = TeamFlightParams::formation(ForestFlightParams::default(), 9);
    for (j, g) in p.goals.iter_mut().enumerate() {
        *g = [j as f64, -(j as f64), 0.5 * j as f64];
    }
    let lifted = p.lift(|_, v| v);
    for j in 0..9 {
        assert_eq!(goal_of::<f64, 9>(&lifted, j as f64), p.goals[j]);
    }
    assert_eq!(goal_of::<f64, 3>(&lifted, 2.0), p.goals[2]);
}

#[test]
fn the_slots_are_rows_of_three_two_metres_apart() {
    assert_eq!(formation_slot(0, 1), (0.0, 0.0));
    assert_eq!(
        [0, 1, 2].map(|i| formation_slot(i, 3)),
        [(0.0, -2.0), (0.0, 0.0), (0.0, 2.0)]
    );
    assert_eq!(formation_slot(4, 9), (-2.0, 0.0));
    assert_eq!(formation_slot(8, 9), (-4.0, 2.0));
}

/// The plant is the hand-written team: `Team<f64>`'s vector field and `TeamForestCost`'s
/// cost and crash test over the f64 grid (the clearance looked up in f32 here), with pairs
/// inside the separation distance and touching.
#[test]
fn the_team_plant_is_the_team_and_its_forest_cost() {
    let list = trunks();
    let area = Rect {
        x_min: 0.0,
        x_max: 40.0,
        y_min: -6.0,
        y_max: 6.0,
    };
    let layout = GridLayout::covering(&area, 2.0);
    let mut starts = vec![0u32; layout.cells() + 1];
    let mut items = vec![0u32; list.len()];
    let grid = ObstacleGrid::build(layout, &list, 0.0, None, &mut starts, &mut items).unwrap();
    let params = TeamFlightParams::formation(ForestFlightParams::default().hover_relative(), 3);
    let team = Team::<f64, 3, 48, 12>::new(Quadrotor::default().hover_relative()).unwrap();
    let goals: [Vector3<f64>; 3] = core::array::from_fn(|i| Vector3::from(params.goals[i]));
    let cost = TeamForestCost::<f64, _, 3, 48>::new(ForestScene::new(grid), goals).unwrap();
    let model = PlantModel(Three::new(params, Scan(list.clone())).unwrap());
    let (mut near, mut touching) = (0, 0);
    for k in 0..60 {
        let s = f64::from(k);
        let lead = state(s);
        // The second vehicle close to the first (inside r_sep every time, touching now and
        // then), the third elsewhere.
        let mut second = state(s + 0.5);
        let gap = 0.9 * (s * 0.37).sin().abs() + 0.05;
        (second[0], second[1], second[2]) = (lead[0] + gap, lead[1], lead[2]);
        let x = team.stack(&[lead, second, state(s + 20.0)]);
        near += usize::from(gap < SEPARATION_DISTANCE);
        touching += usize::from(gap < 0.3);
        let u = SVector::<f64, 12>::from_fn(|i, _| 40.0 * (s + i as f64).sin());
        let (f, want) = (
            model.vector_field(&x, &u, 0.0),
            team.vector_field(&x, &u, 0.0),
        );
        for i in 0..48 {
            let tol = 1e-12 * (1.0 + want[i].abs());
            assert!(
                (f[i] - want[i]).abs() <= tol,
                "{i}: {} vs {}",
                f[i],
                want[i]
            );
        }
        let step = k as usize % 7;
        let (got, want) = (model.running(&x, step), cost.running(&x, step));
        assert!(
            (got - want).abs() <= 1e-4 * (1.0 + want.abs()),
            "{k}: {got} vs {want}"
        );
        assert_eq!(model.terminated(&x), cost.terminated(&x), "{k}");
        assert_eq!(
            model.terminated_at(&x, step),
            cost.terminated_at(&x, step),
            "{k}"
        );
    }
    assert!(
        near == 60 && touching > 5,
        "{near} near, {touching} touching"
    );
    // Any one vehicle on the ground ends the team's rollout.
    let mut low = state(3.0);
    low[2] = -0.01;
    let x = team.stack(&[state(1.0), state(21.0), low]);
    assert!(model.terminated(&x) && cost.terminated(&x));
}
