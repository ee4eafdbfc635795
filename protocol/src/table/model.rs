//! The model table: every HMM the scorer runs, read in place.

use super::{open_header, record, records_of, F32s, TableError, MAX_MODELS, MAX_STATES};
use super::{u32_at, TABLE_HEADER};
use crate::message::ModelKind;
use crate::recall::{Calibration, RecallConfig, RecallRule, ScoreNorm};
use crate::{MAX_DIM, MAX_NAME};

/// First bytes of a model table.
pub const MODEL_MAGIC: [u8; 4] = *b"MMDL";
/// Model table format version.
pub const MODEL_TABLE_VERSION: u16 = 2;
/// Bytes of a model record before its arrays.
pub const MODEL_RECORD_HEADER: usize = 48;
/// The band of a model whose transitions go backwards (or jump 255 states or more): dense.
pub const DENSE_BAND: u8 = 255;
/// Flag bit of the model table header (byte 13): the rejection thresholds apply.
pub const FLAG_REJECT: u8 = 1;

/// `-0.5 * ln(2 pi)`, the per-dimension part of a Gaussian's log normaliser.
const HALF_LN_2PI: f32 = 0.918_938_5;

/// A model table over bytes (in flash, or a host buffer).
#[derive(Debug, Clone, Copy)]
pub struct ModelTable<'a> {
    bytes: &'a [u8],
    count: u16,
    sequence: u32,
    recall: RecallConfig,
}

/// One HMM of a model table. Emissions are Gaussians given by their mean and the lower-triangular `U` with
/// `Sigma^-1 = U^T U`, so that `log b_j(x) = log_norm_j - 0.5 * ||U_j (x - mu_j)||^2`.
#[derive(Debug, Clone, Copy)]
pub struct ModelView<'a> {
    /// Model id (unique in the table).
    pub id: u16,
    /// Prototype (LTM) or exemplar (WM).
    pub kind: ModelKind,
    /// Concept the model belongs to.
    pub concept_id: u16,
    /// The concept's name bytes (UTF-8 in a validated table, at most 16 bytes); see [`ModelView::name`].
    pub name_bytes: &'a [u8],
    /// Number of states `n`.
    pub n_states: usize,
    /// Feature dimension `d`.
    pub dim: usize,
    /// The largest forward jump `j - i` of a non-zero `a_ij` when no transition goes backwards (0 for a
    /// chain that only stays, 1 for left-to-right...); [`DENSE_BAND`] otherwise. Checked against the
    /// transitions by [`ModelTable::validate`].
    pub band: u8,
    /// How the model's log-likelihood becomes a calibrated score, and its rejection threshold.
    pub calibration: Calibration,
    /// `ln pi_j`, `n` values.
    pub log_init: F32s<'a>,
    /// `ln a_ij`, row-major `n × n` (row = from).
    pub log_trans: F32s<'a>,
    /// `a_ij = exp(ln a_ij)`, precomputed by the host (100 `expf` per frame would cost 6k instructions).
    pub trans: F32s<'a>,
    /// Means, row-major `n × d`.
    pub means: F32s<'a>,
    /// `U` per state, packed lower triangle row by row (`U00, U10, U11, U20, ...`), `n × d(d+1)/2`.
    pub chol: F32s<'a>,
    /// `-0.5 d ln(2 pi) + sum_i ln U_ii` per state, `n` values.
    pub log_norm: F32s<'a>,
}

/// Values in the packed lower triangle of a `d × d` matrix.
pub(crate) const fn packed(d: usize) -> usize {
    d * (d + 1) / 2
}

/// Record length of a model with `n` states in `d` dimensions.
pub(crate) const fn record_len(n: usize, d: usize) -> usize {
    MODEL_RECORD_HEADER + 4 * (n + 2 * n * n + n * d + n * packed(d) + n)
}

/// The band of `n × n` row-major transitions: the largest `j - i` of a non-zero `a_ij`, or [`DENSE_BAND`]
/// when one goes backwards (`j < i`).
pub fn transition_band(n: usize, trans: impl IntoIterator<Item = f32>) -> u8 {
    let mut band = 0usize;
    for (k, a) in trans.into_iter().enumerate() {
        let (i, j) = (k / n.max(1), k % n.max(1));
        if a != 0.0 {
            if j < i {
                return DENSE_BAND;
            }
            band = band.max(j - i);
        }
    }
    band.min(DENSE_BAND as usize) as u8
}

fn f32_at(b: &[u8], at: usize) -> f32 {
    u32_at(b, at).map_or(f32::NAN, f32::from_bits)
}

fn len_of(head: &[u8]) -> usize {
    record_len(head[3] as usize, head[6] as usize)
}

