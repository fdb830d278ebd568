//! The clock tree, written to the registers directly: the HAL's `Rcc::freeze` searches the PLL
//! factors at run time, with `unwrap`s, asserts and divisions that the optimiser cannot remove,
//! so an image using it fails the link-time no-panic proof. This is the one fixed configuration
//! that search would pick (RM0090, 6.3.2 and 3.5.1).

use stm32f4xx_hal::pac;

/// The core clock this module sets (the STM32F407's maximum).
pub const SYSCLK_HZ: u32 = 168_000_000;

/// 8 MHz HSE / M 8 = 1 MHz, x N 336 = 336 MHz VCO, / P 2 = 168 MHz SYSCLK (/ Q 7 = 48 MHz for
/// USB); AHB 168 MHz, APB1 / 4 = 42 MHz, APB2 / 2 = 84 MHz (their maxima); 5 flash wait states
/// (150 < HCLK <= 168 MHz at 2.7-3.6 V) with prefetch, instruction and data caches on (the ART
/// accelerator, which the cycle counts depend on). Voltage scale 1 is the F407's reset value.
pub fn init_168mhz(rcc: &pac::RCC, flash: &pac::FLASH) {
    rcc.cr().modify(|_, w| w.hseon().set_bit());
    while rcc.cr().read().hserdy().bit_is_clear() {}
    // SAFETY: the values are in the fields' documented ranges (M 2..=63, N 50..=432, P /2 = 0,
    // Q 2..=15).
    rcc.pllcfgr().write(|w| unsafe {
        w.pllm().bits(8);
        w.plln().bits(336);
        w.pllp().bits(0);
        w.pllq().bits(7);
        w.pllsrc().set_bit()
    });
    rcc.cr().modify(|_, w| w.pllon().set_bit());
    while rcc.cr().read().pllrdy().bit_is_clear() {}
    // Wait states before the faster clock.
    // SAFETY: 5 wait states is a valid latency.
    flash.acr().modify(|_, w| unsafe {
        w.latency().bits(5);
        w.prften().set_bit();
        w.icen().set_bit();
        w.dcen().set_bit()
    });
    while flash.acr().read().latency().bits() != 5 {}
    // SAFETY: PPRE 0b101 = /4, 0b100 = /2.
    rcc.cfgr().modify(|_, w| unsafe {
        w.hpre().div1();
        w.ppre1().bits(0b101);
        w.ppre2().bits(0b100)
    });
    // The prescalers take up to 16 AHB cycles to apply.
    cortex_m::asm::delay(16);
    rcc.cfgr().modify(|_, w| w.sw().pll());
    while !rcc.cfgr().read().sws().is_pll() {}
}
