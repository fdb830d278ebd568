//! The generator's unit tests: no GPU needed (naga validates the generated module).
use super::symbolic::literal;
use super::*;
use mppi_core::plant::ModelScalar;
use mppi_core::plant::{Environment, NoEnvironment, Of, PlantCost, Query, TeamPlant};

mppi_core::parameters! {
    /// A pendulum on a cart, reduced.
    pub struct PendParams / PendParamsOf {
        /// Gravity over length.
        pub g_over_l = 9.81,
        /// Damping.
        pub damping = 0.1,
    }
}

#[derive(Clone, Debug, Default)]
struct Pend(PendParams);

impl PlantParams for Pend {
    type Params = PendParams;
    type Env = NoEnvironment;
    const NAME: &'static str = "pend";
    fn params(&self) -> &PendParams {
        &self.0
    }
    fn env(&self) -> &NoEnvironment {
        &NoEnvironment
    }
}

impl PlantCost<2> for Pend {
    const CAN_TERMINATE: bool = true;
    fn running<S: ModelScalar>(_p: &Of<Self, S>, _env: &NoEnvironment, x: &[S; 2], step: S) -> S {
        let up = S::constant(1.0) + x[0].sincos().1;
        up * up + S::constant(-1e-30) * step + S::constant(3.4e38) * x[1]
    }
    fn terminated<S: ModelScalar>(
        _p: &Of<Self, S>,
        _env: &NoEnvironment,
        x: &[S; 2],
        _steps: S,
    ) -> S::Mask {
        let a = x[0].abs();
        a.gt(S::constant(4.0)) | !(a.lt(S::constant(5.0)) & S::never())
    }
}

impl Plant<2, 1> for Pend {
    fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 2], u: &[S; 1], _t: S) -> [S; 2] {
        // The second sincos of the same angle: one `sin` in the WGSL.
        let (sin, _) = x[0].sincos();
        let (_, cos) = x[0].sincos();
        let sat = S::select(u[0].gt(cos), cos, u[0].clamp_to(-cos, cos));
        [x[1], sat - p.g_over_l * sin - p.damping * x[1]]
    }
}

/// A plant whose step leaves a state as it is and uses a non-finite constant if asked.
#[derive(Clone, Debug, Default)]
struct Odd<const BAD: bool>(PendParams);

impl<const BAD: bool> PlantParams for Odd<BAD> {
    type Params = PendParams;
    type Env = NoEnvironment;
    const NAME: &'static str = "odd";
    fn params(&self) -> &PendParams {
        &self.0
    }
    fn env(&self) -> &NoEnvironment {
        &NoEnvironment
    }
}

impl<const BAD: bool> PlantCost<2> for Odd<BAD> {
    fn running<S: ModelScalar>(_p: &Of<Self, S>, _env: &NoEnvironment, x: &[S; 2], _step: S) -> S {
        x[0] * S::constant(if BAD { f64::INFINITY } else { 2.0 })
    }
}

impl<const BAD: bool> Plant<2, 1> for Odd<BAD> {
    fn vector_field<S: ModelScalar>(_: &Of<Self, S>, x: &[S; 2], _: &[S; 1], _: S) -> [S; 2] {
        [x[0], x[1]]
    }
    fn step<S: ModelScalar>(_: &Of<Self, S>, x: &[S; 2], _: &[S; 1], _: S, _: S) -> [S; 2] {
        [x[0], x[0]]
    }
}

/// Two lookups in a table of `f32`s: `grid[0] * a + b` and `grid[1] - a`.
#[derive(Clone)]
struct Table([f32; 2]);

impl Environment for Table {
    const WGSL: &'static str = "fn table_two(a: f32, b: f32) -> f32 { return grid[0] * a + b; }
fn table_one(a: f32) -> f32 { return grid[1] - a; }";
    fn grid(&self, push: &mut dyn FnMut(f32)) {
        self.0.iter().for_each(|&v| push(v));
    }
}

impl Query<2> for Table {
    const WGSL_NAME: &'static str = "table_two";
    fn query(&self, [a, b]: [f32; 2]) -> f32 {
        self.0[0] * a + b
    }
}

impl Query<1> for Table {
    const WGSL_NAME: &'static str = "table_one";
    fn query(&self, [a]: [f32; 1]) -> f32 {
        self.0[1] - a
    }
}