impl<'a> ModelView<'a> {
    /// The concept's name; empty when it is not UTF-8 (a validated table always has UTF-8 names).
    pub fn name(&self) -> &'a str {
        core::str::from_utf8(self.name_bytes).unwrap_or("")
    }
}

impl<'a> ModelTable<'a> {
    /// Opens a table after checking its header and index only (cheap; the scorer calls it per frame).
    /// Use [`ModelTable::validate`] once before trusting the numbers.
    pub fn open(bytes: &'a [u8]) -> Result<Self, TableError> {
        let head = open_header(
            bytes,
            &MODEL_MAGIC,
            MODEL_TABLE_VERSION,
            MAX_MODELS,
            RecallRule::AllModels.byte(),
            FLAG_REJECT,
        )?;
        Ok(Self {
            bytes,
            count: head.count,
            sequence: head.sequence,
            recall: RecallConfig {
                rule: RecallRule::from_byte(head.rule).unwrap_or_default(),
                reject: head.flags & FLAG_REJECT != 0,
            },
        })
    }

    /// The table's sequence number, chosen by the host (larger is newer).
    pub fn sequence(&self) -> u32 {
        self.sequence
    }

    /// The recall rule and whether rejection applies.
    pub fn recall(&self) -> RecallConfig {
        self.recall
    }

    /// Opens and fully validates a table.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, TableError> {
        let table = Self::open(bytes)?;
        table.validate()?;
        Ok(table)
    }

    /// Number of models.
    pub fn len(&self) -> usize {
        self.count as usize
    }

    /// True when the table holds no model.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The table's bytes, trailer included.
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// The whole table as f32 words when it is 4-byte aligned on a little-endian target (a table's length
    /// is always a multiple of 4); lets the scorer take each model's arrays by index.
    pub fn as_f32(&self) -> Option<&'a [f32]> {
        F32s(self.bytes).as_slice()
    }

    /// Where model `i`'s arrays start, in f32 words from the table's start (`None` when the record is out
    /// of bounds or not 4-byte aligned). The arrays follow in the order of [`ModelView`]'s fields.
    pub fn arrays_word(&self, i: usize) -> Option<usize> {
        if i >= self.len() {
            return None;
        }
        let off = u32_at(self.bytes, TABLE_HEADER + 4 * i)? as usize + MODEL_RECORD_HEADER;
        off.is_multiple_of(4).then_some(off / 4)
    }

    /// Feature dimension of the models (all share it); `None` for an empty table.
    pub fn dim(&self) -> Option<usize> {
        self.model(0).map(|m| m.dim)
    }

    /// Model `i`, or `None` when its record is out of bounds or its fields out of range.
    pub fn model(&self, i: usize) -> Option<ModelView<'a>> {
        if i >= self.len() {
            return None;
        }
        let r = record(records_of(self.bytes), i, MODEL_RECORD_HEADER, len_of)?;
        let (n, d) = (r[3] as usize, r[6] as usize);
        if !(1..=MAX_STATES).contains(&n) || !(1..=MAX_DIM).contains(&d) {
            return None;
        }
        let kind = match r[2] {
            0 => ModelKind::Prototype,
            1 => ModelKind::Exemplar,
            _ => return None,
        };
        let name_len = r[7] as usize;
        if name_len > MAX_NAME {
            return None;
        }
        let name_bytes = &r[8..8 + name_len];
        let calibration = Calibration {
            norm: ScoreNorm::from_byte(r[25])?,
            offset: f32_at(r, 28),
            scale: f32_at(r, 32),
            reject_below: f32_at(r, 36),
        };
        // `record` returned exactly `record_len(n, d)` bytes: the splits below cannot fail.
        let body = r.get(MODEL_RECORD_HEADER..)?;
        let (log_init, body) = body.split_at_checked(4 * n)?;
        let (log_trans, body) = body.split_at_checked(4 * n * n)?;
        let (trans, body) = body.split_at_checked(4 * n * n)?;
        let (means, body) = body.split_at_checked(4 * n * d)?;
        let (chol, log_norm) = body.split_at_checked(4 * n * packed(d))?;
        Some(ModelView {
            id: u16::from_le_bytes([r[0], r[1]]),
            kind,
            concept_id: u16::from_le_bytes([r[4], r[5]]),
            name_bytes,
            n_states: n,
            dim: d,
            band: r[24],
            calibration,
            log_init: F32s(log_init),
            log_trans: F32s(log_trans),
            trans: F32s(trans),
            means: F32s(means),
            chol: F32s(chol),
            log_norm: F32s(log_norm),
        })
    }

    /// The models in order (skipping any that [`ModelTable::model`] refuses).
    pub fn models(&self) -> impl Iterator<Item = ModelView<'a>> + '_ {
        (0..self.len()).filter_map(|i| self.model(i))
    }

    /// Checks every record: ranges, reserved bytes zero, finite numbers and calibrations, probabilities that
    /// sum to 1, linear transitions equal to the exp of the log ones, the band of those transitions, positive
    /// Cholesky diagonals, normalisers that match, unique ids, one dimension.
    pub fn validate(&self) -> Result<(), TableError> {
        let mut dim = None;
        for i in 0..self.len() {
            let index = i as u16;
            let m = self.model(i).ok_or_else(|| self.why_refused(i))?;
            if *dim.get_or_insert(m.dim) != m.dim {
                return Err(TableError::MixedDims);
            }
            if (0..i).any(|k| self.model(k).map(|o| o.id) == Some(m.id)) {
                return Err(TableError::Duplicate { index });
            }
            if core::str::from_utf8(m.name_bytes).is_err() || !self.reserved_zero(i) {
                return Err(TableError::BadField { index });
            }
            if !m.calibration.is_valid() {
                return Err(TableError::BadNumber { index });
            }
            validate_model(&m, index)?;
        }
        Ok(())
    }

    /// True when record `i`'s reserved bytes (26..28, 40..48) and its name's padding are zero.
    fn reserved_zero(&self, i: usize) -> bool {
        let off = u32_at(self.bytes, TABLE_HEADER + 4 * i).unwrap_or(u32::MAX) as usize;
        let Some(r) = self.bytes.get(off..off.saturating_add(MODEL_RECORD_HEADER)) else {
            return false;
        };
        let name_len = (r[7] as usize).min(MAX_NAME);
        r[8 + name_len..24]
            .iter()
            .chain(&r[26..28])
            .chain(&r[40..48])
            .all(|&b| b == 0)
    }

    fn why_refused(&self, i: usize) -> TableError {
        let index = i as u16;
        let records = records_of(self.bytes);
        let off = u32_at(self.bytes, TABLE_HEADER + 4 * i).unwrap_or(u32::MAX) as usize;
        match records.get(off..off.saturating_add(MODEL_RECORD_HEADER)) {
            Some(head) if records.len() >= off + len_of(head) => TableError::BadField { index },
            Some(head) => TableError::Truncated {
                needed: (off + len_of(head) + super::TRAILER_LEN) as u32,
                len: self.bytes.len() as u32,
            },
            None => TableError::Truncated {
                needed: (off.saturating_add(MODEL_RECORD_HEADER) + super::TRAILER_LEN) as u32,
                len: self.bytes.len() as u32,
            },
        }
    }
}

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

