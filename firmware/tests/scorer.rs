//! The streaming scorer against an independent f64 log-domain forward pass.

mod common;

use common::{table_of, Hmm, Rng};
use marionette_firmware::{score_sequence, Scorer};
use marionette_protocol::table::ModelTable;

fn agree(f32_ll: f32, f64_ll: f64) -> bool {
    let err = (f32_ll as f64 - f64_ll).abs();
    f32_ll.is_finite() && err <= (1e-3 * f64_ll.abs()).max(1e-2)
}

#[test]
fn matches_the_reference_on_random_models() {
    let mut rng = Rng(7);
    for case in 0..120 {
        let (n, d) = (1 + case % 16, 1 + case % 4);
        let hmm = Hmm::random(&mut rng, n, d, case % 3 == 0);
        let bytes = table_of(std::slice::from_ref(&hmm));
        let table = ModelTable::parse(&bytes).unwrap();
        let other = Hmm::random(&mut rng, n, d, false);
        for source in [&hmm, &other] {
            let x = source.sample(&mut rng, 20 + case * 5);
            let (got, want) = (
                score_sequence(&table.model(0).unwrap(), &x),
                hmm.reference_log_likelihood(&x),
            );
            assert!(agree(got, want), "case {case} n {n} d {d}: {got} vs {want}");
        }
    }
}

#[test]
fn underflowing_frames_fall_back_to_the_log_domain() {
    // Left-to-right model; data from far away and from the last state first: the reachable states have
    // negligible density, so the scaled step's c_t underflows.
    let mut rng = Rng(3);
    let hmm = Hmm::random(&mut rng, 10, 2, true);
    let bytes = table_of(std::slice::from_ref(&hmm));
    let table = ModelTable::parse(&bytes).unwrap();
    let m = table.model(0).unwrap();
    let mut x: Vec<f32> = vec![];
    for t in 0..60 {
        let s = 9 - (t / 6);
        x.extend([
            hmm.means[s * 2] as f32 + 0.1,
            hmm.means[s * 2 + 1] as f32 - 0.1,
        ]);
    }
    let (got, want) = (score_sequence(&m, &x), hmm.reference_log_likelihood(&x));
    assert!(agree(got, want), "{got} vs {want}");
    // Huge but finite features stay finite.
    let huge = [1e30f32, -1e30, 3e38, -3e38];
    assert!(score_sequence(&m, &huge).is_finite());
}

#[test]
fn streaming_ranking_matches_the_reference_ranking() {
    let mut rng = Rng(11);
    let hmms: Vec<Hmm> = (0..12)
        .map(|i| Hmm::random(&mut rng, 10, 2, i % 2 == 0))
        .collect();
    let bytes = table_of(&hmms);
    let table = ModelTable::parse(&bytes).unwrap();
    let x = hmms[5].sample(&mut rng, 80);
    let mut scorer = Scorer::new();
    scorer.begin(&table);
    for f in x.chunks_exact(2) {
        scorer.push(&table, f);
    }
    let ranking = scorer.ranking(&table);
    assert_eq!(ranking.frames, 80);
    let mut want: Vec<(usize, f64)> = hmms
        .iter()
        .map(|h| h.reference_log_likelihood(&x))
        .enumerate()
        .collect();
    want.sort_by(|a, b| b.1.total_cmp(&a.1));
    let got: Vec<u16> = ranking.scores.iter().map(|s| s.model_id).collect();
    let want_ids: Vec<u16> = want.iter().map(|w| w.0 as u16).collect();
    assert_eq!(got, want_ids);
    for s in &ranking.scores {
        assert!(agree(
            s.log_likelihood,
            hmms[s.model_id as usize].reference_log_likelihood(&x)
        ));
    }
    // What the device recognises: the best prototype (table_of makes even ids prototypes).
    let proto = want.iter().find(|w| w.0 % 2 == 0).unwrap().0;
    assert_eq!(ranking.best_name, common::NAMES[proto % 6]);
    let (best, _, name) = scorer.best(&table).unwrap();
    assert_eq!(
        (best.model_id, name),
        (proto as u16, common::NAMES[proto % 6])
    );
}

#[test]
fn ties_rank_by_model_id() {
    let mut rng = Rng(1);
    let h = Hmm::random(&mut rng, 3, 2, false);
    let bytes = table_of(&[h.clone(), h.clone(), h]);
    let table = ModelTable::parse(&bytes).unwrap();
    let mut scorer = Scorer::new();
    scorer.begin(&table);
    scorer.push(&table, &[0.5, 0.5]);
    let ids: Vec<u16> = scorer
        .ranking(&table)
        .scores
        .iter()
        .map(|s| s.model_id)
        .collect();
    assert_eq!(ids, [0, 1, 2]);
}

