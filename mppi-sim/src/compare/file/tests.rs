use super::*;

fn parse(text: &str) -> Result<Comparison, String> {
    ComparisonFile::parse(text)
        .map(|f| f.settings)
        .map_err(|e| e.to_string())
}

/// The averaging controller's keys, each set away from its default, and the settings they give.
const AVERAGING: &str = "ess_fraction = 0.03\nsmoothing_window = 9\nsmoothing_order = 3\n\
                         noise_correlation = 0.4\ncontrol_rate_weight = 0.2\n\
                         weights = \"per-vehicle\"\n";

fn averaging(engine: &str, iterations: usize) -> ControllerSettings {
    ControllerSettings {
        ess_fraction: Some(0.03),
        engine: engine.into(),
        iterations,
        smoothing_window: Some(9),
        smoothing_order: 3,
        noise_correlation: 0.4,
        control_rate_weight: 0.2,
        weights: Weights::PerVehicle,
    }
}

#[test]
fn every_key_of_the_race_car_reaches_its_own_setting() {
    let text = format!(
        "comparison = \"fig4-5\"\nengine = \"cpu\"\n\
         [grid]\nnu = [7.0, 8.0]\nrollouts = [11, 12]\nseeds = 13\n\
         [controller]\nlambda = 0.5\nnoise_std = [0.01, 0.02]\nsteer_max = 0.4\nforce_max = 50.0\n\
         dt = 0.01\n{AVERAGING}\
         [sim]\nduration = 3.0\nsubsteps = 5\ninitial_state = [1, 2, 3, 4, 5, 6, 7, 8]\n\
         iterations = 2\n\
         [ddp]\niterations = 6\n\
         [output]\ncap = 30.0\ndir = \"somewhere\"\n"
    );
    let expected = RaceConfig {
        kind: "fig4-5".into(),
        duration: 3.0,
        dt: 0.01,
        plant_substeps: 5,
        lambda: 0.5,
        sigma_steer: 0.01,
        sigma_force: 0.02,
        steer_max: 0.4,
        force_max: 50.0,
        x0: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0],
        nu: vec![7.0, 8.0],
        rollouts: vec![11, 12],
        seeds: 13,
        ddp_iterations: 6,
        cap: 30.0,
        controller: averaging("cpu", 2),
    };
    let file = ComparisonFile::parse(&text).unwrap();
    assert_eq!(file.settings, Comparison::Race(expected));
    assert_eq!(file.output, Some(PathBuf::from("somewhere")));
}

#[test]
fn every_key_of_the_forest_reaches_its_own_setting() {
    let text = format!(
        "comparison = \"fig7-8\"\nengine = \"batch\"\n\
         [grid]\nspacings = [2.5, 6.0]\nseeds = 4\n\
         [controller]\nrollouts = 77\nnu = 3.0\nlambda = 0.2\nnoise_std = [40.0]\n\
         collective = 0.5\nrpm_max = 5000.0\ndt = 0.01\n{AVERAGING}\
         [sim]\nduration = 12.0\nsubsteps = 3\niterations = 4\n\
         [ddp]\niterations = 2\n\
         [forest]\nlength = 25.0\n\
         [output]\npath_spacing = 6.0\n"
    );
    let expected = ForestExperiment {
        kind: "fig7-8".into(),
        spacings: vec![2.5, 6.0],
        forests: 4,
        length: 25.0,
        time_limit: 12.0,
        dt: 0.01,
        plant_substeps: 3,
        rollouts: 77,
        nu: 3.0,
        lambda: 0.2,
        sigma_rpm: 40.0,
        rpm_max: 5000.0,
        ddp_iterations: 2,
        path_spacing: 6.0,
        collective: 0.5,
        controller: averaging("batch", 4),
    };
    assert_eq!(parse(&text).unwrap(), Comparison::Forest(expected));
}

#[test]
fn every_key_of_the_teams_reaches_its_own_setting() {
    let text = format!(
        "comparison = \"fig9-10\"\nengine = \"gpu\"\n\
         [grid]\nteams = [9]\nrollouts = [300, 6000]\nspeeds = [3.0]\nseeds = 20\n\
         [controller]\nnu = 1.5\nlambda = 0.3\nnoise_std = [25.0]\ncollective = 2.0\n\
         rpm_max = 5500.0\ndt = 0.025\n{AVERAGING}\
         [sim]\nduration = 9.0\nsubsteps = 6\niterations = 3\n\
         [forest]\nspacing = 4.5\nlength = 35.0\n\
         [output]\npaths = true\n"
    );
    let expected = TeamExperiment {
        kind: "fig9-10".into(),
        teams: vec![9],
        rollouts: vec![300, 6000],
        speeds: vec![3.0],
        seeds: 20,
        spacing: 4.5,
        length: 35.0,
        time_limit: 9.0,
        dt: 0.025,
        plant_substeps: 6,
        nu: 1.5,
        lambda: 0.3,
        sigma_rpm: 25.0,
        rpm_max: 5500.0,
        collective: 2.0,
        paths: true,
        controller: averaging("gpu", 3),
    };
    assert_eq!(parse(&text).unwrap(), Comparison::Team(expected));
}

