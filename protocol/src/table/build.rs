//! Writing tables (host side, and tests on both sides).

use super::model::{packed, record_len, transition_band, FLAG_REJECT};
use super::motor::MAX_SEGMENT_MS;
use super::{TableError, MAX_KEYFRAMES, MAX_MODELS, MAX_PROGRAMS, MAX_STATES};
use super::{MODEL_MAGIC, MODEL_TABLE_VERSION, MOTOR_MAGIC, MOTOR_TABLE_VERSION};
use super::{TABLE_HEADER, TRAILER_LEN, TRAILER_MAGIC};
use crate::auth::{Authenticator, TABLE_TAG_LEN};
use crate::message::ModelKind;
use crate::recall::{Calibration, RecallConfig};
use crate::{CHANNELS, MAX_DIM, MAX_NAME};

/// What a table holds for the log of a zero probability: finite, so that the device's log-domain steps
/// stay finite, and far enough down that `expf` of it is exactly 0. The writers put it for `-inf`.
pub const LOG_ZERO: f32 = -1.0e4;

fn log_prob(l: f32) -> f32 {
    if l == f32::NEG_INFINITY {
        LOG_ZERO
    } else {
        l
    }
}

/// The header fields a writer puts in a table, and the key of its tag.
#[derive(Debug, Clone, Copy, Default)]
pub struct TableOptions<'k> {
    /// The table's sequence number (at least 1): the host gives the device's active sequence + 1
    /// (`TableStatus`); a device refuses a lower one than its active table's unless told it is a rollback.
    /// 0 is written as 1.
    pub sequence: u32,
    /// Model table only (a motor table writes zeros): the recall rule and whether rejection applies.
    pub recall: RecallConfig,
    /// The device's key: the trailer's tag is HMAC-SHA256 of the table with it; `None` writes a zero tag,
    /// which only a device without a key takes.
    pub key: Option<&'k Authenticator>,
}

/// When each keyframe of a program is reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Timing<'a> {
    /// Every keyframe `ms` after the previous one (1..=60000); the last pose is not held.
    Uniform {
        /// Milliseconds between keyframes.
        ms: u16,
    },
    /// Per keyframe the milliseconds to the next one (1..=60000; the last: how long its pose is held, may
    /// be 0), as many as keyframes.
    PerKeyframe(&'a [u16]),
}

impl Timing<'_> {
    /// Uniform timing at `rate_hz` keyframes a second (the v1 tables' frame rate): `1000 / rate_hz` ms.
    pub fn from_rate_hz(rate_hz: u16) -> Self {
        Timing::Uniform {
            ms: (1000 / rate_hz.max(1)).max(1),
        }
    }

    fn duration(&self, k: usize, keyframes: usize) -> Option<u16> {
        match *self {
            Timing::Uniform { ms } => Some(if k + 1 == keyframes { 0 } else { ms }),
            Timing::PerKeyframe(d) => d.get(k).copied(),
        }
    }
}

/// One model to write, in f32 as the device will read it.
#[derive(Debug, Clone, Copy)]
pub struct ModelSpec<'a> {
    /// Model id, unique in the table.
    pub id: u16,
    /// Prototype or exemplar.
    pub kind: ModelKind,
    /// Concept id.
    pub concept_id: u16,
    /// Concept name, at most 16 bytes of UTF-8.
    pub name: &'a str,
    /// `ln pi`, `n` values (`-inf` is written as [`LOG_ZERO`]).
    pub log_init: &'a [f32],
    /// `ln a`, row-major `n × n` (`-inf` is written as [`LOG_ZERO`]).
    pub log_trans: &'a [f32],
    /// Means, row-major `n × d`.
    pub means: &'a [f32],
    /// Per state the packed lower-triangular `U` with `Sigma^-1 = U^T U`, `n × d(d+1)/2`.
    pub chol: &'a [f32],
    /// Per state `-0.5 d ln(2 pi) + sum ln U_ii`.
    pub log_norm: &'a [f32],
    /// How its log-likelihood is calibrated, and its rejection threshold ([`Calibration::DEFAULT`]: per
    /// frame, offset 0, scale 1, never rejects). The band is computed from the transitions.
    pub calibration: Calibration,
}