#[test]
fn ram_per_scorer_is_the_forward_state_only() {
    // 64 models × ((16 alphas + log-likelihood + modes + a chain's reach) × 4 bytes + a 12-byte place in
    // the table), counters.
    let size = std::mem::size_of::<Scorer>();
    assert!(size <= 64 * (19 * 4 + 12) + 16, "{size}");
}

#[test]
fn unaligned_tables_score_the_same_as_aligned_ones() {
    let mut rng = Rng(17);
    for case in 0..4 {
        let hmm = Hmm::random(&mut rng, 3 + case * 4, 1 + case, case % 2 == 0);
        let bytes = table_of(std::slice::from_ref(&hmm));
        // One u32 buffer seen as bytes: the table at a 4-byte boundary, then one byte past it.
        let mut words = vec![0u32; bytes.len() / 4 + 2];
        let raw: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
        raw[4..4 + bytes.len()].copy_from_slice(&bytes);
        let mut shifted = raw.to_vec();
        shifted.copy_within(4..4 + bytes.len(), 5);
        let aligned = ModelTable::parse(&raw[4..4 + bytes.len()]).unwrap();
        let unaligned = ModelTable::parse(&shifted[5..5 + bytes.len()]).unwrap();
        assert!(aligned.as_f32().is_some() && unaligned.as_f32().is_none());
        let x = hmm.sample(&mut rng, 40);
        let run = |t: &ModelTable<'_>| {
            let mut s = Scorer::new();
            s.begin(t);
            x.chunks_exact(hmm.d).for_each(|f| s.push(t, f));
            s.log_likelihood(0).unwrap()
        };
        let (a, b) = (run(&aligned), run(&unaligned));
        assert_eq!(a.to_bits(), b.to_bits(), "case {case}: {a} vs {b}");
        assert_eq!(
            a.to_bits(),
            score_sequence(&unaligned.model(0).unwrap(), &x).to_bits()
        );
    }
}

#[test]
fn true_zero_probabilities_score_like_the_reference() {
    let mut rng = Rng(23);
    for case in 0..36 {
        let mut hmm = Hmm::random(&mut rng, 2 + case % 15, 1 + case % 4, true);
        // The left-to-right floors become real zeros: ln 0 = -inf, written as LOG_ZERO.
        hmm.trans
            .iter_mut()
            .chain(hmm.init.iter_mut())
            .filter(|p| **p < 1e-20)
            .for_each(|p| *p = 0.0);
        let bytes = table_of(std::slice::from_ref(&hmm));
        let table = ModelTable::parse(&bytes).unwrap();
        assert!(hmm.n == 1 || table.model(0).unwrap().trans.iter().any(|t| t == 0.0));
        let other = Hmm::random(&mut rng, hmm.n, hmm.d, false);
        for source in [&hmm, &other] {
            let x = source.sample(&mut rng, 30 + 5 * case);
            let (got, want) = (
                score_sequence(&table.model(0).unwrap(), &x),
                hmm.reference_log_likelihood(&x),
            );
            assert!(agree(got, want), "case {case}: {got} vs {want}");
        }
    }
}

#[test]
fn the_scorer_scores_sparse_models_like_the_reference() {
    let mut rng = Rng(29);
    let mut hmms: Vec<Hmm> = (0..6)
        .map(|i| Hmm::random(&mut rng, 8, 2, i % 2 == 0))
        .collect();
    for h in hmms.iter_mut().step_by(2) {
        h.trans
            .iter_mut()
            .filter(|p| **p < 1e-20)
            .for_each(|p| *p = 0.0);
    }
    let bytes = table_of(&hmms);
    let table = ModelTable::parse(&bytes).unwrap();
    for source in &hmms {
        let x = source.sample(&mut rng, 120);
        let mut scorer = Scorer::new();
        scorer.begin(&table);
        x.chunks_exact(2).for_each(|f| scorer.push(&table, f));
        for (i, h) in hmms.iter().enumerate() {
            let (got, want) = (
                scorer.log_likelihood(i).unwrap(),
                h.reference_log_likelihood(&x),
            );
            assert!(agree(got, want), "model {i}: {got} vs {want}");
        }
    }
}

/// A left-to-right model with exact zeros (the banded step) and one with a skip (band 2).
fn banded(rng: &mut Rng, n: usize, d: usize, skip: bool) -> Hmm {
    let mut hmm = Hmm::random(rng, n, d, true);
    for i in 0..n {
        for j in 0..n {
            let keep = j == i || j == i + 1 || (skip && j == i + 2);
            hmm.trans[i * n + j] = if keep { 0.2 + rng.uniform() } else { 0.0 };
        }
        let s: f64 = hmm.trans[i * n..(i + 1) * n].iter().sum();
        hmm.trans[i * n..(i + 1) * n]
            .iter_mut()
            .for_each(|v| *v /= s);
    }
    hmm.init
        .iter_mut()
        .enumerate()
        .for_each(|(i, p)| *p = f64::from(i == 0));
    hmm
}

