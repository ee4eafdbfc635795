//! Instructions per feature frame of the firmware's streaming scorer on the largest model table it takes
//! (64 models × 16 states × 4-D, full covariance), read in place from the table sectors as the board
//! reads a slot. Runs under QEMU `netduinoplus2` with `-icount shift=0` (one instruction per nanosecond of
//! virtual time) and semihosting (`bench.sh`); TIM2 counts virtual time, calibrated on a loop of known
//! length. Prints the mean and the worst frame of a dense table (the scorer's scaled fast path) and of a
//! left-to-right one (exact zeros: the log-domain path), and the worst converted at 168 MHz, one
//! instruction a cycle. Then what authentication costs here: checking the tag of a signed 4-D feature frame
//! (the HMAC of its signed bytes) and of the whole largest table (HMAC-SHA256 over its 198 KB, read from the
//! table sectors, as the device checks a table's trailer at activation). Not the image: a measurement.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use marionette_firmware::protocol::auth::{Authenticator, Key};
use marionette_firmware::protocol::signed::{encode_signed_request, open_request};
use marionette_firmware::protocol::table::ModelTable;
use marionette_firmware::protocol::{FeatureFrame, Request, MAX_PACKET};
use marionette_firmware::Scorer;
use stm32f4::stm32f405 as pac;

include!(concat!(env!("OUT_DIR"), "/bench_tables.rs"));

#[repr(C, align(4))]
struct Aligned<const N: usize>([u8; N]);

#[link_section = ".bench_tables.dense"]
static DENSE: Aligned<DENSE_LEN> = Aligned(*include_bytes!(concat!(
    env!("OUT_DIR"),
    "/largest_dense.bin"
)));
#[link_section = ".bench_tables.ltr"]
static LTR: Aligned<LTR_LEN> = Aligned(*include_bytes!(concat!(
    env!("OUT_DIR"),
    "/largest_ltr.bin"
)));

const FRAMES: usize = 120;

fn ticks() -> u32 {
    // Safety: reading TIM2's counter has no side effect.
    unsafe { (*pac::TIM2::ptr()).cnt().read().bits() }
}

/// Exactly two instructions per iteration (`subs`, `bne`).
#[inline(never)]
fn busy_loop(n: u32) {
    // Safety: touches only the register it is given.
    unsafe {
        core::arch::asm!("2:", "subs {0}, {0}, #1", "bne 2b", inout(reg) n => _, options(nomem, nostack));
    }
}

/// splitmix64 in f32, for the frames.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// (mean, worst) instructions per frame over demos of frames near the models' means and far off them
/// (which sends the scaled pass into its log-domain fallback).
fn measure(scorer: &mut Scorer, table: &ModelTable<'_>, per_tick: f32) -> (u32, u32) {
    let mut rng = Rng(3);
    let (mut total, mut worst) = (0u64, 0u32);
    for demo in 0..2 {
        scorer.begin(table);
        for _ in 0..FRAMES / 2 {
            let spread = if demo == 0 { 6.0 } else { 60.0 };
            let f = [0; 4].map(|_: u8| spread * (rng.uniform() - 0.5));
            let start = ticks();
            scorer.push(table, &f);
            let n = (ticks().wrapping_sub(start) as f32 * per_tick) as u32;
            total += n as u64;
            worst = worst.max(n);
        }
    }
    ((total / FRAMES as u64) as u32, worst)
}

/// (signed 4-D frame, whole table) instructions to check a tag; `None` when a tag does not verify.
fn tag_costs(table: &[u8], per_tick: f32) -> Option<(u32, u32)> {
    let auth = Authenticator::new(&Key::from_bytes([0x42; 32]));
    let frame = Request::Frame(FeatureFrame {
        values: heapless::Vec::from_slice(&[0.25, -1.5, 3.0, 0.125]).ok()?,
    });
    let mut packet = [0u8; MAX_PACKET];
    let (n, _) = encode_signed_request(9, &frame, 1 << 40, &auth, &mut packet).ok()?;
    let signature = open_request(&packet[..n]).ok()?.signature?;
    let start = ticks();
    let frame_ok = signature.verify(&auth);
    let frame_cost = (ticks().wrapping_sub(start) as f32 * per_tick) as u32;
    let tag = auth.table_tag(table);
    let start = ticks();
    let table_ok = auth.verify_table(table, &tag);
    let table_cost = (ticks().wrapping_sub(start) as f32 * per_tick) as u32;
    (frame_ok && table_ok).then_some((frame_cost, table_cost))
}

#[entry]
fn main() -> ! {
    let Some(dp) = pac::Peripherals::take() else {
        exit(debug::EXIT_FAILURE)
    };
    // TIM2 counting every cycle of its clock (QEMU: 1 GHz of virtual time, one instruction a ns).
    dp.RCC.apb1enr().modify(|_, w| w.tim2en().set_bit());
    // Safety: any prescaler and reload are valid.
    dp.TIM2.psc().write(|w| unsafe { w.bits(0) });
    dp.TIM2.arr().write(|w| unsafe { w.bits(u32::MAX) });
    dp.TIM2.egr().write(|w| w.ug().set_bit());
    dp.TIM2.cr1().write(|w| w.cen().set_bit());
    const CALIBRATION: u32 = 1_000_000;
    let start = ticks();
    busy_loop(CALIBRATION);
    let per_tick = (2 * CALIBRATION) as f32 / ticks().wrapping_sub(start).max(1) as f32;
    let (Ok(dense), Ok(ltr)) = (ModelTable::open(&DENSE.0), ModelTable::open(&LTR.0)) else {
        hprintln!("frame-bench: a benchmark table does not open");
        exit(debug::EXIT_FAILURE)
    };
    let mut scorer = Scorer::new();
    let (dense_mean, dense_worst) = measure(&mut scorer, &dense, per_tick);
    let (ltr_mean, ltr_worst) = measure(&mut scorer, &ltr, per_tick);
    let worst = dense_worst.max(ltr_worst);
    hprintln!(
        "largest table: {} models x 16 states x 4-D, {} bytes (dense), {} bytes (left-to-right)",
        dense.len(),
        DENSE_LEN,
        LTR_LEN
    );
    hprintln!("instructions per tick (calibrated): {}", per_tick);
    hprintln!(
        "dense: mean {} instructions per frame, worst {}",
        dense_mean,
        dense_worst
    );
    hprintln!(
        "left-to-right: mean {} instructions per frame, worst {}",
        ltr_mean,
        ltr_worst
    );
    hprintln!("worst_frame_instructions: {}", worst);
    hprintln!(
        "worst frame at 168 MHz, one instruction a cycle: {} us",
        worst / 168
    );
    let Some((frame_tag, table_tag)) = tag_costs(&DENSE.0, per_tick) else {
        hprintln!("frame-bench: a tag does not verify");
        exit(debug::EXIT_FAILURE)
    };
    hprintln!("frame_tag_instructions: {}", frame_tag);
    hprintln!(
        "table_tag_instructions: {} ({} bytes)",
        table_tag,
        DENSE_LEN
    );
    hprintln!(
        "tags at 168 MHz, one instruction a cycle: frame {} us, table {} ms",
        frame_tag / 168,
        table_tag / 168_000
    );
    exit(debug::EXIT_SUCCESS)
}

/// Ends QEMU with `status` (semihosting).
fn exit(status: debug::ExitStatus) -> ! {
    debug::exit(status);
    loop {
        cortex_m::asm::wfi();
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("frame-bench: {}", info);
    exit(debug::EXIT_FAILURE)
}
