//! The robot's eyes (paper section 5.1): video input, a saliency-based hand detector (Itti, Koch and
//! Niebur 1998), a Kalman tracker, and a renderer of test videos with known ground truth.
//!
//! `frame` is one decoded frame and the trait of video sources; `video` reads and writes YUV4MPEG2 (`png_folder`: folders of PNG frames); `pyramid` builds Gaussian pyramids; `saliency` is the
//! attention model; `kalman` the constant-velocity filter; `track` turns detections into trajectories
//! (and splits them at rests); `render` draws cluttered test videos of real trajectories.

// Index loops read like the image operations they implement (rows, columns, pyramid levels).
#![allow(clippy::needless_range_loop)]

pub mod check;
pub mod frame;
pub mod kalman;
pub mod png_folder;
pub mod pyramid;
pub mod render;
pub mod saliency;
pub mod track;
pub mod video;

use std::path::{Path, PathBuf};

/// A problem with a video, naming the file and, when it has one, the frame (0-based).
#[derive(Debug, thiserror::Error)]
#[error("{}{}: {what}", path.display(), frame.map(|f| format!(": frame {f}")).unwrap_or_default())]
pub struct VideoError {
    /// The file or folder.
    pub path: PathBuf,
    /// The frame, when the problem has one.
    pub frame: Option<usize>,
    /// What is wrong.
    pub what: String,
    /// The error underneath, when another layer found it (the OS, the PNG codec).
    #[source]
    pub source: Option<Box<VideoCause>>,
}

/// The error underneath a [`VideoError`].
#[derive(Debug, thiserror::Error)]
pub enum VideoCause {
    /// The OS could not read or write.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// The PNG decoder refused the frame.
    #[error(transparent)]
    PngDecoding(#[from] png::DecodingError),
    /// The PNG encoder failed.
    #[error(transparent)]
    PngEncoding(#[from] png::EncodingError),
}

impl VideoError {
    pub(crate) fn new(path: &Path, frame: Option<usize>, what: impl Into<String>) -> Self {
        VideoError {
            path: path.to_path_buf(),
            frame,
            what: what.into(),
            source: None,
        }
    }

    /// What is wrong, and the error underneath that says why.
    pub(crate) fn caused(
        path: &Path,
        frame: Option<usize>,
        what: &str,
        cause: impl Into<VideoCause>,
    ) -> Self {
        VideoError {
            source: Some(Box::new(cause.into())),
            ..Self::new(path, frame, what)
        }
    }
}