#[test]
fn banded_models_keep_the_shares_f32_would_lose() {
    // Data from the last state first, then walking back through the chain: the states behind the front
    // decay far below what f32 holds, and are exactly what the later frames need.
    let mut rng = Rng(31);
    for (case, skip) in [(0, false), (1, true), (2, false)] {
        let hmm = banded(&mut rng, 10, 2, skip);
        let bytes = table_of(std::slice::from_ref(&hmm));
        let table = ModelTable::parse(&bytes).unwrap();
        let m = table.model(0).unwrap();
        let mut x: Vec<f32> = vec![];
        for t in 0..80 {
            let s = if case == 2 {
                (t / 3) % 10
            } else {
                9 - (t / 8).min(9)
            };
            x.extend([
                hmm.means[s * 2] as f32 + 0.1,
                hmm.means[s * 2 + 1] as f32 - 0.1,
            ]);
        }
        let (got, want) = (score_sequence(&m, &x), hmm.reference_log_likelihood(&x));
        assert!(agree(got, want), "case {case}: {got} vs {want}");
        // Streamed frame by frame, the forward state gives the same figure bit for bit, and every state
        // the chain has reached stays in the log domain, however far behind the chain it is.
        let mut f = marionette_firmware::Forward::new();
        for (t, v) in x.chunks_exact(2).enumerate() {
            marionette_firmware::forward_step(&m, &mut f, v, t == 0);
            assert!(f.log_likelihood().is_finite(), "case {case} frame {t}");
        }
        assert_eq!(f.log_states(), 0x3ff, "case {case}");
        assert_eq!(f.log_likelihood().to_bits(), got.to_bits());
    }
}

#[test]
fn banded_models_match_the_reference_on_their_own_and_other_data() {
    let mut rng = Rng(37);
    for case in 0..60 {
        let (n, d) = (2 + case % 15, 1 + case % 4);
        let mut hmm = banded(&mut rng, n, d, case % 4 == 1);
        if case % 5 == 3 {
            // A transition too small for f32's linear products, as the learner can fit one (e^-147).
            let i = (n - 1) / 2;
            hmm.trans[i * n + i] = 1e-64;
            let s: f64 = hmm.trans[i * n..(i + 1) * n].iter().sum();
            hmm.trans[i * n..(i + 1) * n]
                .iter_mut()
                .for_each(|v| *v /= s);
        }
        let bytes = table_of(std::slice::from_ref(&hmm));
        let table = ModelTable::parse(&bytes).unwrap();
        let other = Hmm::random(&mut rng, n, d, false);
        for source in [&hmm, &other] {
            let x = source.sample(&mut rng, 20 + case * 4);
            let (got, want) = (
                score_sequence(&table.model(0).unwrap(), &x),
                hmm.reference_log_likelihood(&x),
            );
            assert!(agree(got, want), "case {case} n {n} d {d}: {got} vs {want}");
        }
    }
}

#[test]
fn chains_stay_within_the_bound_over_long_demonstrations() {
    // 3,000 frames walking through the chain and back to its start over and over (a left-to-right model
    // cannot go back: its early states fall behind by hundreds of nats and are needed again). The
    // chain step's error grows at most linearly in the frames: log_add within ~1e-6 per call, and the
    // f32 log-likelihood rounded by half an ulp at each of its T / 8 shifts. The bound checked,
    // 1e-2 + 2e-6 T + (T / 8) (eps / 2) |ll|, is far inside the agreement tolerance (1e-3 |ll|).
    let mut rng = Rng(41);
    for (case, skip) in [(0, false), (1, true)] {
        let hmm = banded(&mut rng, 10, 2, skip);
        let bytes = table_of(std::slice::from_ref(&hmm));
        let table = ModelTable::parse(&bytes).unwrap();
        let m = table.model(0).unwrap();
        let frames = 3000;
        let mut x: Vec<f32> = vec![];
        for t in 0..frames {
            let s = (t / 7) % 10;
            let wobble = ((t * 37) % 11) as f32 * 0.05;
            x.extend([
                hmm.means[s * 2] as f32 + wobble,
                hmm.means[s * 2 + 1] as f32 - wobble,
            ]);
        }
        let (got, want) = (score_sequence(&m, &x), hmm.reference_log_likelihood(&x));
        let err = (got as f64 - want).abs();
        println!("case {case}: {frames} frames, ll {want:.3}, error {err:.2e}");
        assert!(agree(got, want), "case {case}: {got} vs {want}");
        let shifts = frames as f64 / 8.0;
        let bound = 1e-2 + 2e-6 * frames as f64 + shifts * f32::EPSILON as f64 / 2.0 * want.abs();
        assert!(
            err <= bound,
            "case {case}: error {err} over {frames} frames (bound {bound})"
        );
    }
}
