//! Board support for QEMU's mps2-an386 (Cortex-M4F): the CMSDK UART, a 64-bit SysTick clock,
//! the semihosting exit and command line, stack painting, and the fault and panic paths (both
//! exit QEMU with a failure code, so a fault can never hang CI).
#![allow(unsafe_code)]

use core::sync::atomic::{AtomicU32, Ordering};

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::{ExceptionFrame, exception};
use cortex_m_semihosting::debug::{self, EXIT_FAILURE, EXIT_SUCCESS};

use crate::client::{Clock, Link};

/// SysTick counts the processor clock: 25 MHz on mps2-an386.
pub const TICK_HZ: u32 = 25_000_000;
const RELOAD: u32 = 0x00FF_FFFF;

/// The software extension of the 24-bit SysTick counter: wraps seen, and the last raw reading.
static WRAPS: AtomicU32 = AtomicU32::new(0);
static LAST: AtomicU32 = AtomicU32::new(0);

/// Stack painting: the pattern and how far below the stack pointer at [`init`] it is painted.
const PAINT: u32 = 0xA5C3_5AC3;
const PAINT_BYTES: usize = 64 * 1024;

unsafe extern "C" {
    static _stack_start: u32;
}

/// Starts the clock and paints the stack. Call first in `main`.
pub fn init() {
    paint_stack();
    if let Some(mut p) = cortex_m::Peripherals::take() {
        p.SYST.set_clock_source(SystClkSource::Core);
        p.SYST.set_reload(RELOAD);
        p.SYST.clear_current();
        p.SYST.enable_counter();
        // The counter starts at 0 and reloads on the next tick: start the clock after that.
        while SYST::get_current() == 0 {}
    }
}

/// Ticks of [`TICK_HZ`] since [`init`]. Under `qemu -icount shift=0` one instruction takes 1 ns
/// of virtual time, so a tick is exactly 40 instructions.
///
/// The 24-bit counter is extended in software at each reading (no interrupt, so no race with a
/// pending wrap): it must be read at least once per wrap, 0.67 s. Not for interrupt context.
pub fn ticks() -> u64 {
    let raw = RELOAD - SYST::get_current().min(RELOAD);
    let mut wraps = WRAPS.load(Ordering::Relaxed);
    if raw < LAST.load(Ordering::Relaxed) {
        wraps = wraps.wrapping_add(1);
        WRAPS.store(wraps, Ordering::Relaxed);
    }
    LAST.store(raw, Ordering::Relaxed);
    (u64::from(wraps) << 24) + u64::from(raw)
}

/// The SysTick clock as a [`Clock`].
#[derive(Clone, Copy, Debug, Default)]
pub struct SysTickClock;

impl Clock for SysTickClock {
    fn now(&mut self) -> u64 {
        ticks()
    }
}

/// Milliseconds to ticks.
pub const fn ms(ms: u64) -> u64 {
    ms * (TICK_HZ as u64 / 1000)
}

/// The CMSDK APB UART0 of the board (QEMU's `-serial` 0).
#[derive(Debug)]
pub struct Uart {
    base: usize,
}

const UART0: usize = 0x4000_4000;
const DATA: usize = 0x00;
const STATE: usize = 0x04;
const CTRL: usize = 0x08;
const BAUDDIV: usize = 0x10;
const TX_FULL: u32 = 1;
const RX_FULL: u32 = 2;

impl Uart {
    /// UART0, enabled for transmit and receive.
    pub fn uart0() -> Self {
        let u = Self { base: UART0 };
        // QEMU refuses to transmit with a divider below 16.
        u.write(BAUDDIV, 16);
        u.write(CTRL, 0b11);
        u
    }
    fn read(&self, off: usize) -> u32 {
        // SAFETY: a device register of the board's memory map.
        unsafe { core::ptr::read_volatile((self.base + off) as *const u32) }
    }
    fn write(&self, off: usize, v: u32) {
        // SAFETY: a device register of the board's memory map.
        unsafe { core::ptr::write_volatile((self.base + off) as *mut u32, v) }
    }
}

impl Link for Uart {
    fn send(&mut self, bytes: &[u8]) {
        for &b in bytes {
            while self.read(STATE) & TX_FULL != 0 {}
            self.write(DATA, u32::from(b));
        }
    }
    fn recv(&mut self) -> Option<u8> {
        (self.read(STATE) & RX_FULL != 0).then(|| (self.read(DATA) & 0xFF) as u8)
    }
}

/// Exits QEMU: status 0 for `ok`, 1 otherwise.
pub fn exit(ok: bool) -> ! {
    debug::exit(if ok { EXIT_SUCCESS } else { EXIT_FAILURE });
    // A debugger may resume us; stay put.
    loop {
        cortex_m::asm::wfi();
    }
}

