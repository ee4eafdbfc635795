//! A small valid model table for tests and examples on every side of the link (the device's, the emulator's,
//! the end-to-end tests'), so that none of them writes its own.

use super::{model_table, ModelSpec};
use crate::message::ModelKind;

/// A valid model table of `models` models (2-D, `states` states, left-to-right, unit covariances), model
/// `i` of concept `i`, the means shifted by `shift` so that two examples differ.
///
/// # Panics
/// When `models` exceeds the table's capacity (64).
pub fn example_model_table(models: usize, states: usize, shift: f32) -> Vec<u8> {
    let n = states.max(1);
    let d = 2;
    let mut log_init = vec![f32::NEG_INFINITY; n];
    log_init[0] = 0.0;
    let mut log_trans = vec![f32::NEG_INFINITY; n * n];
    for i in 0..n {
        if i + 1 < n {
            log_trans[i * n + i] = 0.5f32.ln();
            log_trans[i * n + i + 1] = 0.5f32.ln();
        } else {
            log_trans[i * n + i] = 0.0;
        }
    }
    // U = I packed lower-triangular: (1), (0, 1).
    let chol: Vec<f32> = (0..n).flat_map(|_| [1.0, 0.0, 1.0]).collect();
    let log_norm = vec![-(2.0 * std::f32::consts::PI).ln(); n];
    let names: Vec<String> = (0..models).map(|i| format!("concept{i}")).collect();
    let means: Vec<Vec<f32>> = (0..models)
        .map(|m| {
            (0..n * d)
                .map(|k| shift + m as f32 + (k % d) as f32 * 0.5 + (k / d) as f32)
                .collect()
        })
        .collect();
    let specs: Vec<ModelSpec<'_>> = (0..models)
        .map(|i| ModelSpec {
            id: i as u16,
            kind: ModelKind::Prototype,
            concept_id: i as u16,
            name: &names[i],
            log_init: &log_init,
            log_trans: &log_trans,
            means: &means[i],
            chol: &chol,
            log_norm: &log_norm,
            calibration: crate::recall::Calibration::DEFAULT,
        })
        .collect();
    model_table(&specs).expect("the example is a valid table")
}