fn validate_model(m: &ModelView<'_>, index: u16) -> Result<(), TableError> {
    let (n, d) = (m.n_states, m.dim);
    let arrays = [
        m.log_init,
        m.log_trans,
        m.trans,
        m.means,
        m.chol,
        m.log_norm,
    ];
    if arrays.iter().flat_map(|a| a.iter()).any(|v| !v.is_finite()) {
        return Err(TableError::BadNumber { index });
    }
    if m.log_init
        .iter()
        .chain(m.log_trans.iter())
        .any(|v| v > 1e-4)
        || m.trans.iter().any(|v| !(0.0..=1.0).contains(&v))
    {
        return Err(TableError::BadNumber { index });
    }
    let init_sum: f32 = m.log_init.iter().map(libm::expf).sum();
    if !close(init_sum, 1.0, 1e-3) {
        return Err(TableError::BadProbabilities { index });
    }
    for i in 0..n {
        let row = m.trans.slice(i * n, n);
        let log_row = m.log_trans.slice(i * n, n);
        if !close(row.iter().sum(), 1.0, 1e-3) {
            return Err(TableError::BadProbabilities { index });
        }
        if row
            .iter()
            .zip(log_row.iter())
            .any(|(a, la)| (libm::expf(la) - a).abs() > 1e-6 + 1e-4 * a)
        {
            return Err(TableError::BadProbabilities { index });
        }
    }
    let expected = transition_band(n, m.trans.iter());
    if m.band != expected {
        return Err(TableError::BadBand {
            index,
            band: m.band,
            expected,
        });
    }
    for j in 0..n {
        let u = m.chol.slice(j * packed(d), packed(d));
        let mut sum_ln_diag = 0.0;
        for r in 0..d {
            let diag = u.get(packed(r) + r);
            if diag <= 0.0 {
                return Err(TableError::BadFactor { index });
            }
            sum_ln_diag += libm::logf(diag);
        }
        let expected = -(d as f32) * HALF_LN_2PI + sum_ln_diag;
        if !close(m.log_norm.get(j), expected, 1e-4) {
            return Err(TableError::BadFactor { index });
        }
    }
    Ok(())
}
