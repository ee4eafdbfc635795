//! Why talking to the device failed. Every message names the link (`serial /dev/pts/3`, `SLCAN /tmp/can`);
//! a failure with a cause (the OS's, the framing's) carries it as its `source`, not in its own text, so
//! that `{:#}` (anyhow) prints each once.

use std::io;
use std::time::Duration;

use marionette_protocol::frame::FrameError;
use marionette_protocol::isotp::IsoTpError;
use marionette_protocol::message::{TableKind, WireError};
use marionette_protocol::slcan::SlcanError;

/// Why talking to the device failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LinkError {
    /// The port could not be opened or set up.
    #[error("{link}: cannot open the port")]
    Open {
        /// The link.
        link: String,
        /// What the OS said.
        #[source]
        source: io::Error,
    },
    /// Reading or writing the open port failed.
    #[error("{link}: {op} failed")]
    Io {
        /// The link.
        link: String,
        /// What was being done: `reading`, `writing`, `setting the read timeout`.
        op: &'static str,
        /// What the OS said.
        #[source]
        source: io::Error,
    },
    /// A packet could not be put in a frame (it exceeds the protocol's limits).
    #[error("{link}: {what} cannot be framed")]
    Frame {
        /// The link.
        link: String,
        /// The command, or `a packet of N bytes`.
        what: String,
        /// Why.
        #[source]
        source: FrameError,
    },
    /// An ISO-TP transfer failed: the packet is too long, or the device's flow control refused it.
    #[error("{link}: ISO-TP transfer of a {len}-byte packet failed")]
    IsoTp {
        /// The link.
        link: String,
        /// The packet's length.
        len: usize,
        /// Why.
        #[source]
        source: IsoTpError,
    },
    /// A CAN frame could not be written as an SLCAN line.
    #[error("{link}: cannot write a CAN frame as an SLCAN line")]
    Slcan {
        /// The link.
        link: String,
        /// Why.
        #[source]
        source: SlcanError,
    },
    /// No reply came back: from a silent device (`heard` 0), or one whose replies were lost on the way.
    #[error("{link}: no reply to {what} after {tries} tries of {timeout:?} ({})", silent_hint(*heard))]
    Silent {
        /// The link.
        link: String,
        /// The command.
        what: String,
        /// Attempts made.
        tries: u32,
        /// Per attempt.
        timeout: Duration,
        /// Damaged frames and replies to other requests that did arrive meanwhile.
        heard: u64,
    },
    /// The device speaks another protocol version.
    #[error("{link}: the device speaks protocol version {device}, this host speaks {host}; update the older side")]
    Version {
        /// The link.
        link: String,
        /// Device's version.
        device: u16,
        /// Ours.
        host: u16,
    },
    /// The device refused a command.
    #[error("{link}: the device refused {what}: {error}")]
    Refused {
        /// The link.
        link: String,
        /// The command.
        what: String,
        /// Its reason, as the device sent it.
        error: WireError,
    },
    /// A reply that makes no sense for the command.
    #[error("{link}: unexpected reply to {what}: {reply}")]
    Unexpected {
        /// The link.
        link: String,
        /// The command.
        what: String,
        /// What came.
        reply: String,
    },
    /// A table larger than the device's slot for it.
    #[error("{link}: a {kind:?} table of {len} bytes does not fit the device's {max}")]
    TableTooLarge {
        /// The link.
        link: String,
        /// Which table.
        kind: TableKind,
        /// Its length.
        len: usize,
        /// The device's capacity for it.
        max: usize,
    },
    /// A table that cannot be sealed (too short, or without its trailer): not a table the writers made.
    #[error("{link}: the {kind:?} table cannot be sealed")]
    BadTable {
        /// The link.
        link: String,
        /// Which table.
        kind: TableKind,
        /// What is wrong with it.
        #[source]
        source: marionette_protocol::table::TableError,
    },
    /// A program to play once that the device would refuse (checked before anything is sent).
    #[error("{link}: the program to play once is malformed")]
    BadProgram {
        /// The link.
        link: String,
        /// What is wrong with it.
        #[source]
        source: marionette_protocol::once::ProgramError,
    },
    /// The counter file could not give a counter for a signed request.
    #[error("{link}: cannot sign the request")]
    Counter {
        /// The link.
        link: String,
        /// What went wrong with the counter file.
        #[source]
        source: crate::signer::KeyFileError,
    },
    /// Feature frames the device cannot score.
    #[error("{link}: frames of dimension {dim} (the device takes 1..={max}, all alike)")]
    FrameShape {
        /// The link.
        link: String,
        /// The first frame's dimension (0 when there are none).
        dim: usize,
        /// The device's largest dimension.
        max: u8,
    },
}

/// What a [`LinkError::Silent`] suggests: nothing arrived at all, or the device is there but its replies
/// are lost.
fn silent_hint(heard: u64) -> String {
    if heard == 0 {
        "nothing came back: is the device connected and powered?".into()
    } else {
        format!(
            "{heard} damaged or unrelated packets came back meanwhile: the device is there but its replies \
             are lost (noise on the line, a wrong baud rate, or another program on the port?)"
        )
    }
}