/// A plant whose cost and crash test look up its [`Table`].
#[derive(Clone)]
struct Looks(PendParams, Table);

impl PlantParams for Looks {
    type Params = PendParams;
    type Env = Table;
    const NAME: &'static str = "looks";
    fn params(&self) -> &PendParams {
        &self.0
    }
    fn env(&self) -> &Table {
        &self.1
    }
}

impl PlantCost<2> for Looks {
    const CAN_TERMINATE: bool = true;
    fn running<S: ModelScalar>(_p: &Of<Self, S>, env: &Table, x: &[S; 2], _step: S) -> S {
        S::query(env, [x[0], x[1]]) + S::query(env, [x[0], x[1]])
    }
    fn terminated<S: ModelScalar>(_p: &Of<Self, S>, env: &Table, x: &[S; 2], _steps: S) -> S::Mask {
        S::query(env, [x[1]]).lt(S::constant(0.0))
    }
}

impl Plant<2, 1> for Looks {
    fn vector_field<S: ModelScalar>(_: &Of<Self, S>, x: &[S; 2], u: &[S; 1], _: S) -> [S; 2] {
        [x[1], u[0]]
    }
}

fn naga_validate(model: &str) -> Result<(), String> {
    use wgpu::naga;
    let src = format!(
        "const NX: u32 = 2u;\nconst NU: u32 = 1u;\n{model}\n\
         @group(0) @binding(4) var<storage, read> params: Params;\n\
         @group(0) @binding(5) var<storage, read> grid: array<f32>;\n\
         @group(0) @binding(1) var<storage, read_write> out: array<f32>;\n\
         @compute @workgroup_size(1) fn main() {{\n\
         var x = array<f32, NX>();\n\
         model_step(&x, array<f32, NU>(), 0.0, 0.01);\n\
         out[0] = model_running(&x, 3u) + model_terminal(&x) + select(0.0, 1.0, model_terminated(&x, 0u));\n\
         }}\n"
    );
    let module = naga::front::wgsl::parse_str(&src).map_err(|e| e.emit_to_string(&src))?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module)
    .map_err(|e| e.emit_to_string(&src))?;
    Ok(())
}

#[test]
fn one_sin_for_two_sincos_and_valid_wgsl() {
    let m = WgslPlant::new(Pend::default()).unwrap();
    let src = m.wgsl_source();
    eprintln!("{src}");
    let step = src.split("fn model_running").next().unwrap();
    assert_eq!(step.matches("sin(").count(), 1, "{src}");
    assert_eq!(step.matches("cos(").count(), 1, "{src}");
    assert!(src.contains("struct Params {\n    g_over_l: f32,\n    damping: f32,\n}"));
    assert!(src.contains("select("));
    assert!(src.contains("(-1e-30f)"), "{src}");
    naga_validate(src).unwrap();
    let p = GpuModel::<2, 1>::params(&m);
    assert_eq!(&p[..3], &[9.81f32, 0.1, 0.0]);
}

#[test]
fn an_unchanged_state_is_not_written_and_no_crash_test_is_false() {
    let m = WgslPlant::new(Odd::<false>::default()).unwrap();
    let src = m.wgsl_source();
    assert!(!src.contains("(*x)[0] ="), "{src}");
    assert!(src.contains("(*x)[1] = e0;"), "{src}");
    assert!(src.contains("-> bool {\n    return false;\n}"), "{src}");
    naga_validate(src).unwrap();
}

#[test]
fn a_query_is_a_call_of_the_environments_wgsl_which_reads_its_grid() {
    let m = WgslPlant::new(Looks(PendParams::default(), Table([2.0, -3.0]))).unwrap();
    let src = m.wgsl_source();
    // The environment's source once, before the model's functions.
    assert_eq!(src.matches("fn table_two(").count(), 1, "{src}");
    assert!(src.find("fn table_one(").unwrap() < src.find("fn model_step").unwrap());
    // Two identical queries are one call; the crash test calls the other query.
    let running = src.split("fn model_running").nth(1).unwrap();
    let running = running.split("fn model_terminal").next().unwrap();
    assert_eq!(running.matches("table_two(e0, e1)").count(), 1, "{src}");
    let crash = src.split("fn model_terminated").nth(1).unwrap();
    assert!(crash.contains("table_one(e0)"), "{src}");
    naga_validate(src).unwrap();
    assert_eq!(GpuModel::<2, 1>::grid(&m), vec![2.0, -3.0]);
    // Without an environment: no grid, no query source.
    let plain = WgslPlant::new(Pend::default()).unwrap();
    assert!(GpuModel::<2, 1>::grid(&plain).is_empty());
    assert!(!plain.wgsl_source().contains("environment"));
}

