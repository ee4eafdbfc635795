//! What can go wrong building or training an HMM, with the sizes that did not fit.

/// What can go wrong building or training an HMM.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum HmmError {
    /// Shapes that do not fit together (dimensions, state counts, lengths).
    #[error("shape mismatch: {0}")]
    Shape(ShapeMismatch),
    /// A NaN or infinity where a finite number is needed.
    #[error("non-finite values in {0}")]
    NotFinite(&'static str),
    /// A covariance that cannot be factored (its symmetric part, row-major, as it was tried).
    #[error("covariance is not positive definite: {}", rows(.dim, .covariance))]
    NotPositiveDefinite {
        /// Rows and columns.
        dim: usize,
        /// The entries, row-major.
        covariance: Vec<f64>,
    },
    /// Training was given nothing to learn from.
    #[error("no training frames (every sequence is empty or has zero weight)")]
    NoData,
    /// A parameter outside its range.
    #[error("invalid parameter {name} = {value}: {why}")]
    BadParam {
        /// The parameter's name.
        name: &'static str,
        /// Its value, printed.
        value: String,
        /// What it must be.
        why: &'static str,
    },
}

/// Which shapes do not fit together, and their sizes.
#[derive(Clone, Copy, Debug, thiserror::Error, PartialEq, Eq)]
pub enum ShapeMismatch {
    /// A model without states.
    #[error("an HMM needs at least one state")]
    NoStates,
    /// Start, transition or occupancy entries that do not fit the number of states.
    #[error("{states} states need {states} start, {} transition and {states} occupancy entries, got {start}, {trans} and {occupancy}", states * states)]
    Parameters {
        /// States.
        states: usize,
        /// Start entries given.
        start: usize,
        /// Transition entries given.
        trans: usize,
        /// Occupancy entries given.
        occupancy: usize,
    },
    /// A state whose dimension differs from state 0's.
    #[error("state {state} has dimension {dim} but state 0 has {first}")]
    StateDim {
        /// The state.
        state: usize,
        /// Its dimension.
        dim: usize,
        /// State 0's.
        first: usize,
    },
    /// A covariance given as a flat list of the wrong length.
    #[error("a Gaussian of dimension {dim} needs {} covariance entries, got {got}", dim * dim)]
    CovarianceEntries {
        /// The mean's dimension.
        dim: usize,
        /// Entries given.
        got: usize,
    },
    /// A covariance matrix that does not fit its mean.
    #[error("covariance is {rows}x{cols} for a mean of dimension {dim}")]
    Covariance {
        /// Rows.
        rows: usize,
        /// Columns.
        cols: usize,
        /// The mean's dimension.
        dim: usize,
    },
    /// Values that are not a whole number of frames.
    #[error("{values} values are not a whole number of frames of dimension {dim}")]
    Frames {
        /// Values given.
        values: usize,
        /// The frames' dimension.
        dim: usize,
    },
    /// A frame whose length differs from frame 0's.
    #[error("frame {frame} has {len} values, frame 0 has {first}")]
    FrameLength {
        /// The frame.
        frame: usize,
        /// Its length.
        len: usize,
        /// Frame 0's.
        first: usize,
    },
    /// Training sequences and weights that do not pair up.
    #[error("{sequences} sequences but {weights} weights")]
    Weights {
        /// Sequences given.
        sequences: usize,
        /// Weights given.
        weights: usize,
    },
    /// A training sequence whose dimension differs from sequence 0's.
    #[error("sequence {sequence} has dimension {dim}, sequence 0 has {first}")]
    SequenceDim {
        /// The sequence.
        sequence: usize,
        /// Its dimension.
        dim: usize,
        /// Sequence 0's.
        first: usize,
    },
    /// A model refined on data of another dimension.
    #[error("model has dimension {model}, data {data}")]
    ModelDim {
        /// The model's dimension.
        model: usize,
        /// The data's.
        data: usize,
    },
}

/// `[[a, b], [c, d]]` with three significant digits.
fn rows(dim: &usize, v: &[f64]) -> String {
    let rows: Vec<String> = v
        .chunks((*dim).max(1))
        .map(|r| {
            let r: Vec<String> = r.iter().map(|x| format!("{x:.3e}")).collect();
            format!("[{}]", r.join(", "))
        })
        .collect();
    format!("[{}]", rows.join(", "))
}
