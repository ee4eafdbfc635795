//! The QEMU fixtures (written by `qemu-m4/fixtures/generate.py`, an independent Python writer of the table
//! format) parse, validate and score on the host exactly as the generator's f64 reference says.

use marionette_firmware::Scorer;
use marionette_protocol::table::ModelTable;

mod expected {
    include!("../qemu-m4/fixtures/expected.rs");
}

#[test]
fn the_python_written_table_validates_and_scores_like_the_reference() {
    let bytes = include_bytes!("../qemu-m4/fixtures/models.bin");
    assert_eq!(marionette_protocol::crc32(bytes), expected::MODELS_CRC);
    let table = ModelTable::parse(bytes).unwrap();
    assert_eq!(table.len(), 12);
    let frames: Vec<f32> = include_bytes!("../qemu-m4/fixtures/selftest.bin")
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    let mut scorer = Scorer::new();
    scorer.begin(&table);
    for f in frames.chunks_exact(2) {
        scorer.push(&table, f);
    }
    let ranking = scorer.ranking(&table);
    for (got, &(id, want)) in ranking.scores.iter().zip(&expected::EXPECTED) {
        assert_eq!(got.model_id, id);
        let err = (got.log_likelihood as f64 - want).abs();
        assert!(
            err <= (1e-3 * want.abs()).max(1e-2),
            "model {id}: {} vs {want}",
            got.log_likelihood
        );
    }
    assert_eq!(ranking.best_name, "circle");
}
