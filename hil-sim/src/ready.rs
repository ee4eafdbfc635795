//! The `ready` block `hil-sim` prints on stdout once it serves both ports:
//!
//! ```text
//! ready
//! serial /path/the/serial/port
//! can /path/the/slcan/port
//! flash /path/the/flash/file
//! ```
//!
//! One line `ready`, then exactly these three lines in this order, each `NAME PATH` (the path is the rest
//! of the line after the first space). Later lines on stdout are events: `power-cut` when the emulated
//! flash cut power.

use std::io::{self, BufRead, Write};
use std::path::PathBuf;

/// Line printed when the emulated flash cut power.
pub const POWER_CUT: &str = "power-cut";

/// Where a running emulator can be reached.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoints {
    /// The serial port (COBS frames): the symbolic link if one was asked for, else `/dev/pts/N`.
    pub serial: PathBuf,
    /// The SLCAN adapter's port.
    pub can: PathBuf,
    /// The flash file.
    pub flash: PathBuf,
}

/// What is wrong with a `ready` block.
#[derive(Debug, thiserror::Error)]
pub enum ReadyError {
    /// Reading failed.
    #[error("reading the ready block: {0}")]
    Io(#[from] io::Error),
    /// The output ended before the block was complete (the emulator exited?).
    #[error("output ended before the ready block was complete (saw {0:?})")]
    Ended(Vec<String>),
    /// A line is not what the format says.
    #[error("line {line:?} of the ready block: expected `{expected} PATH`")]
    Line {
        /// The line.
        line: String,
        /// The endpoint expected there.
        expected: &'static str,
    },
}

impl Endpoints {
    /// Writes the block and flushes.
    pub fn write_ready(&self, out: &mut impl Write) -> io::Result<()> {
        writeln!(out, "ready")?;
        writeln!(out, "serial {}", self.serial.display())?;
        writeln!(out, "can {}", self.can.display())?;
        writeln!(out, "flash {}", self.flash.display())?;
        out.flush()
    }

    /// Reads lines up to and including the block; lines before `ready` are skipped.
    pub fn read_ready(
        mut lines: impl Iterator<Item = io::Result<String>>,
    ) -> Result<Self, ReadyError> {
        let mut seen = Vec::new();
        let mut next = |seen: &mut Vec<String>| -> Result<String, ReadyError> {
            let line = lines
                .next()
                .ok_or_else(|| ReadyError::Ended(seen.clone()))??;
            seen.push(line.clone());
            Ok(line)
        };
        while next(&mut seen)?.trim_end() != "ready" {}
        let mut field = |name: &'static str| -> Result<PathBuf, ReadyError> {
            let line = next(&mut seen)?;
            match line.trim_end().split_once(' ') {
                Some((key, path)) if key == name && !path.is_empty() => Ok(PathBuf::from(path)),
                _ => Err(ReadyError::Line {
                    line,
                    expected: name,
                }),
            }
        };
        Ok(Self {
            serial: field("serial")?,
            can: field("can")?,
            flash: field("flash")?,
        })
    }

    /// [`Endpoints::read_ready`] over a reader.
    pub fn read_ready_from(reader: impl BufRead) -> Result<Self, ReadyError> {
        Self::read_ready(reader.lines())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn endpoints() -> Endpoints {
        Endpoints {
            serial: "/tmp/a b/serial".into(),
            can: "/dev/pts/7".into(),
            flash: "/tmp/flash.bin".into(),
        }
    }

    #[test]
    fn the_block_round_trips_even_with_spaces_in_paths() {
        let mut out = Vec::new();
        endpoints().write_ready(&mut out).unwrap();
        let text = String::from_utf8(out.clone()).unwrap();
        assert_eq!(
            text,
            "ready\nserial /tmp/a b/serial\ncan /dev/pts/7\nflash /tmp/flash.bin\n"
        );
        assert_eq!(Endpoints::read_ready_from(&out[..]).unwrap(), endpoints());
    }

    #[test]
    fn a_cut_or_garbled_block_is_refused_with_the_line() {
        let cut = Endpoints::read_ready_from(&b"noise\nready\nserial /x\n"[..]);
        assert!(
            matches!(cut, Err(ReadyError::Ended(ref seen)) if seen.len() == 3),
            "{cut:?}"
        );
        let wrong = Endpoints::read_ready_from(&b"ready\ncan /x\n"[..]);
        match wrong {
            Err(ReadyError::Line { line, expected }) => {
                assert_eq!((line.as_str(), expected), ("can /x", "serial"))
            }
            other => panic!("{other:?}"),
        }
    }
}
