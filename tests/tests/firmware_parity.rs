//! Parity: the fixed-input checks of `mppi_firmware::parity`, computed by the firmware under QEMU
//! (decoded log in `MPPI_FIRMWARE_PARITY_LOG`, written by `scripts/firmware-ci.sh`) and by this
//! host build, must agree bit for bit.
//!
//! Every transcendental function on these paths is `f32`-only and free of fused multiply-adds on
//! both sides: the noise contract (docs/noise.md, `fastmath` `ln`, sin/cos kernels, IEEE
//! `sqrt`), the model's `fastmath::sincos`, and the weights' `fastmath::exp` (through
//! `Real::fast_exp`; before it the update used nalgebra's `exp`, glibc's `expf` on the host and
//! libm's on the MCU, 1 ulp apart). So all four checks, the update and the whole iteration
//! included, are compared exactly.

use mppi_firmware::parity;

#[test]
fn mcu_and_host_agree() {
    let Ok(path) = std::env::var("MPPI_FIRMWARE_PARITY_LOG") else {
        println!("skipped: MPPI_FIRMWARE_PARITY_LOG is not set (run scripts/firmware-ci.sh)");
        if std::env::var_os("MPPI_FIRMWARE_REQUIRED").is_some() {
            panic!("MPPI_FIRMWARE_REQUIRED is set but there is no parity log");
        }
        return;
    };
    let log = std::fs::read_to_string(&path).expect("the parity log is readable");
    let mut host = [[0u32; parity::LEN]; 4];
    assert!(parity::run(&mut host));
    for (name, bits) in parity::NAMES.iter().zip(host.iter()) {
        let tag = format!("PARITY {name} ");
        let line = log
            .lines()
            .find(|l| l.contains(&tag))
            .unwrap_or_else(|| panic!("no {name} line in {path}"));
        let inner = &line[line.find('[').unwrap() + 1..line.rfind(']').unwrap()];
        let mcu: Vec<u32> = inner.split(", ").map(|v| v.parse().unwrap()).collect();
        assert_eq!(mcu.len(), bits.len(), "{name}: length");
        let f = |b: &u32| f64::from(f32::from_bits(*b));
        let worst = mcu
            .iter()
            .zip(bits)
            .map(|(a, b)| (f(a) - f(b)).abs())
            .fold(0.0, f64::max);
        let differing = mcu.iter().zip(bits).filter(|(a, b)| a != b).count();
        println!(
            "{name}: {differing} of {} values differ, worst {worst:e}",
            bits.len()
        );
        assert_eq!(
            differing, 0,
            "{name}: {differing} values differ, worst {worst:e}"
        );
    }
}
