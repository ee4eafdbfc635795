//! Benchmark: instructions per feature frame of the streaming scorer for 12 models of 10 states in 2-D
//! (full covariance, dense transitions) fitted on real demos, read in place from the table bytes as the
//! device reads its flash slot. Prints `instructions_per_frame: N`.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use marionette_firmware::Scorer;
use marionette_protocol::table::ModelTable;
use marionette_qemu_m4::{bench_demos, fail, frames, pass, InstructionCounter, MODELS};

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
    let (mut ticks, mut n_frames, mut best_sum) = (0u64, 0u64, 0.0f32);
    for demo in bench_demos() {
        scorer.begin(&table);
        for f in frames(demo) {
            let start = counter.ticks();
            scorer.push(&table, &f);
            ticks += counter.since(start) as u64;
            n_frames += 1;
        }
        best_sum += scorer.best(&table).map_or(0.0, |(s, _)| s.log_likelihood);
    }
    let per_frame = counter.instructions(ticks) / n_frames.max(1);
    hprintln!(
        "models: {} states: 10 dim: 2 frames: {}",
        table.len(),
        n_frames
    );
    hprintln!(
        "calibration: {} instructions per SysTick tick",
        counter.per_tick()
    );
    hprintln!("checksum: {}", best_sum);
    hprintln!("instructions_per_frame: {}", per_frame);
    pass()
}
