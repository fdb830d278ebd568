//! Tests of experiment files: parsing, defaults, and errors that name their field and line.

use super::*;

const GOOD: &str = r#"
scenario = "cartpole"

[controller]
rollouts = 100
nu = 1000.0
control_weight = [1.0]
noise_std = [0.01]

[sim]
duration = 2.0
"#;

#[test]
fn good_file_derives_lambda_from_r_and_sigma() {
    let e = Experiment::parse(GOOD, Path::new("x.toml")).unwrap();
    let p = e
        .mppi_params::<1>(
            50,
            SVector::repeat(-10.0),
            SVector::repeat(10.0),
            SVector::zeros(),
        )
        .unwrap();
    assert!((p.lambda - 1e-4).abs() < 1e-15);
    assert!((p.noise_cov[(0, 0)] - 1e-4).abs() < 1e-18);
    assert_eq!(e.sim_settings::<4>().unwrap().duration, 2.0);
}

#[test]
fn unknown_field_names_field_and_line() {
    let text = GOOD.replace("nu = 1000.0", "nu = 1000.0\nrolouts = 3");
    let err = Experiment::parse(&text, Path::new("bad.toml")).unwrap_err();
    let msg = err.to_string();
    assert_eq!(err.line, Some(7), "{msg}");
    assert!(
        msg.contains("rolouts") && msg.contains("bad.toml:7"),
        "{msg}"
    );
}

#[test]
fn wrong_type_names_the_line() {
    let text = GOOD.replace("rollouts = 100", "rollouts = \"many\"");
    let err = Experiment::parse(&text, Path::new("bad.toml")).unwrap_err();
    assert_eq!(err.line, Some(5), "{err}");
}

#[test]
fn type_errors_name_the_field_of_their_span() {
    let text = GOOD.replace("rollouts = 100", "rollouts = -5");
    let err = Experiment::parse(&text, Path::new("bad.toml")).unwrap_err();
    assert_eq!(
        (err.field.as_deref(), err.line),
        (Some("controller.rollouts"), Some(5)),
        "{err}"
    );
    assert!(
        err.to_string().contains("field `controller.rollouts`"),
        "{err}"
    );
    let src = "a = 1\n[sim] # x = 2\nduration = [\n  1,\n  \"x\",\n]\n";
    let at = |needle: &str| field_at(src, src.find(needle).unwrap());
    assert_eq!(at("1\n").as_deref(), Some("a"));
    assert_eq!(at("[sim]").as_deref(), Some("sim"));
    assert_eq!(at("\"x\"").as_deref(), Some("sim.duration"));
    assert_eq!(field_at("", 0), None);
}

#[test]
fn a_nan_or_disagreeing_lambda_next_to_control_weight_is_refused() {
    let params = |text: &str| {
        Experiment::parse(text, Path::new("f.toml"))
            .unwrap()
            .mppi_params::<1>(
                50,
                SVector::repeat(-10.0),
                SVector::repeat(10.0),
                SVector::zeros(),
            )
    };
    for lambda in ["nan", "inf", "-1e-4", "0.0"] {
        let text = GOOD.replace(
            "control_weight",
            &format!("lambda = {lambda}\ncontrol_weight"),
        );
        let err = params(&text).unwrap_err();
        assert_eq!(
            err.field.as_deref(),
            Some("controller.lambda"),
            "{lambda}: {err}"
        );
    }
    let agreeing = GOOD.replace("control_weight", "lambda = 1e-4\ncontrol_weight");
    assert!(params(&agreeing).is_ok());
}

#[test]
fn semantic_errors_name_field_and_line() {
    let cases = [
        ("nu = 1000.0", "nu = -1.0", "controller.nu", 6),
        (
            "noise_std = [0.01]",
            "noise_std = [0.01, 0.02]",
            "controller.noise_std",
            8,
        ),
        (
            "control_weight = [1.0]",
            "control_weight = [1.0]\nlambda = 0.5",
            "controller.lambda",
            8,
        ),
        ("duration = 2.0", "duration = 0.0", "sim.duration", 11),
        (
            "duration = 2.0",
            "duration = 2.0\niterations = 0",
            "sim.iterations",
            12,
        ),
        (
            "noise_std = [0.01]",
            "noise_std = [0.01]\nsmoothing_order = 2",
            "controller.smoothing_order",
            9,
        ),
        (
            "noise_std = [0.01]",
            "noise_std = [0.01]\nsmoothing_window = 4",
            "controller.smoothing_window",
            9,
        ),
    ];
    for (from, to, field, line) in cases {
        let e = Experiment::parse(&GOOD.replace(from, to), Path::new("f.toml")).unwrap();
        let err = e
            .mppi_params::<1>(
                50,
                SVector::repeat(-10.0),
                SVector::repeat(10.0),
                SVector::zeros(),
            )
            .err()
            .or_else(|| e.sim_settings::<4>().err())
            .or_else(|| e.passes().err())
            .unwrap();
        assert_eq!(err.field.as_deref(), Some(field), "{err}");
        assert_eq!(err.line, Some(line), "{err}");
    }
    let e = Experiment::parse(
        &GOOD.replace("[sim]", "[sim]\nprocess_noise = [1.0]"),
        Path::new("f.toml"),
    )
    .unwrap();
    assert_eq!(
        e.sim_settings::<4>().unwrap_err().field.as_deref(),
        Some("sim.process_noise")
    );
    let e = Experiment::parse(
        &GOOD.replace("rollouts = 100", "rollouts = 100\nhorizon_steps = 10"),
        Path::new("f.toml"),
    )
    .unwrap();
    let err = e
        .mppi_params::<1>(
            50,
            SVector::repeat(-10.0),
            SVector::repeat(10.0),
            SVector::zeros(),
        )
        .unwrap_err();
    assert_eq!(err.field.as_deref(), Some("controller.horizon_steps"));
}
