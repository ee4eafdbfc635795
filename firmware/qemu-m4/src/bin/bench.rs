//! Benchmark: instructions per feature frame of the streaming scorer for 12 models of 10 states in 2-D
//! (full covariance, dense transitions) fitted on real demos, read in place from the table bytes as the
//! device reads its flash slot. Prints `instructions_per_frame: N`.
//!
//! Also prints the cost of the same models made left-to-right (only `i -> i` and `i -> i+1` kept, rows
//! renormalised): such sparse models run in the log domain (see `marionette_firmware::forward`).
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use marionette_firmware::Scorer;
use marionette_protocol::table::{ModelTable, LOG_ZERO};
use marionette_qemu_m4::{bench_demos, fail, frames, pass, InstructionCounter, MODELS};

/// Streams every benchmark demo through the scorer; returns instructions per frame, frames and the sum of
/// the best log-likelihoods (a checksum of the run).
fn measure(
    counter: &InstructionCounter,
    scorer: &mut Scorer,
    table: &ModelTable<'_>,
) -> (u64, u64, f32) {
    let (mut ticks, mut n_frames, mut best_sum) = (0u64, 0u64, 0.0f32);
    for demo in bench_demos() {
        scorer.begin(table);
        for f in frames(demo) {
            let start = counter.ticks();
            scorer.push(table, &f);
            ticks += counter.since(start) as u64;
            n_frames += 1;
        }
        best_sum += scorer.best(table).map_or(0.0, |(s, _)| s.log_likelihood);
    }
    (
        counter.instructions(ticks) / n_frames.max(1),
        n_frames,
        best_sum,
    )
}

#[repr(C, align(4))]
struct Aligned([u8; 16 * 1024]);

/// A copy of `table` in `buf` with every model made left-to-right.
fn left_to_right<'b>(table: &ModelTable<'_>, buf: &'b mut Aligned) -> Option<&'b [u8]> {
    let bytes = table.bytes();
    let out = buf.0.get_mut(..bytes.len())?;
    out.copy_from_slice(bytes);
    let put = |out: &mut [u8], word: usize, v: f32| {
        out[4 * word..4 * word + 4].copy_from_slice(&v.to_le_bytes())
    };
    for (i, m) in table.models().enumerate() {
        let n = m.n_states;
        let base = table.arrays_word(i)?;
        let (log_trans, trans) = (base + n, base + n + n * n);
        for r in 0..n {
            let keep = |c: usize| c == r || c == r + 1;
            let sum: f32 = (0..n)
                .filter(|&c| keep(c))
                .map(|c| m.trans.get(r * n + c))
                .sum();
            for c in 0..n {
                let p = if keep(c) {
                    m.trans.get(r * n + c) / sum
                } else {
                    0.0
                };
                put(out, trans + r * n + c, p);
                put(
                    out,
                    log_trans + r * n + c,
                    if p > 0.0 { libm_ln(p) } else { LOG_ZERO },
                );
            }
        }
    }
    Some(out)
}

fn libm_ln(x: f32) -> f32 {
    marionette_firmware::math::ln(x)
}

#[entry]
fn main() -> ! {
    let Some(p) = cortex_m::Peripherals::take() else {
        fail()
    };
    let counter = InstructionCounter::new(p.SYST);
    let Ok(table) = ModelTable::parse(MODELS) else {
        hprintln!("bench: the fixture table is invalid");
        fail()
    };
    let mut scorer = Scorer::new();
    let (per_frame, n_frames, checksum) = measure(&counter, &mut scorer, &table);
    hprintln!(
        "models: {} states: 10 dim: 2 frames: {}",
        table.len(),
        n_frames
    );
    hprintln!(
        "calibration: {} instructions per SysTick tick",
        counter.per_tick()
    );
    hprintln!("checksum: {}", checksum);

    let Some(buf) = cortex_m::singleton!(: Aligned = Aligned([0; 16 * 1024])) else {
        fail()
    };
    match left_to_right(&table, buf).map(ModelTable::parse) {
        Some(Ok(lr)) => {
            let (lr_per_frame, _, lr_checksum) = measure(&counter, &mut scorer, &lr);
            hprintln!(
                "left-to-right variant (log domain): {} per frame, checksum {}",
                lr_per_frame,
                lr_checksum
            );
        }
        _ => {
            hprintln!("bench: the left-to-right variant is invalid");
            fail()
        }
    }
    hprintln!("instructions_per_frame: {}", per_frame);
    pass()
}