fn paint_stack() {
    let sp = cortex_m::register::msp::read() as usize;
    let lo = sp.saturating_sub(PAINT_BYTES) & !3;
    let hi = sp.saturating_sub(256) & !3;
    let mut a = lo;
    while a < hi {
        // SAFETY: RAM below the live stack, unused by anything (the heap is not used).
        unsafe { core::ptr::write_volatile(a as *mut u32, PAINT) };
        a += 4;
    }
}

/// The deepest stack use since [`init`] (bytes below the stack's top), from the painted words.
pub fn stack_peak() -> usize {
    // SAFETY: only the address of the linker symbol is taken.
    let top = core::ptr::addr_of!(_stack_start) as usize;
    let lo = top.saturating_sub(PAINT_BYTES + 512) & !3;
    let mut a = lo.max(0x2000_0000);
    while a < top {
        // SAFETY: inside RAM, below the stack's top.
        if unsafe { core::ptr::read_volatile(a as *const u32) } != PAINT {
            break;
        }
        a += 4;
    }
    top - a
}

/// The semihosting command line (QEMU `-append`), as key=value words.
#[derive(Clone, Copy, Debug)]
pub struct Args {
    buf: [u8; 256],
    len: usize,
}

impl Args {
    /// Reads the command line (empty if unavailable).
    pub fn read() -> Self {
        let mut a = Self {
            buf: [0; 256],
            len: 0,
        };
        let mut block = [a.buf.as_mut_ptr() as usize, a.buf.len()];
        // SAFETY: SYS_GET_CMDLINE writes at most block[1] bytes into block[0] and the length
        // into block[1]: the block is written, so it is passed as `&mut` even though the
        // wrapper only asks for `&`.
        #[allow(clippy::unnecessary_mut_passed)]
        let r = unsafe {
            cortex_m_semihosting::syscall(cortex_m_semihosting::nr::GET_CMDLINE, &mut block)
        };
        if r == 0 {
            a.len = block[1].min(a.buf.len());
        }
        a
    }

    fn text(&self) -> &str {
        core::str::from_utf8(self.buf.get(..self.len).unwrap_or(&[])).unwrap_or("")
    }

    /// The value of `key=value`, if given.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.text().split_ascii_whitespace().find_map(|w| {
            let (k, v) = w.split_once('=')?;
            (k == key).then_some(v)
        })
    }

    /// `key`'s value as a number, or `default`.
    pub fn num(&self, key: &str, default: u64) -> u64 {
        self.get(key)
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    }
}

/// The defmt logger: frames go to the semihosting console (QEMU's stdout), written without any
/// panic path (unlike `defmt-semihosting`, whose re-entrancy check panics), so the no-panic proof
/// holds for the whole firmware. Log calls are not re-entrant: interrupts are masked meanwhile.
#[defmt::global_logger]
struct Logger;

static mut ENCODER: defmt::Encoder = defmt::Encoder::new();
static mut RESTORE_INTERRUPTS: bool = false;
static mut STDOUT: Option<cortex_m_semihosting::hio::HostStream> = None;

fn console_write(bytes: &[u8]) {
    // SAFETY: only called inside the logger's critical section.
    #[allow(static_mut_refs)]
    let out = unsafe { &mut STDOUT };
    if out.is_none() {
        *out = cortex_m_semihosting::hio::hstdout().ok();
    }
    if let Some(s) = out.as_mut() {
        let _ = s.write_all(bytes);
    }
}

// SAFETY: single core; `acquire` masks interrupts until `release`, so the encoder is used by one
// log call at a time.
unsafe impl defmt::Logger for Logger {
    fn acquire() {
        let was_enabled = cortex_m::register::primask::read().is_inactive();
        cortex_m::interrupt::disable();
        // SAFETY: interrupts are masked; nothing else touches these.
        #[allow(static_mut_refs)]
        unsafe {
            RESTORE_INTERRUPTS = was_enabled;
            ENCODER.start_frame(console_write);
        }
    }
    unsafe fn flush() {}
    unsafe fn release() {
        // SAFETY: inside the critical section opened by `acquire`.
        #[allow(static_mut_refs)]
        unsafe {
            ENCODER.end_frame(console_write);
            if RESTORE_INTERRUPTS {
                cortex_m::interrupt::enable();
            }
        }
    }
    unsafe fn write(bytes: &[u8]) {
        // SAFETY: inside the critical section opened by `acquire`.
        #[allow(static_mut_refs)]
        unsafe {
            ENCODER.write(bytes, console_write);
        }
    }
}

#[exception]
unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
    defmt::error!("HardFault at pc={=u32:#x}", frame.pc());
    exit(false)
}

#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    defmt::error!("unexpected exception {=i16}", irqn);
    exit(false)
}

#[cfg(not(feature = "no-panic"))]
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    defmt::error!("panic");
    exit(false)
}

#[cfg(feature = "no-panic")]
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    unsafe extern "C" {
        /// Deliberately undefined: referencing it fails the link when a panic is reachable.
        fn mppi_firmware_panic_is_reachable() -> !;
    }
    // SAFETY: never runs; the link fails if this is reachable.
    unsafe { mppi_firmware_panic_is_reachable() }
}