#[test]
fn an_absent_key_keeps_the_papers_setting() {
    let race = |kind: &str| RaceConfig {
        kind: kind.into(),
        ..RaceConfig::default()
    };
    assert_eq!(
        parse("comparison = \"fig3\"").unwrap(),
        Comparison::Race(race("fig3"))
    );
    assert_eq!(
        parse("comparison = \"fig4-5\"").unwrap(),
        Comparison::Race(race("fig4-5"))
    );
    assert_eq!(
        parse("comparison = \"fig7-8\"").unwrap(),
        Comparison::Forest(ForestExperiment::default())
    );
    assert_eq!(
        parse("comparison = \"fig9-10\"").unwrap(),
        Comparison::Team(TeamExperiment::default())
    );
    let file = ComparisonFile::parse("comparison = \"fig3\"").unwrap();
    assert_eq!(file.output, None);
}

#[test]
fn a_key_another_comparison_takes_is_refused_naming_it_and_the_comparison() {
    for (kind, key) in [
        ("fig3", "[grid]\nteams = [3]"),
        ("fig3", "[controller]\nrpm_max = 5000.0"),
        ("fig4-5", "[forest]\nlength = 30.0"),
        ("fig7-8", "[grid]\nnu = [1.0]"),
        ("fig7-8", "[sim]\ninitial_state = [0, 0, 0, 0, 0, 0, 0, 0]"),
        ("fig9-10", "[ddp]\niterations = 3"),
        ("fig9-10", "[output]\ncap = 25.0"),
        ("fig9-10", "[controller]\nrollouts = 100"),
    ] {
        let e = parse(&format!("comparison = \"{kind}\"\n{key}\n")).unwrap_err();
        let name = key
            .trim_start_matches('[')
            .replacen("]\n", ".", 1)
            .split(" =")
            .next()
            .unwrap()
            .to_string();
        assert!(
            e.starts_with(&format!("{name}: not a setting of comparison {kind}")),
            "{kind} {key}: {e}"
        );
    }
}

#[test]
fn lists_of_the_wrong_length_are_refused_naming_the_field_and_the_length() {
    for (text, field, n) in [
        (
            "comparison = \"fig3\"\n[controller]\nnoise_std = [0.1]",
            "controller.noise_std",
            "2 values",
        ),
        (
            "comparison = \"fig9-10\"\n[controller]\nnoise_std = [20.0, 20.0]",
            "controller.noise_std",
            "1 value",
        ),
        (
            "comparison = \"fig3\"\n[sim]\ninitial_state = [1, 2]",
            "sim.initial_state",
            "8 values",
        ),
    ] {
        let e = parse(text).unwrap_err();
        assert!(e.contains(field) && e.contains(n), "{text}: {e}");
    }
}

#[test]
fn unknown_keys_name_their_line_and_the_flat_layout_says_where_its_keys_went() {
    let e = parse("comparison = \"fig3\"\n\n[controller]\nlamda = 0.1\n").unwrap_err();
    assert!(e.contains("lamda") && e.contains("line 4"), "{e}");
    let e = parse("comparison = \"fig3\"\nnu = [1.0]\n").unwrap_err();
    assert!(e.contains("nu") && e.contains("line 2"), "{e}");
    let e = parse("comparison = \"fig12\"\n").unwrap_err();
    assert!(e.contains("fig12") && e.contains("fig9-10"), "{e}");
    let e = parse("kind = \"fig3\"\nnu = [50.0]\n").unwrap_err();
    assert!(e.starts_with("kind:") && e.contains("[grid]"), "{e}");
}

#[test]
fn the_keys_each_comparison_takes_are_the_ones_the_sections_read() {
    // Every listed key parses for its comparison (a typo in a list would make the parser refuse
    // a key the docs promise).
    for kind in COMPARISONS {
        for name in settings_of(kind).unwrap().iter().chain(EVERY) {
            let (section, key) = name.split_once('.').unwrap();
            let value = match *name {
                "controller.noise_std" if matches!(kind, "fig3" | "fig4-5") => "[1.0, 1.0]",
                "controller.noise_std" => "[1.0]",
                "sim.initial_state" => "[0, 0, 0, 0, 0, 0, 0, 0]",
                "grid.nu" | "grid.spacings" | "grid.speeds" => "[1.0]",
                "grid.rollouts" | "grid.teams" => "[3]",
                "output.dir" => "\"x\"",
                "output.paths" => "true",
                "controller.weights" => "\"joint\"",
                "controller.rollouts"
                | "controller.smoothing_window"
                | "controller.smoothing_order"
                | "sim.substeps"
                | "sim.iterations"
                | "ddp.iterations"
                | "grid.seeds" => "3",
                _ => "0.5",
            };
            let text = format!("comparison = \"{kind}\"\n[{section}]\n{key} = {value}\n");
            assert!(parse(&text).is_ok(), "{text}: {:?}", parse(&text));
        }
    }
}
