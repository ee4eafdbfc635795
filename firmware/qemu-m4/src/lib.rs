//! Board support for the QEMU `mps2-an386` binaries: fixtures, peripherals, an instruction counter.
#![no_std]

use core::panic::PanicInfo;

use cortex_m::peripheral::{syst::SystClkSource, SYST};
use cortex_m_semihosting::{debug, hprintln};
use marionette_firmware::{Clock, Pwm};

/// Aligned like a flash slot, so that the scorer reads the f32 arrays in place.
#[repr(C, align(4))]
struct Aligned<T: ?Sized>(T);

static MODELS_ALIGNED: &Aligned<[u8]> = &Aligned(*include_bytes!("../fixtures/models.bin"));

/// The model table built by `fixtures/generate.py` from real demos.
pub static MODELS: &[u8] = &MODELS_ALIGNED.0;
static MODELS_LR_ALIGNED: &Aligned<[u8]> = &Aligned(*include_bytes!("../fixtures/models_lr.bin"));

/// The left-to-right model table the learner fits (written by `host/tests/device_bench_fixture.rs`).
pub static MODELS_LR: &[u8] = &MODELS_LR_ALIGNED.0;
/// The self-test demo: f32 little-endian (dx, dy) frames.
pub static SELFTEST: &[u8] = include_bytes!("../fixtures/selftest.bin");
/// Benchmark demos: u16 count, then per demo u16 frames and the frames.
pub static BENCH: &[u8] = include_bytes!("../fixtures/bench.bin");

/// Expected results, generated with the fixtures.
pub mod expected {
    include!("../fixtures/expected.rs");
    include!("../fixtures/expected_lr.rs");
}

#[panic_handler]
fn panic(info: &PanicInfo) -> ! {
    hprintln!("panic: {}", info);
    fail()
}

/// Exits QEMU with a failure status.
pub fn fail() -> ! {
    debug::exit(debug::EXIT_FAILURE);
    #[allow(clippy::empty_loop)]
    loop {}
}

/// Exits QEMU with success.
pub fn pass() -> ! {
    debug::exit(debug::EXIT_SUCCESS);
    #[allow(clippy::empty_loop)]
    loop {}
}

/// Measures the stack: [`StackMeter::paint`] fills the free stack below the caller with a pattern,
/// [`StackMeter::peak`] finds how deep it was overwritten since.
pub struct StackMeter {
    top: usize,
}

const PAINT: u32 = 0xA5A5_5A5A;
const PAINT_BYTES: usize = 64 * 1024;

impl StackMeter {
    /// Paints 64 KiB below the current stack pointer (leaving 256 bytes for this function).
    #[inline(never)]
    pub fn paint() -> Self {
        let top = cortex_m::register::msp::read() as usize - 256;
        for addr in (top - PAINT_BYTES..top).step_by(4) {
            // Safety: free stack below the live frames, inside the board's 4 MiB RAM; nothing else uses it.
            unsafe { core::ptr::write_volatile(addr as *mut u32, PAINT) };
        }
        Self { top }
    }

    /// Bytes of stack used below the painting point since [`StackMeter::paint`].
    pub fn peak(&self) -> usize {
        let bottom = self.top - PAINT_BYTES;
        let first_used = (bottom..self.top)
            .step_by(4)
            // Safety: reads the painted region written by `paint`.
            .find(|&addr| unsafe { core::ptr::read_volatile(addr as *const u32) } != PAINT)
            .unwrap_or(self.top);
        self.top - first_used
    }
}

/// Reads f32 frames from little-endian bytes.
pub fn frames(bytes: &[u8]) -> impl Iterator<Item = [f32; 2]> + '_ {
    bytes.chunks_exact(8).map(|b| {
        [
            f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            f32::from_le_bytes([b[4], b[5], b[6], b[7]]),
        ]
    })
}

/// The benchmark demos as frame byte slices.
pub fn bench_demos() -> impl Iterator<Item = &'static [u8]> {
    let count = u16::from_le_bytes([BENCH[0], BENCH[1]]) as usize;
    let mut at = 2;
    (0..count).map(move |_| {
        let n = u16::from_le_bytes([BENCH[at], BENCH[at + 1]]) as usize;
        let demo = &BENCH[at + 2..at + 2 + 8 * n];
        at += 2 + 8 * n;
        demo
    })
}

/// PWM outputs kept in memory.
#[derive(Default)]
pub struct MemPwm(pub [u16; 8]);

impl Pwm for MemPwm {
    fn set_pulse_us(&mut self, channel: usize, pulse_us: u16) {
        if let Some(p) = self.0.get_mut(channel) {
            *p = pulse_us;
        }
    }
}

/// A clock the test advances by hand.
#[derive(Default)]
pub struct StepClock(pub u64);

impl Clock for StepClock {
    fn now_us(&self) -> u64 {
        self.0
    }
}

/// Counts executed instructions with the SysTick: under `-icount shift=0` QEMU's virtual time advances 1 ns
/// per instruction, and the SysTick counts virtual time. The ratio is calibrated on a loop of known length
/// instead of assuming the board's clock.
pub struct InstructionCounter {
    syst: SYST,
    per_tick: f32,
}

const RELOAD: u32 = 0x00FF_FFFF;

impl InstructionCounter {
    /// Starts the SysTick and calibrates it.
    pub fn new(mut syst: SYST) -> Self {
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(RELOAD);
        syst.clear_current();
        syst.enable_counter();
        let mut c = Self {
            syst,
            per_tick: 1.0,
        };
        const ITERATIONS: u32 = 1_000_000;
        let start = c.ticks();
        busy_loop(ITERATIONS);
        let ticks = c.since(start);
        c.per_tick = (2 * ITERATIONS) as f32 / ticks.max(1) as f32;
        c
    }

    /// Instructions per SysTick tick, as calibrated.
    pub fn per_tick(&self) -> f32 {
        self.per_tick
    }

    /// The raw down-counter.
    pub fn ticks(&self) -> u32 {
        let _ = &self.syst;
        SYST::get_current()
    }

    /// Ticks since `start` (spans shorter than 2^24 ticks).
    pub fn since(&self, start: u32) -> u32 {
        start.wrapping_sub(self.ticks()) & RELOAD
    }

    /// Instructions in `ticks`.
    pub fn instructions(&self, ticks: u64) -> u64 {
        (ticks as f64 * self.per_tick as f64) as u64
    }
}

/// Exactly two instructions per iteration (`subs`, `bne`).
#[inline(never)]
fn busy_loop(n: u32) {
    // Safety: touches only the register it is given.
    unsafe {
        core::arch::asm!("2:", "subs {0}, {0}, #1", "bne 2b", inout(reg) n => _, options(nomem, nostack));
    }
}
