//! A defmt logger over SEGGER RTT without any panic path.
//!
//! `defmt-rtt` 1.3 checks re-entrancy with `panic!` on every log call, which the link-time
//! no-panic proof rejects; this logger has the same control block (`_SEGGER_RTT`, one up channel
//! named "defmt"), so `probe-rs run` and `defmt-print` read it the same way. Log calls are not
//! re-entrant: interrupts are masked from `acquire` to `release`.
//!
//! Channel mode (the low two bits of the channel's flags, which the probe may rewrite): 2 blocks
//! until the probe has read enough (no log line is lost while a probe is attached); 0 and 1 drop
//! what does not fit, so the firmware never stalls without a probe.

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicU32, Ordering, compiler_fence};

const SIZE: usize = 1024;
const MODE_MASK: u32 = 3;
const MODE_BLOCK_IF_FULL: u32 = 2;

#[repr(C)]
struct Channel {
    name: *const u8,
    buffer: *mut u8,
    size: u32,
    write: AtomicU32,
    read: AtomicU32,
    flags: AtomicU32,
}

#[repr(C)]
struct ControlBlock {
    id: [u8; 16],
    max_up: u32,
    max_down: u32,
    up: Channel,
}

struct Buffer(UnsafeCell<[u8; SIZE]>);

// SAFETY: written only inside the logger's critical section; the probe reads it concurrently,
// which is the RTT protocol (the write offset is published after the bytes).
unsafe impl Sync for ControlBlock {}
unsafe impl Sync for Buffer {}

static BUFFER: Buffer = Buffer(UnsafeCell::new([0; SIZE]));

/// The block the probe looks up by this symbol.
#[unsafe(no_mangle)]
static _SEGGER_RTT: ControlBlock = ControlBlock {
    id: *b"SEGGER RTT\0\0\0\0\0\0",
    max_up: 1,
    max_down: 0,
    up: Channel {
        name: c"defmt".as_ptr().cast(),
        buffer: BUFFER.0.get().cast(),
        size: SIZE as u32,
        write: AtomicU32::new(0),
        read: AtomicU32::new(0),
        flags: AtomicU32::new(0),
    },
};

/// Appends `bytes` to the up channel: blocking in mode 2, dropping what does not fit otherwise.
fn write_all(mut bytes: &[u8]) {
    let ch = &_SEGGER_RTT.up;
    while !bytes.is_empty() {
        let write = ch.write.load(Ordering::Relaxed) as usize;
        let read = ch.read.load(Ordering::Relaxed) as usize;
        if write >= SIZE || read >= SIZE {
            return; // a corrupted block: write nothing rather than out of bounds
        }
        // The contiguous free run from `write`, keeping one byte free (full != empty).
        let run = if read > write {
            read - write - 1
        } else if read == 0 {
            SIZE - 1 - write
        } else {
            SIZE - write
        };
        if run == 0 {
            if ch.flags.load(Ordering::Relaxed) & MODE_MASK == MODE_BLOCK_IF_FULL {
                continue;
            }
            return;
        }
        let n = run.min(bytes.len());
        let (now, rest) = bytes.split_at_checked(n).unwrap_or((bytes, &[]));
        let base: *mut u8 = BUFFER.0.get().cast();
        for (i, &b) in now.iter().enumerate() {
            // SAFETY: write + i < write + run <= SIZE.
            unsafe { base.add(write + i).write_volatile(b) };
        }
        compiler_fence(Ordering::SeqCst);
        ch.write
            .store(((write + n) % SIZE) as u32, Ordering::Release);
        bytes = rest;
    }
}

#[defmt::global_logger]
struct Logger;

struct State {
    encoder: UnsafeCell<defmt::Encoder>,
    restore_interrupts: UnsafeCell<bool>,
}

// SAFETY: single core; only touched between `acquire` (interrupts masked) and `release`.
unsafe impl Sync for State {}

static STATE: State = State {
    encoder: UnsafeCell::new(defmt::Encoder::new()),
    restore_interrupts: UnsafeCell::new(false),
};

// SAFETY: single core; `acquire` masks interrupts until `release`, so one log call at a time
// uses the encoder.
unsafe impl defmt::Logger for Logger {
    fn acquire() {
        let was_enabled = cortex_m::register::primask::read().is_inactive();
        cortex_m::interrupt::disable();
        // SAFETY: interrupts are masked; nothing else touches the state.
        unsafe {
            *STATE.restore_interrupts.get() = was_enabled;
            (*STATE.encoder.get()).start_frame(write_all);
        }
    }
    unsafe fn flush() {}
    unsafe fn release() {
        // SAFETY: inside the critical section opened by `acquire`.
        unsafe {
            (*STATE.encoder.get()).end_frame(write_all);
            if *STATE.restore_interrupts.get() {
                cortex_m::interrupt::enable();
            }
        }
    }
    unsafe fn write(bytes: &[u8]) {
        // SAFETY: inside the critical section opened by `acquire`.
        unsafe { (*STATE.encoder.get()).write(bytes, write_all) };
    }
}
