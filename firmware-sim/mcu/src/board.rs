//! QEMU mps2-an500: the CMSDK APB UART0, the SysTick instruction counter, the painted stack
//! and where the host puts the model and the golden cases.

use core::ptr::{read_volatile, write_volatile};

/// External memory (the board's 16 MiB PSRAM) used as flash for the model: the host's QEMU
/// loader writes a 16-byte header (model length, planning flag: 0 deterministic, 1 one
/// sample, 2 | B << 16 best of B; seed low, seed high) and the
/// model file after it.
pub const PSRAM: usize = 0x6000_0000;
pub const PSRAM_LEN: usize = 16 << 20;
pub const MODEL_HEADER: usize = 16;
/// The upper 3 MiB of the code SSRAM: the golden-case blob, when the host loads one.
pub const CASES: usize = 0x0010_0000;
pub const CASES_LEN: usize = 3 << 20;

/// CMSDK APB UART0 (QEMU connects it to the first `-serial`).
pub struct Uart;

const UART0: usize = 0x4000_4000;
const DATA: usize = UART0;
const STATE: usize = UART0 + 0x4;
const CTRL: usize = UART0 + 0x8;
const BAUDDIV: usize = UART0 + 0x10;
const TX_FULL: u32 = 1;
const RX_FULL: u32 = 2;

impl Uart {
    pub fn init() -> Self {
        // SAFETY: the UART0 registers of the mps2 memory map; nothing else touches them.
        unsafe {
            write_volatile(BAUDDIV as *mut u32, 16); // the smallest divider the CMSDK UART accepts
            write_volatile(CTRL as *mut u32, 0b11); // TX and RX enabled, no interrupts
        }
        Uart
    }

    pub fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            // SAFETY: UART0 registers (see `init`).
            unsafe {
                while read_volatile(STATE as *const u32) & TX_FULL != 0 {}
                write_volatile(DATA as *mut u32, b as u32);
            }
        }
    }

    /// Blocks for the next received byte.
    pub fn read(&mut self) -> u8 {
        // SAFETY: UART0 registers (see `init`).
        unsafe {
            while read_volatile(STATE as *const u32) & RX_FULL == 0 {}
            read_volatile(DATA as *const u32) as u8
        }
    }
}

impl core::fmt::Write for Uart {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        self.write(s.as_bytes());
        Ok(())
    }
}

/// Bytes at a fixed address the host's loader filled (the emulated board's memory).
pub fn memory(addr: usize, len: usize) -> &'static [u8] {
    // SAFETY: `addr..addr + len` lies inside PSRAM or the code SSRAM's case area, which this
    // firmware never writes; QEMU maps both for the whole run.
    unsafe { core::slice::from_raw_parts(addr as *const u8, len) }
}

pub fn word(addr: usize) -> u32 {
    // SAFETY: as `memory`, one aligned word.
    unsafe { read_volatile(addr as *const u32) }
}

/// SysTick as a 64-bit counter of core clock ticks (25 MHz on mps2; with `-icount shift=0`
/// QEMU runs one instruction per virtual nanosecond, so a tick is 40 instructions).
pub struct Clock {
    syst: cortex_m::peripheral::SYST,
}

pub const INSNS_PER_TICK: u64 = 40;

/// Runs a loop of exactly `2 * n` instructions (`subs`, `bne`) and returns its SysTick
/// ticks: a check of [`INSNS_PER_TICK`] on the emulator at hand.
pub fn calibration_ticks(clock: &Clock, n: u32) -> u64 {
    let t0 = clock.ticks();
    // SAFETY: register-only loop.
    unsafe {
        core::arch::asm!("2:", "subs {0}, #1", "bne 2b", inout(reg) n => _, options(nomem, nostack));
    }
    clock.ticks() - t0
}
static mut WRAPS: u64 = 0;

#[cortex_m_rt::exception]
fn SysTick() {
    // SAFETY: only this handler writes WRAPS; readers re-read around it (see `ticks`).
    unsafe { WRAPS += 1 };
}

impl Clock {
    pub fn start(mut syst: cortex_m::peripheral::SYST) -> Self {
        use cortex_m::peripheral::syst::SystClkSource;
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(0x00FF_FFFF);
        syst.clear_current();
        syst.enable_interrupt();
        syst.enable_counter();
        Clock { syst }
    }

    pub fn ticks(&self) -> u64 {
        loop {
            // SAFETY: a torn read is detected by the second read of WRAPS.
            let w0 = unsafe { read_volatile(core::ptr::addr_of!(WRAPS)) };
            let v = cortex_m::peripheral::SYST::get_current();
            let w1 = unsafe { read_volatile(core::ptr::addr_of!(WRAPS)) };
            if w0 == w1 && !self.syst.has_wrapped_peek() {
                return w0 * (1 << 24) + (0x00FF_FFFF - v) as u64;
            }
        }
    }
}

trait PeekWrap {
    fn has_wrapped_peek(&self) -> bool;
}

impl PeekWrap for cortex_m::peripheral::SYST {
    /// COUNTFLAG would be cleared by reading it; the interrupt keeps WRAPS current instead,
    /// so a pending SysTick is the only window where the count is behind.
    fn has_wrapped_peek(&self) -> bool {
        cortex_m::peripheral::SCB::is_pendst_pending()
    }
}

/// The stack from the end of the statics (`__sheap`) to the initial stack pointer, painted
/// at boot so that the deepest use can be read back.
pub struct Stack {
    bottom: usize,
    top: usize,
}

const PAINT: u32 = 0x5AFE_C0DE;

extern "C" {
    static __sheap: u32;
    static _stack_start: u32;
}

impl Stack {
    /// Paints from the bottom of the stack to 256 bytes below the current stack pointer.
    pub fn paint() -> Self {
        let bottom = core::ptr::addr_of!(__sheap) as usize;
        let top = core::ptr::addr_of!(_stack_start) as usize;
        let sp = cortex_m::register::msp::read() as usize;
        let mut a = (bottom + 3) & !3;
        while a + 256 < sp {
            // SAFETY: free RAM between the statics and the live stack frames.
            unsafe { write_volatile(a as *mut u32, PAINT) };
            a += 4;
        }
        Stack {
            bottom: (bottom + 3) & !3,
            top,
        }
    }

    /// The deepest stack use so far, in bytes (from the first overwritten word).
    pub fn high_water(&self) -> usize {
        let mut a = self.bottom;
        // SAFETY: reads of the painted region only.
        while a < self.top && unsafe { core::ptr::read_volatile(a as *const u32) } == PAINT {
            a += 4;
        }
        self.top - a
    }

    pub fn size(&self) -> usize {
        self.top - self.bottom
    }
}
