//! The experiment TOML parser fed arbitrary text. Asserts: no panic; an error names a line
//! inside the text when it names one; parameters it yields validate or fail with a typed
//! error.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mppi_sim::experiment::config::Experiment;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    match Experiment::parse(text, std::path::Path::new("fuzz.toml")) {
        Ok(exp) => {
            // Turning a parsed file into controller parameters must not panic either, and
            // parameters it accepts must validate or be refused with a typed error.
            let _ = exp.engine_kind(None);
            let bound = nalgebra::SVector::<f64, 1>::new(10.0);
            if let Ok(p) = exp.mppi_params::<1>(50, -bound, bound, bound * 0.0) {
                let _ = p.validate(50);
            }
        }
        Err(e) => {
            if let Some(line) = e.line {
                assert!(line >= 1 && line <= text.lines().count().max(1) + 1, "line {line}");
            }
            let _ = e.to_string();
        }
    }
});
