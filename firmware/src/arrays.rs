//! A model's arrays as plain f32 slices (the table read in place), what every forward step reads, and the
//! per-frame scratch the steps share.

use marionette_protocol::table::{ModelView, MAX_STATES};
use marionette_protocol::MAX_DIM;

/// A model's arrays as plain f32 slices.
#[derive(Clone, Copy)]
pub(crate) struct Arrays<'a> {
    pub(crate) n: usize,
    pub(crate) d: usize,
    pub(crate) log_init: &'a [f32],
    pub(crate) log_trans: &'a [f32],
    pub(crate) trans: &'a [f32],
    pub(crate) means: &'a [f32],
    pub(crate) chol: &'a [f32],
    pub(crate) log_norm: &'a [f32],
}

impl<'a> Arrays<'a> {
    /// `None` when the table bytes are not 4-byte aligned (or the record is short).
    #[inline(always)]
    pub(crate) fn of(m: &ModelView<'a>) -> Option<Self> {
        let (n, d) = (m.n_states.min(MAX_STATES), m.dim.min(MAX_DIM));
        let p = d * (d + 1) / 2;
        Some(Self {
            n,
            d,
            log_init: m.log_init.as_slice()?.get(..n)?,
            log_trans: m.log_trans.as_slice()?.get(..n * n)?,
            trans: m.trans.as_slice()?.get(..n * n)?,
            means: m.means.as_slice()?.get(..n * d)?,
            chol: m.chol.as_slice()?.get(..n * p)?,
            log_norm: m.log_norm.as_slice()?.get(..n)?,
        })
    }

    /// The arrays of a model of `n` states in `d` dimensions starting at word `at` of an aligned table
    /// (`None` for `n` 0, a place with no model).
    #[inline(always)]
    pub(crate) fn at(words: &'a [f32], at: usize, n: usize, d: usize) -> Option<Self> {
        if n == 0 {
            return None;
        }
        let p = d * (d + 1) / 2;
        let w = words.get(at..)?;
        let (log_init, w) = w.split_at_checked(n)?;
        let (log_trans, w) = w.split_at_checked(n * n)?;
        let (trans, w) = w.split_at_checked(n * n)?;
        let (means, w) = w.split_at_checked(n * d)?;
        let (chol, w) = w.split_at_checked(n * p)?;
        let log_norm = w.get(..n)?;
        Some(Self {
            n,
            d,
            log_init,
            log_trans,
            trans,
            means,
            chol,
            log_norm,
        })
    }

    /// True when every array has the length `n` and `d` call for.
    pub(crate) fn complete(&self) -> bool {
        let (n, d) = (self.n, self.d);
        self.log_init.len() == n
            && self.log_trans.len() == n * n
            && self.trans.len() == n * n
            && self.means.len() == n * d
            && self.chol.len() == n * d * (d + 1) / 2
            && self.log_norm.len() == n
    }
}

/// Per-frame scratch, so that the steps do not clear arrays per model.
pub(crate) struct Scratch {
    pub(crate) dens: [f32; MAX_STATES],
    pub(crate) next: [f32; MAX_STATES],
}

impl Scratch {
    pub(crate) const fn new() -> Self {
        Self {
            dens: [0.0; MAX_STATES],
            next: [0.0; MAX_STATES],
        }
    }
}

/// Room for the arrays of the largest model, for tables that are not aligned.
pub(crate) const SCRATCH: usize =
    MAX_STATES * (2 + 2 * MAX_STATES + MAX_DIM + MAX_DIM * (MAX_DIM + 1) / 2);
