//! Prints the fixed-input checks of `mppi_firmware::parity` as f32 bit patterns, for the host to
//! compare with its own build (`tests/tests/firmware_parity.rs`).
#![cfg_attr(target_os = "none", no_std, no_main)]

// The image only exists for the MCU target; on a host (where `cargo build --workspace` sees this
// crate as a path dependency of `tests`) the binary is a stub that says so.
#[cfg(target_os = "none")]
mod mcu {
    use mppi_firmware::{board, parity};

    #[cortex_m_rt::entry]
    fn main() -> ! {
        board::init();
        let mut out = [[0u32; parity::LEN]; 4];
        let ok = parity::run(&mut out);
        for (name, bits) in parity::NAMES.iter().zip(out.iter()) {
            defmt::info!("PARITY {=str} {=[?]}", name, &bits[..]);
        }
        board::exit(ok)
    }
}

#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("this image runs on thumbv7em-none-eabihf under QEMU: see scripts/firmware-ci.sh");
}