/// One motor program to write.
#[derive(Debug, Clone, Copy)]
pub struct ProgramSpec<'a> {
    /// Concept id, unique in the table.
    pub concept_id: u16,
    /// When each keyframe is reached.
    pub timing: Timing<'a>,
    /// Keyframes of pulse widths in µs.
    pub keyframes: &'a [[u16; CHANNELS]],
}

impl ModelSpec<'_> {
    fn shape(&self, index: u16) -> Result<(usize, usize), TableError> {
        let n = self.log_init.len();
        let d = self.means.len().checked_div(n).unwrap_or(0);
        let ok = (1..=MAX_STATES).contains(&n)
            && (1..=MAX_DIM).contains(&d)
            && self.name.len() <= MAX_NAME
            && self.log_trans.len() == n * n
            && self.means.len() == n * d
            && self.chol.len() == n * packed(d)
            && self.log_norm.len() == n
            && self.calibration.is_valid();
        if ok {
            Ok((n, d))
        } else {
            Err(TableError::BadField { index })
        }
    }
}

/// Bytes of the record of a model with `n` states in `d` dimensions.
pub const fn model_record_len(n: usize, d: usize) -> usize {
    record_len(n, d)
}

/// Bytes of the record of a motor program with `keyframes` keyframes.
pub const fn motor_record_len(keyframes: usize) -> usize {
    super::motor::record_len(keyframes)
}

struct Writer<'o> {
    out: &'o mut [u8],
    at: usize,
}

impl Writer<'_> {
    fn put(&mut self, bytes: &[u8]) -> Result<(), TableError> {
        let end = self.at + bytes.len();
        let dst = self
            .out
            .get_mut(self.at..end)
            .ok_or(TableError::Truncated {
                needed: end as u32,
                len: 0,
            })?;
        dst.copy_from_slice(bytes);
        self.at = end;
        Ok(())
    }

    fn f32s(&mut self, values: impl Iterator<Item = f32>) -> Result<(), TableError> {
        values
            .into_iter()
            .try_for_each(|v| self.put(&v.to_le_bytes()))
    }

    #[allow(clippy::too_many_arguments)]
    fn header(
        &mut self,
        magic: &[u8; 4],
        version: u16,
        count: usize,
        sequence: u32,
        rule: u8,
        flags: u8,
    ) -> Result<(), TableError> {
        self.put(magic)?;
        self.put(&version.to_le_bytes())?;
        self.put(&(count as u16).to_le_bytes())?;
        self.put(&sequence.max(1).to_le_bytes())?;
        self.put(&[rule, flags])?;
        self.put(&[0; TABLE_HEADER - 14])?;
        (0..count).try_for_each(|_| self.put(&[0; 4]))
    }

    fn set_offset(&mut self, i: usize) {
        let at = (self.at as u32).to_le_bytes();
        self.out[TABLE_HEADER + 4 * i..TABLE_HEADER + 4 + 4 * i].copy_from_slice(&at);
    }

    /// Appends the trailer and seals the table; returns its length.
    fn finish(mut self, key: Option<&Authenticator>) -> Result<usize, TableError> {
        self.put(&TRAILER_MAGIC)?;
        self.put(&[0; TABLE_TAG_LEN])?;
        let n = self.at;
        let sequence = super::sequence_of(self.out).unwrap_or(1);
        seal(&mut self.out[..n], sequence, key)?;
        Ok(n)
    }
}

/// Sets the sequence number of a written table (bytes 8..12) and writes its trailer's tag again: with
/// `key`, HMAC-SHA256 over the table domain and every byte before the tag; without, zeros. The link client
/// calls it to give a table the device's active sequence + 1 just before the upload.
pub fn seal(
    table: &mut [u8],
    sequence: u32,
    key: Option<&Authenticator>,
) -> Result<(), TableError> {
    let n = table.len();
    if n < TABLE_HEADER + TRAILER_LEN {
        return Err(TableError::Truncated {
            needed: (TABLE_HEADER + TRAILER_LEN) as u32,
            len: n as u32,
        });
    }
    if table[n - TRAILER_LEN..n - TABLE_TAG_LEN] != TRAILER_MAGIC {
        return Err(TableError::NoTrailer);
    }
    table[8..12].copy_from_slice(&sequence.max(1).to_le_bytes());
    let tag = match key {
        Some(auth) => auth.table_tag(&table[..n - TABLE_TAG_LEN]),
        None => [0; TABLE_TAG_LEN],
    };
    table[n - TABLE_TAG_LEN..].copy_from_slice(&tag);
    Ok(())
}