#[test]
fn literals_round_trip() {
    for v in [
        0.1f32,
        -1e-30,
        3.4e38,
        -3.4e38,
        1.0,
        9.81,
        0.0,
        -0.0,
        f32::MIN_POSITIVE,
        1e-45,
        16777217.0,
        1e16,
        f32::MAX,
    ] {
        let lit = literal(v).unwrap();
        let body = lit.trim_start_matches("(-").trim_end_matches(')');
        assert!(body.contains(['.', 'e']), "{lit}");
        let body = body.strip_suffix('f').unwrap();
        let back: f32 = body.parse().unwrap();
        let back = if lit.starts_with("(-") { -back } else { back };
        assert_eq!(back.to_bits(), v.to_bits(), "{v} -> {lit}");
    }
    assert_eq!(literal(f32::NAN), None);
    assert_eq!(literal(f32::INFINITY), None);
    assert_eq!(literal(f32::NEG_INFINITY), None);
}

#[test]
fn non_finite_constants_and_parameters_are_refused() {
    let e = WgslPlant::new(Odd::<true>::default()).unwrap_err();
    assert!(
        matches!(&e, GpuError::Shader(s) if s.contains("odd") && s.contains("inf")),
        "{e}"
    );
    // Beyond f32::MAX is infinite once rounded.
    let mut bad = Pend::default();
    bad.0.damping = 1e39;
    let e = WgslPlant::new(bad.clone()).unwrap_err();
    assert!(
        matches!(&e, GpuError::Config(s) if s.contains("damping")),
        "{e}"
    );
    bad.0.damping = f64::NAN;
    let mut m = WgslPlant::new(Pend::default()).unwrap();
    assert!(m.set_plant(bad).is_err());
    // A failed recording leaves no trace in the next one.
    assert!(WgslPlant::new(Odd::<false>::default()).is_ok());
}

/// Two vehicles of four states (position, speed) and two controls, each to its own goal, with
/// a penalty and a crash when they come close.
#[derive(Clone, Debug, Default)]
struct Pair<const M: usize>(PendParams);

impl<const M: usize> PlantParams for Pair<M> {
    type Params = PendParams;
    type Env = NoEnvironment;
    const NAME: &'static str = "pair";
    fn params(&self) -> &PendParams {
        &self.0
    }
    fn env(&self) -> &NoEnvironment {
        &NoEnvironment
    }
}

impl<const M: usize> Pair<M> {
    fn share<S: ModelScalar>(p: &Of<Self, S>, j: S, x: &[S; 4], team: &[[S; 3]]) -> (S, S::Mask) {
        let goal = S::select(j.gt(S::constant(0.5)), p.g_over_l, p.damping);
        let mut q = (x[0] - goal) * (x[0] - goal);
        let mut hit = x[2].lt(S::constant(0.0));
        for (l, o) in team.iter().enumerate() {
            let d = (x[0] - o[0]) * (x[0] - o[0]) + (x[1] - o[1]) * (x[1] - o[1]);
            let close = d.lt(S::constant(0.25));
            let l = S::constant(l as f64);
            q = q + S::select(j.lt(l) & close, S::constant(100.0), S::constant(0.0));
            hit = hit | (close & (j.lt(l) | j.gt(l)));
        }
        (q, hit)
    }
}

impl<const M: usize> PlantCost<8> for Pair<M> {
    const CAN_TERMINATE: bool = true;
    fn running<S: ModelScalar>(p: &Of<Self, S>, _: &NoEnvironment, x: &[S; 8], _: S) -> S {
        let team = [[x[0], x[1], x[2]], [x[4], x[5], x[6]]];
        let a = Self::share(p, S::constant(0.0), &[x[0], x[1], x[2], x[3]], &team).0;
        a + Self::share(p, S::constant(1.0), &[x[4], x[5], x[6], x[7]], &team).0
    }
}

impl<const M: usize> Plant<8, 4> for Pair<M> {
    fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 8], u: &[S; 4], t: S) -> [S; 8] {
        let a = Self::vehicle_field(p, &[x[0], x[1], x[2], x[3]], &[u[0], u[1]], t);
        let b = Self::vehicle_field(p, &[x[4], x[5], x[6], x[7]], &[u[2], u[3]], t);
        [a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]]
    }
}

