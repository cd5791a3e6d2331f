//! QEMU `mps2-an386` (Cortex-M4F) board support: semihosting output, files and exit
//! codes; guest instruction counting with SysTick; the painted-stack watermark.
//!
//! Instruction counting: QEMU has no cycle counter (DWT reads 0). Under
//! `-icount shift=0` every guest instruction advances virtual time by exactly 1 ns,
//! and SysTick (core clock, 25 MHz on this board) ticks every 40 ns, so
//! instructions = ticks × [`INSTRUCTIONS_PER_TICK`], to within one tick, and the same
//! on every run. `calibrate` checks the ratio against a loop of known length.

use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::exception;
use cortex_m_semihosting::{debug, hprintln, syscall};

/// Guest instructions per SysTick tick under `-icount shift=0` (1 ns per instruction,
/// 25 MHz SysTick clock).
pub const INSTRUCTIONS_PER_TICK: u64 = 40;
const RELOAD: u32 = 0x00FF_FFFF;

static WRAPS: AtomicU32 = AtomicU32::new(0);

#[exception]
fn SysTick() {
    WRAPS.fetch_add(1, Ordering::Relaxed);
}

/// Counts guest instructions with SysTick.
pub struct InstructionCounter {
    _syst: SYST,
}

impl InstructionCounter {
    /// Starts SysTick on the core clock with wrap counting.
    pub fn start(mut syst: SYST) -> Self {
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(RELOAD);
        syst.clear_current();
        syst.enable_interrupt();
        syst.enable_counter();
        // The counter starts at 0 and reloads on the first tick without an interrupt;
        // count from there.
        while SYST::get_current() == 0 {}
        WRAPS.store(0, Ordering::Relaxed);
        Self { _syst: syst }
    }

    /// Ticks since start (monotonic, wrap-corrected).
    pub fn ticks(&self) -> u64 {
        loop {
            let w0 = WRAPS.load(Ordering::Relaxed);
            let cur = SYST::get_current();
            // A wrap whose interrupt has not run yet still counts (a high count means
            // the reload happened before `cur` was read).
            let pending =
                u32::from(cortex_m::peripheral::SCB::is_pendst_pending() && cur > RELOAD / 2);
            let w1 = WRAPS.load(Ordering::Relaxed);
            if w0 == w1 {
                let wraps = u64::from(w0 + pending);
                return wraps * u64::from(RELOAD + 1) + u64::from(RELOAD - cur);
            }
        }
    }

    /// Guest instructions since start.
    pub fn instructions(&self) -> u64 {
        self.ticks() * INSTRUCTIONS_PER_TICK
    }

    /// Runs `f` and returns its result with the guest instructions it took.
    pub fn measure<T>(&self, f: impl FnOnce() -> T) -> (T, u64) {
        let t0 = self.instructions();
        let r = f();
        (r, self.instructions() - t0)
    }
}

/// Runs a loop of exactly `2 × iterations` instructions (`subs` + taken `bne`) and
/// returns what the counter saw, to check [`INSTRUCTIONS_PER_TICK`].
pub fn calibrate(counter: &InstructionCounter, iterations: u32) -> u64 {
    let (_, n) = counter.measure(|| unsafe {
        // SAFETY: touches only the scratch register.
        core::arch::asm!(
            "1:",
            "subs {0}, {0}, #1",
            "bne 1b",
            inout(reg) iterations => _,
            options(nomem, nostack),
        );
    });
    n
}

unsafe extern "C" {
    static _stack_start: u32;
    static _stack_end: u32;
}

/// Value cortex-m-rt paints the stack with at reset (feature `paint-stack`).
const PAINT: u32 = 0xCCCC_CCCC;

/// Peak stack use so far, bytes: the lowest word below the initial stack pointer whose
/// paint has been scrubbed off.
pub fn stack_peak_bytes() -> u32 {
    let bottom = &raw const _stack_end as usize;
    let top = &raw const _stack_start as usize;
    let mut addr = bottom;
    while addr < top {
        // SAFETY: every word between _stack_end and _stack_start is RAM the linker
        // reserved for the stack.
        let v = unsafe { core::ptr::read_volatile(addr as *const u32) };
        if v != PAINT {
            break;
        }
        addr += 4;
    }
    (top - addr) as u32
}