/// Writes a model table into `out`; returns its length. The linear transitions are `libm::expf` of the log
/// ones, the same function the validator checks them with; each record's band is computed from them.
pub fn write_model_table(
    options: &TableOptions<'_>,
    models: &[ModelSpec<'_>],
    out: &mut [u8],
) -> Result<usize, TableError> {
    if models.len() > MAX_MODELS {
        return Err(TableError::TooMany {
            count: models.len() as u16,
            max: MAX_MODELS as u16,
        });
    }
    let mut w = Writer { out, at: 0 };
    let flags = if options.recall.reject {
        FLAG_REJECT
    } else {
        0
    };
    w.header(
        &MODEL_MAGIC,
        MODEL_TABLE_VERSION,
        models.len(),
        options.sequence,
        options.recall.rule.byte(),
        flags,
    )?;
    for (i, m) in models.iter().enumerate() {
        let (n, d) = m.shape(i as u16)?;
        w.set_offset(i);
        let mut name = [0u8; MAX_NAME];
        name[..m.name.len()].copy_from_slice(m.name.as_bytes());
        w.put(&m.id.to_le_bytes())?;
        w.put(&[m.kind as u8, n as u8])?;
        w.put(&m.concept_id.to_le_bytes())?;
        w.put(&[d as u8, m.name.len() as u8])?;
        w.put(&name)?;
        let linear = || m.log_trans.iter().map(|&l| libm::expf(log_prob(l)));
        let c = &m.calibration;
        w.put(&[transition_band(n, linear()), c.norm.byte(), 0, 0])?;
        w.f32s([c.offset, c.scale, c.reject_below].into_iter())?;
        w.put(&[0; 8])?;
        w.f32s(m.log_init.iter().map(|&l| log_prob(l)))?;
        w.f32s(m.log_trans.iter().map(|&l| log_prob(l)))?;
        w.f32s(linear())?;
        w.f32s(m.means.iter().copied())?;
        w.f32s(m.chol.iter().copied())?;
        w.f32s(m.log_norm.iter().copied())?;
    }
    w.finish(options.key)
}

/// Writes a motor table into `out`; returns its length.
pub fn write_motor_table(
    options: &TableOptions<'_>,
    programs: &[ProgramSpec<'_>],
    out: &mut [u8],
) -> Result<usize, TableError> {
    if programs.len() > MAX_PROGRAMS {
        return Err(TableError::TooMany {
            count: programs.len() as u16,
            max: MAX_PROGRAMS as u16,
        });
    }
    let mut w = Writer { out, at: 0 };
    w.header(
        &MOTOR_MAGIC,
        MOTOR_TABLE_VERSION,
        programs.len(),
        options.sequence,
        0,
        0,
    )?;
    for (i, p) in programs.iter().enumerate() {
        let n = p.keyframes.len();
        let bad = TableError::BadField { index: i as u16 };
        if n == 0 || n > MAX_KEYFRAMES {
            return Err(bad);
        }
        if let Timing::PerKeyframe(d) = p.timing {
            if d.len() != n {
                return Err(bad);
            }
        }
        let durations = (0..n).map(|k| p.timing.duration(k, n).unwrap_or(0));
        if durations
            .clone()
            .enumerate()
            .any(|(k, d)| d > MAX_SEGMENT_MS || (d == 0 && k + 1 != n))
        {
            return Err(bad);
        }
        w.set_offset(i);
        w.put(&p.concept_id.to_le_bytes())?;
        w.put(&(n as u16).to_le_bytes())?;
        w.put(&[0; 4])?;
        durations
            .into_iter()
            .try_for_each(|d| w.put(&d.to_le_bytes()))?;
        if n % 2 == 1 {
            w.put(&[0, 0])?;
        }
        for k in p.keyframes {
            k.iter().try_for_each(|us| w.put(&us.to_le_bytes()))?;
        }
    }
    w.finish(options.key)
}

#[cfg(feature = "std")]
mod host {
    use super::*;
    use crate::message::{Request, TableBegin, TableChunk, TableKind};

    /// A model table as a `Vec`, with the default options: sequence 1, the paper's rule, no rejection,
    /// a zero tag.
    pub fn model_table(models: &[ModelSpec<'_>]) -> Result<Vec<u8>, TableError> {
        model_table_with(&TableOptions::default(), models)
    }

    /// A model table as a `Vec`.
    pub fn model_table_with(
        options: &TableOptions<'_>,
        models: &[ModelSpec<'_>],
    ) -> Result<Vec<u8>, TableError> {
        let len = TABLE_HEADER
            + TRAILER_LEN
            + models
                .iter()
                .map(|m| 4 + record_len(m.log_init.len(), MAX_DIM))
                .sum::<usize>();
        let mut out = vec![0; len];
        let n = write_model_table(options, models, &mut out)?;
        out.truncate(n);
        Ok(out)
    }

    /// A motor table as a `Vec`, with the default options: sequence 1, a zero tag.
    pub fn motor_table(programs: &[ProgramSpec<'_>]) -> Result<Vec<u8>, TableError> {
        motor_table_with(&TableOptions::default(), programs)
    }

    /// A motor table as a `Vec`.
    pub fn motor_table_with(
        options: &TableOptions<'_>,
        programs: &[ProgramSpec<'_>],
    ) -> Result<Vec<u8>, TableError> {
        let len = TABLE_HEADER
            + TRAILER_LEN
            + programs
                .iter()
                .map(|p| 4 + super::motor_record_len(p.keyframes.len()))
                .sum::<usize>();
        let mut out = vec![0; len];
        let n = write_motor_table(options, programs, &mut out)?;
        out.truncate(n);
        Ok(out)
    }

    /// The requests that upload `table`: a begin, chunks of at most `MAX_CHUNK` bytes, then an activate.
    pub fn table_chunks(kind: TableKind, table: &[u8]) -> Vec<Request> {
        let mut out = vec![Request::TableBegin(TableBegin {
            kind,
            len: table.len() as u32,
            crc: crate::crc32(table),
        })];
        for (i, chunk) in table.chunks(crate::MAX_CHUNK).enumerate() {
            let data = heapless::Vec::from_slice(chunk).expect("chunks are at most MAX_CHUNK");
            out.push(Request::TableChunk(TableChunk {
                kind,
                offset: (i * crate::MAX_CHUNK) as u32,
                data,
            }));
        }
        out.push(Request::TableActivate(kind));
        out
    }

    /// From a covariance (row-major `d × d`, f64), the packed lower-triangular `U = L^-1` (`Sigma = L L^T`,
    /// so `Sigma^-1 = U^T U`) and the log normaliser `-0.5 d ln(2 pi) + sum ln U_ii`.
    /// `None` when the matrix is not symmetric positive-definite.
    pub fn precision_factor(cov: &[f64], d: usize) -> Option<(Vec<f64>, f64)> {
        if d == 0 || cov.len() != d * d {
            return None;
        }
        let mut l = vec![0.0; d * d];
        for i in 0..d {
            for j in 0..=i {
                let s: f64 =
                    cov[i * d + j] - (0..j).map(|k| l[i * d + k] * l[j * d + k]).sum::<f64>();
                if i == j {
                    if s <= 0.0 || !s.is_finite() {
                        return None;
                    }
                    l[i * d + i] = s.sqrt();
                } else {
                    l[i * d + j] = s / l[j * d + j];
                }
            }
        }
        // U = L^-1 by forward substitution, column by column.
        let mut u = vec![0.0; d * d];
        for c in 0..d {
            for r in c..d {
                let rhs = if r == c { 1.0 } else { 0.0 };
                let s: f64 = rhs - (c..r).map(|k| l[r * d + k] * u[k * d + c]).sum::<f64>();
                u[r * d + c] = s / l[r * d + r];
            }
        }
        let packed_u: Vec<f64> = (0..d)
            .flat_map(|r| (0..=r).map(move |c| (r, c)))
            .map(|(r, c)| u[r * d + c])
            .collect();
        let log_norm = -0.5 * d as f64 * (2.0 * std::f64::consts::PI).ln()
            + (0..d).map(|i| u[i * d + i].ln()).sum::<f64>();
        Some((packed_u, log_norm))
    }
}

#[cfg(feature = "std")]
pub use host::{
    model_table, model_table_with, motor_table, motor_table_with, precision_factor, table_chunks,
};
