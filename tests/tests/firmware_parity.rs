//! Parity: the fixed-input checks of `mppi_firmware::parity`, computed by the firmware under QEMU
//! (decoded log in `MPPI_FIRMWARE_PARITY_LOG`, written by `scripts/firmware-ci.sh`) and by this
//! host build, must agree.
//!
//! The noise and the model use the same `libm` functions on both sides: bit for bit. The update
//! goes through nalgebra's `exp`, which on the host is `std`'s (glibc) when another crate enables
//! `num-traits/std`, and `libm`'s on the MCU: the weights then differ by about 1 ulp, and the
//! weighted means (which cancel) by a few ulp of the plan's scale, so the update and the full
//! iteration are compared within `1e-6 * max(1, max |u|)` absolute (with nalgebra's `libm-force`
//! feature on the host they agree bit for bit; checked by hand, see docs/embedded.md).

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
        let scale = bits.iter().map(|b| f(b).abs()).fold(1.0, f64::max);
        let allowed = match *name {
            "normals" | "dynamics" => 0.0,
            _ => 1e-6 * scale,
        };
        assert!(worst <= allowed, "{name}: {worst:e} > {allowed:e}");
    }
}
