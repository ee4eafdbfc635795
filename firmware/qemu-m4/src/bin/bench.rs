//! Benchmark: instructions per feature frame of the streaming scorer for 12 models of 10 states in 2-D
//! (full covariance) fitted on real demos, read in place from the table bytes as the device reads its
//! flash slot, over 10 held-out demos. Two tables: ergodic (dense transitions, `fixtures/generate.py`),
//! printed as `instructions_per_frame: N`, and left-to-right as the learner fits them (exact zeros,
//! `host/tests/device_bench_fixture.rs`), printed as `instructions_per_frame_left_to_right: N`.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use marionette_firmware::Scorer;
use marionette_protocol::table::ModelTable;
use marionette_qemu_m4::{bench_demos, fail, frames, pass, InstructionCounter, MODELS, MODELS_LR};

/// Streams every benchmark demo through the scorer; returns instructions per frame (mean and worst),
/// frames, the sum of the best log-likelihoods (a checksum of the run) and the instructions of one
/// `best` at a demo's end (mean: what an early guess or the ranking's decision adds).
fn measure(
    counter: &InstructionCounter,
    scorer: &mut Scorer,
    table: &ModelTable<'_>,
) -> (u64, u64, u64, f32, u64) {
    let (mut ticks, mut worst, mut n_frames, mut best_sum) = (0u64, 0u32, 0u64, 0.0f32);
    let (mut best_ticks, mut demos) = (0u64, 0u64);
    for demo in bench_demos() {
        scorer.begin(table);
        for f in frames(demo) {
            let start = counter.ticks();
            scorer.push(table, &f);
            let t = counter.since(start);
            ticks += t as u64;
            worst = worst.max(t);
            n_frames += 1;
        }
        let start = counter.ticks();
        let best = scorer.best(table);
        best_ticks += counter.since(start) as u64;
        demos += 1;
        best_sum += best.map_or(0.0, |(s, _, _)| s.log_likelihood);
    }
    (
        counter.instructions(ticks) / n_frames.max(1),
        counter.instructions(worst as u64),
        n_frames,
        best_sum,
        counter.instructions(best_ticks) / demos.max(1),
    )
}

fn parse(bytes: &'static [u8], what: &str) -> ModelTable<'static> {
    match ModelTable::parse(bytes) {
        Ok(t) => t,
        Err(_) => {
            hprintln!("bench: the {} fixture table is invalid", what);
            fail()
        }
    }
}

#[entry]
fn main() -> ! {
    let Some(p) = cortex_m::Peripherals::take() else {
        fail()
    };
    let counter = InstructionCounter::new(p.SYST);
    let (ergodic, lr) = (parse(MODELS, "ergodic"), parse(MODELS_LR, "left-to-right"));
    let mut scorer = Scorer::new();
    let (per_frame, worst, n_frames, checksum, best) = measure(&counter, &mut scorer, &ergodic);
    let (lr_per_frame, lr_worst, _, lr_checksum, lr_best) = measure(&counter, &mut scorer, &lr);
    hprintln!(
        "models: {} + {} states: 10 dim: 2 frames: {}",
        ergodic.len(),
        lr.len(),
        n_frames
    );
    hprintln!(
        "calibration: {} instructions per SysTick tick",
        counter.per_tick()
    );
    hprintln!("ergodic: worst frame {}, checksum {}", worst, checksum);
    hprintln!(
        "left-to-right: worst frame {}, checksum {}",
        lr_worst,
        lr_checksum
    );
    hprintln!(
        "best (the decision of an early guess or a ranking): {} instructions ergodic, {} left-to-right (a chain's log-likelihood is summed there)",
        best,
        lr_best
    );
    hprintln!("instructions_per_frame: {}", per_frame);
    hprintln!("instructions_per_frame_left_to_right: {}", lr_per_frame);
    pass()
}