impl<const M: usize> TeamPlant<8, 4, 4, 2> for Pair<M> {
    const VEHICLES: usize = M;
    fn vehicle_field<S: ModelScalar>(_: &Of<Self, S>, x: &[S; 4], u: &[S; 2], _: S) -> [S; 4] {
        [x[3], u[0], u[1], -x[3]]
    }
    fn vehicle_running<S: ModelScalar>(
        p: &Of<Self, S>,
        _: &NoEnvironment,
        j: S,
        x: &[S; 4],
        team: &[[S; 3]],
        _: S,
    ) -> S {
        Self::share(p, j, x, team).0
    }
    fn vehicle_terminated<S: ModelScalar>(
        p: &Of<Self, S>,
        _: &NoEnvironment,
        j: S,
        x: &[S; 4],
        team: &[[S; 3]],
        _: S,
    ) -> S::Mask {
        Self::share(p, j, x, team).1
    }
}

/// The per-vehicle functions as the engine's per-vehicle launch declares and calls them.
fn naga_validate_vehicles(block: &VehicleBlock) -> Result<(), String> {
    use wgpu::naga;
    let src = format!(
        "const NX: u32 = 8u;\nconst NU: u32 = 4u;\nconst M: u32 = {}u;\nconst NXV: u32 = {}u;\n\
         const NUV: u32 = {}u;\n{}\n\
         @group(0) @binding(4) var<storage, read> params: Params;\n\
         @group(0) @binding(5) var<storage, read> grid: array<f32>;\n\
         @group(0) @binding(1) var<storage, read_write> out: array<f32>;\n\
         var<private> pos: array<vec3<f32>, M>;\n\
         fn team_position(l: u32) -> vec3<f32> {{ return pos[l]; }}\n\
         @compute @workgroup_size(1) fn main() {{\n\
         var x = array<f32, NXV>();\n\
         vehicle_step(&x, array<f32, NUV>(), 0.0, 0.01);\n\
         let j = vehicle_index(1u, 2u);\n\
         out[j] = vehicle_running(1u, &x, 3u) + vehicle_terminal(0u, &x)\n\
             + select(0.0, 1.0, vehicle_terminated(1u, &x, 4u));\n\
         }}\n",
        block.vehicles, block.nxv, block.nuv, block.wgsl
    );
    let module = naga::front::wgsl::parse_str(&src).map_err(|e| e.emit_to_string(&src))?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module)
    .map_err(|e| e.emit_to_string(&src))?;
    Ok(())
}

#[test]
fn a_team_gets_its_vehicles_functions_reading_the_index_and_the_others_positions() {
    let team = WgslPlant::team(Pair::<2>::default()).unwrap();
    // The whole team per rollout is what `new` generates.
    let whole = WgslPlant::new(Pair::<2>::default()).unwrap();
    assert_eq!(team.wgsl_source(), whole.wgsl_source());
    assert_eq!(GpuModel::<8, 4>::vehicles(&whole), None);
    let block = GpuModel::<8, 4>::vehicles(&team).unwrap();
    assert_eq!((block.vehicles, block.nxv, block.nuv), (2, 4, 2));
    let src = &block.wgsl;
    eprintln!("{src}");
    for want in [
        "f32(j)",
        "let team_p1 = team_position(1u);",
        "team_p0.x",
        "team_p1.y",
        "fn vehicle_index(j: u32, s: u32) -> u32",
        "return 4u * j + s;",
        "struct Params {",
    ] {
        assert!(src.contains(want), "{want} missing:\n{src}");
    }
    // The step writes each of the vehicle's four states once, after reading them.
    let step = src.split("fn vehicle_running").next().unwrap();
    let writes = step.lines().filter(|l| l.starts_with("    (*x)[")).count();
    assert_eq!(writes, 4, "{step}");
    naga_validate_vehicles(&block).unwrap();
}

#[test]
fn a_team_whose_vehicles_do_not_make_up_the_plant_is_refused() {
    let e = WgslPlant::team(Pair::<3>::default()).unwrap_err();
    assert!(
        matches!(&e, GpuError::Shader(s) if s.contains("pair") && s.contains("3 vehicles")),
        "{e}"
    );
}