/// Paints the stack below the current frame again, so that [`stack_peak_bytes`]
/// measures the peak of what runs from here on (per-stage stack figures).
#[inline(never)]
pub fn repaint_stack() {
    let bottom = &raw const _stack_end as usize;
    // Leave this function's own frame (and an exception frame's room) alone.
    let sp = cortex_m::register::msp::read() as usize;
    let mut addr = bottom;
    while addr + 256 < sp {
        // SAFETY: RAM the linker reserved for the stack, below the live frames.
        unsafe { core::ptr::write_volatile(addr as *mut u32, PAINT) };
        addr += 4;
    }
}

/// Bytes reserved for the stack (RAM not used by statics).
pub fn stack_reserved_bytes() -> u32 {
    (&raw const _stack_start as usize - &raw const _stack_end as usize) as u32
}

/// Ends the QEMU run with exit code 0 (`ok`) or 1.
pub fn exit(ok: bool) -> ! {
    debug::exit(if ok {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {
        cortex_m::asm::bkpt();
    }
}

/// The semihosting command line (`-semihosting-config ...,arg=...`) in `buf`.
pub fn cmdline(buf: &mut [u8]) -> Option<&str> {
    let block = [buf.as_mut_ptr() as usize, buf.len()];
    // SAFETY: SYS_GET_CMDLINE reads the (pointer, length) block, writes at most
    // block[1] bytes into buf and the length it wrote back into block[1].
    let r = unsafe { cortex_m_semihosting::syscall(cortex_m_semihosting::nr::GET_CMDLINE, &block) };
    if r != 0 {
        return None;
    }
    // SAFETY: block is alive; volatile because the host wrote it behind our back.
    let n = unsafe { core::ptr::read_volatile(&block[1]) }.min(buf.len());
    core::str::from_utf8(&buf[..n]).ok()
}

/// A host file opened read-only through semihosting.
pub struct HostFile {
    handle: usize,
}

/// Semihosting file errors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HostFileError {
    /// The path is longer than the 255 bytes this board passes.
    PathTooLong,
    /// The host refused to open it.
    Open,
    /// A read came back short.
    Read,
}

impl HostFile {
    /// Opens `path` (relative to QEMU's working directory) for binary reading.
    pub fn open(path: &str) -> Result<Self, HostFileError> {
        let mut z = [0u8; 256];
        let bytes = path.as_bytes();
        if bytes.len() >= z.len() {
            return Err(HostFileError::PathTooLong);
        }
        z[..bytes.len()].copy_from_slice(bytes);
        // SAFETY: z is NUL-terminated and outlives the call.
        let h = unsafe { syscall!(OPEN, z.as_ptr(), 1, bytes.len()) };
        if h == usize::MAX {
            return Err(HostFileError::Open);
        }
        Ok(Self { handle: h })
    }

    /// Fills `buf` completely.
    pub fn read_exact(&mut self, buf: &mut [u8]) -> Result<(), HostFileError> {
        // SAFETY: the host writes at most buf.len() bytes into buf.
        let not_read = unsafe { syscall!(READ, self.handle, buf.as_mut_ptr(), buf.len()) };
        if not_read == 0 {
            Ok(())
        } else {
            Err(HostFileError::Read)
        }
    }
}

impl Drop for HostFile {
    fn drop(&mut self) {
        // SAFETY: closes a handle this struct owns.
        unsafe {
            syscall!(CLOSE, self.handle);
        }
    }
}

#[exception]
unsafe fn HardFault(frame: &cortex_m_rt::ExceptionFrame) -> ! {
    hprintln!("HardFault at pc={:#010x}", frame.pc());
    exit(false)
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("panic: {}", info);
    exit(false)
}
