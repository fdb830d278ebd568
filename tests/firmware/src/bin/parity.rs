//! Prints the fixed-input checks of `mppi_firmware::parity` as f32 bit patterns, for the host to
//! compare with its own build (`tests/tests/firmware_parity.rs`).
#![no_std]
#![no_main]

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
