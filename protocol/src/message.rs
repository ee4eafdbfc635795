//! Every message between host and device, as serde types encoded with postcard.
//!
//! The host sends a [`Request`], the device answers with a [`Response`]. Each request gets exactly one
//! reply except [`Request::Frame`], which is answered only when a best-guess report is due or the frame is
//! refused (feature frames stream at the camera's rate; an ack per frame would double the traffic).
//!
//! Variant order is part of the wire format (postcard encodes the variant index): append, never reorder.

use heapless::{String, Vec};
use serde::{Deserialize, Serialize};

use crate::table::TableError;
use crate::{MAX_BOARD_NAME, MAX_CHUNK, MAX_DIM, MAX_NAME, MAX_RANKING};

/// A message from the host to the device.
// Variants stay inline: the device has no allocator to box the large ones.
#[allow(clippy::large_enum_variant)]
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub enum Request {
    /// Opens a session; answered by [`Response::Hello`] or a [`WireError::VersionMismatch`].
    Hello(Hello),
    /// Asks which table of this kind is active; answered by [`Response::TableStatus`].
    TableStatus(TableKind),
    /// Starts an upload into the inactive slot (erases it); answered by [`Response::Received`].
    TableBegin(TableBegin),
    /// Appends bytes to the upload, in order; answered by [`Response::Received`].
    TableChunk(TableChunk),
    /// Checks the uploaded bytes (length, CRC, structure) without activating them.
    TableVerify(TableKind),
    /// Verifies and then activates the upload; the previous table stays active on any error.
    TableActivate(TableKind),
    /// Starts scoring a demonstration against every loaded model; answered by [`Response::Ok`].
    DemoBegin(DemoBegin),
    /// One feature frame of the demonstration; answered only by a due [`Response::Guess`] or an error.
    Frame(FeatureFrame),
    /// Ends the demonstration; answered by [`Response::Ranking`].
    DemoEnd,
    /// Plays the motor program of a concept; answered by [`Response::Ok`].
    Play(Play),
    /// Stops motion at once (the strings hold where they are); answered by [`Response::Ok`]. Always
    /// carried out, signed or not, even when its signature is wrong or replayed.
    Stop,
    /// Asks what the firmware runs on; answered by [`Response::DeviceInfo`].
    DeviceInfo,
    /// Stores the device's key; taken only in the provisioning state (a person held the board's
    /// provisioning input at boot), which it ends. Answered by [`Response::Ok`].
    SetKey(SetKey),
    /// As [`Request::TableActivate`], and takes a table whose sequence is lower than the active one's
    /// (an explicit rollback; signed like every change).
    TableActivateRollback(TableKind),
    /// A piece of a program to play once from RAM, never written to flash ([`crate::once`]); answered by
    /// [`Response::Received`] (`next_offset`: keyframes received) until the piece that completes the
    /// program, which starts it and is answered by [`Response::Ok`]. Signed like [`Request::Play`].
    PlayOnce(crate::once::PlayOnce),
}

/// The key a device is provisioned with.
#[derive(Serialize, Deserialize, Clone, PartialEq, Eq)]
pub struct SetKey {
    /// The key's bytes: 32 bytes on the wire, no length prefix.
    pub key: [u8; crate::auth::KEY_LEN],
}

impl core::fmt::Debug for SetKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("SetKey { key: .. }")
    }
}

/// A message from the device to the host.
#[allow(clippy::large_enum_variant)]
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub enum Response {
    /// The device's identity and capacities. Deterministic: the same device always sends the same bytes.
    Hello(HelloReply),
    /// The request was carried out.
    Ok,
    /// The state of a table kind's slots.
    TableStatus(TableStatus),
    /// The upload holds this many bytes; the next chunk must start at `next_offset`.
    Received {
        /// Bytes received so far, which is the offset the next chunk must have.
        next_offset: u32,
    },
    /// Early report while a demonstration is still coming in.
    Guess(BestGuess),
    /// Final result of a demonstration: every loaded model, best first.
    Ranking(Ranking),
    /// The request was refused; nothing stored was changed.
    Error(WireError),
    /// What the firmware runs on.
    DeviceInfo(DeviceInfo),
}

/// What the firmware runs on: the board, its clock and its storage, as the board found them at boot.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq, Eq)]
pub struct DeviceInfo {
    /// The board, e.g. `pyboard v1.1 (STM32F405RG)`, or `hil-sim`.
    pub board: String<MAX_BOARD_NAME>,
    /// Core clock in Hz as the board set it up (0 when the host's clock stands in).
    pub core_hz: u32,
    /// Where the core clock comes from.
    pub clock: ClockSource,
    /// What holds the table slots.
    pub storage: StorageKind,
    /// The CAN controller answered at boot (the device serves CAN as well as serial).
    pub can: bool,
    /// The board's provisioning input was asserted at boot (always false on a board without one).
    pub provisioning: bool,
}

/// Where a device's core clock comes from.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockSource {
    /// The host's clock (an emulator such as `hil-sim`).
    Host,
    /// The board's crystal through the PLL: the normal case.
    CrystalPll,
    /// The crystal did not start within its bound: the internal oscillator through the PLL.
    InternalPll,
    /// Neither the crystal nor the PLL came up: the internal oscillator alone.
    Internal,
}

/// What holds a device's table slots.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum StorageKind {
    /// The chip's own flash: tables survive a reset.
    Flash,
    /// RAM, because the flash controller did not answer at boot: tables are lost at reset.
    Volatile,
    /// A file on the host (an emulator's flash image).
    File,
}

/// The host's opening message.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hello {
    /// The protocol version the host speaks ([`crate::PROTOCOL_VERSION`]).
    pub protocol_version: u16,
}

/// The device's answer to [`Hello`].
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq, Eq)]
pub struct HelloReply {
    /// The protocol version the device speaks.
    pub protocol_version: u16,
    /// Firmware version as (major, minor, patch).
    pub firmware_version: (u8, u8, u8),
    /// What the device can hold.
    pub capacities: Capacities,
}

/// What a device can hold; a host must not send more.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub struct Capacities {
    /// Models (LTM prototypes plus WM exemplars) in one model table.
    pub max_models: u16,
    /// States per model.
    pub max_states: u8,
    /// Feature dimension.
    pub max_dim: u8,
    /// Servo channels.
    pub channels: u8,
    /// Motor programs (concepts) in one motor table.
    pub max_programs: u16,
    /// Bytes of the largest model table a slot can take.
    pub max_model_table: u32,
    /// Bytes of the largest motor table a slot can take.
    pub max_motor_table: u32,
    /// Largest packet (header + body + CRC) the device accepts.
    pub max_packet: u16,
}

impl Capacities {
    /// What the firmware reports with its default storage layout (`StorageLayout::DEFAULT`, as hil-sim
    /// runs it; the golden hello reply): 64 models of up to 16 states in 4 dimensions, 8 servo channels,
    /// 64 motor programs, model tables up to 262,112 bytes, motor tables up to 65,504, packets up to 1024.
    pub const DEFAULT_DEVICE: Capacities = Capacities {
        max_models: 64,
        max_states: 16,
        max_dim: 4,
        channels: 8,
        max_programs: 64,
        max_model_table: 262_112,
        max_motor_table: 65_504,
        max_packet: 1024,
    };
}

/// Which table a request is about.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TableKind {
    /// HMMs for the scorer.
    Models,
    /// Servo keyframes for the player.
    Motor,
}

/// Starts an upload.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub struct TableBegin {
    /// Which table.
    pub kind: TableKind,
    /// Total length of the table in bytes.
    pub len: u32,
    /// CRC-32 (ISO-HDLC, as zlib's `crc32`) of the whole table.
    pub crc: u32,
}

/// A piece of a table upload.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq, Eq)]
pub struct TableChunk {
    /// Which table.
    pub kind: TableKind,
    /// Offset of `data` in the table; must equal the bytes received so far.
    pub offset: u32,
    /// The bytes, at most [`MAX_CHUNK`].
    pub data: Vec<u8, MAX_CHUNK>,
}

/// The state of a table kind.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub struct TableStatus {
    /// Which table.
    pub kind: TableKind,
    /// The active table, if any.
    pub active: Option<ActiveTable>,
}

/// Identity of an active table.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActiveTable {
    /// The table's own sequence number (bytes 8..12 of the table, chosen by the host).
    pub sequence: u32,
    /// Length in bytes.
    pub len: u32,
    /// CRC-32 of its bytes.
    pub crc: u32,
    /// Models or programs it holds.
    pub count: u16,
}

/// Starts a demonstration.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub struct DemoBegin {
    /// Feature dimension of the frames to come; must match the models.
    pub dim: u8,
    /// Send a [`BestGuess`] every this many frames; 0 for none.
    pub report_every: u16,
}

/// One feature vector.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct FeatureFrame {
    /// The features, as many as [`DemoBegin::dim`].
    pub values: Vec<f32, MAX_DIM>,
}

/// Kind of a model, as the learner keeps them.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ModelKind {
    /// A prototype in long-term memory.
    Prototype,
    /// An exemplar in working memory.
    Exemplar,
}

/// What the device recognises so far, by the table's recall rule ([`crate::recall::decide`]).
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct BestGuess {
    /// Frames scored so far.
    pub frames: u32,
    /// The model the rule picks.
    pub score: Score,
    /// The concept recognised's name; empty when rejected.
    pub name: String<MAX_NAME>,
    /// The concept recognised; `None` when the model's threshold rejects the demonstration.
    pub recognized: Option<u16>,
    /// Its calibrated score minus the best of another concept (`+inf` when no other concept competes).
    pub margin: f32,
}

/// The log-likelihood of one model.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct Score {
    /// Model id.
    pub model_id: u16,
    /// Model kind.
    pub kind: ModelKind,
    /// Concept the model belongs to.
    pub concept_id: u16,
    /// log P(frames | model), natural log.
    pub log_likelihood: f32,
}

/// Every loaded model, best log-likelihood first (ties: lower model id first), and what the device
/// recognises by the table's recall rule ([`crate::recall::decide`]).
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Ranking {
    /// Frames scored.
    pub frames: u32,
    /// The recognised concept's name (empty when rejected or no model is loaded).
    pub best_name: String<MAX_NAME>,
    /// The scores.
    pub scores: Vec<Score, MAX_RANKING>,
    /// The concept recognised; `None` when rejected or no model is loaded.
    pub recognized: Option<u16>,
    /// The recognised (or rejected) concept's calibrated score minus the best of another concept (`+inf`
    /// when no other concept competes, 0 when no model is loaded).
    pub margin: f32,
}

/// Plays a concept.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub struct Play {
    /// The concept whose motor program to play.
    pub concept_id: u16,
}

/// Why a request was refused. Carries the values involved so the message can say what was wrong.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub enum WireError {
    /// The peers speak different protocol versions; this variant's encoding never changes.
    VersionMismatch {
        /// Version of the device.
        device: u16,
        /// Version the host sent.
        host: u16,
    },
    /// A frame arrived damaged (bad COBS, CRC or body) and was dropped.
    BadFrame,
    /// The request makes no sense now (a frame outside a demonstration, a chunk without a begin).
    Unexpected,
    /// The table is larger than a slot.
    TableTooLarge {
        /// Announced length.
        len: u32,
        /// Slot capacity.
        max: u32,
    },
    /// A chunk's offset is not the bytes received so far.
    ChunkOffset {
        /// Expected offset.
        expected: u32,
        /// Offset of the chunk.
        got: u32,
    },
    /// A chunk would go past the announced length.
    ChunkOverrun {
        /// Announced length.
        len: u32,
        /// Where the chunk would end.
        end: u32,
    },
    /// The upload is not complete.
    Incomplete {
        /// Bytes received.
        received: u32,
        /// Announced length.
        len: u32,
    },
    /// The uploaded bytes do not have the announced CRC.
    TableCrc {
        /// Announced CRC.
        expected: u32,
        /// CRC of the bytes in flash.
        actual: u32,
    },
    /// The table is malformed.
    Table(TableError),
    /// No table of this kind is active.
    NoTable(TableKind),
    /// A frame or demo has the wrong dimension.
    DimMismatch {
        /// Dimension of the models or of the demo.
        expected: u8,
        /// Dimension received.
        got: u8,
    },
    /// A feature value is NaN or infinite.
    NonFinite,
    /// No motor program for this concept.
    UnknownConcept(u16),
    /// The flash refused an operation.
    Flash,
    /// Nothing was done: the device is about to erase a flash sector, during which it cannot answer. Send
    /// the request again (with a new tag) after `retry_ms`.
    Busy {
        /// How long the device will be busy, in milliseconds (the sector erase's worst case).
        retry_ms: u16,
    },
    /// The request needs a valid signature and has none that holds; nothing was done.
    Unauthenticated(AuthError),
    /// The signed request's counter is not above the largest the device accepted (`mark`): a recorded
    /// request played again, or a host whose counter fell behind (it continues above `mark`).
    Replayed {
        /// The largest counter the device accepted, or the end of its counter lease after a reboot.
        mark: u64,
    },
    /// The device has a key and the uploaded table's tag is not its tag of the table: a table made for
    /// another device, or altered. The active table stays.
    TableTag(TableKind),
    /// The uploaded table's sequence is lower than the active one's: refused unless the host asks for a
    /// rollback ([`Request::TableActivateRollback`]). The active table stays.
    RolledBack {
        /// Sequence of the active table.
        active: u32,
        /// Sequence of the uploaded one.
        offered: u32,
    },
    /// A program to play once ([`Request::PlayOnce`]) or one of its pieces is malformed; nothing plays.
    Program(crate::once::ProgramError),
}

/// Why a request was [`WireError::Unauthenticated`]. Never says anything about the key.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum AuthError {
    /// A request that changes the device (or touches the signed host's running demonstration) came
    /// unsigned, and the device has a key.
    Missing,
    /// The signature does not verify: forged, altered, or made with another key.
    BadTag,
    /// The device has no key yet: hold its provisioning input at boot and provision it.
    NoKey,
    /// A key is only taken in the provisioning state.
    NotProvisioning,
}

impl core::fmt::Display for AuthError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Missing => write!(f, "the request is not signed and the device has a key"),
            Self::BadTag => write!(
                f,
                "the signature does not verify (forged, altered, or another key)"
            ),
            Self::NoKey => write!(
                f,
                "the device has no key: hold its provisioning input at boot and provision it"
            ),
            Self::NotProvisioning => write!(
                f,
                "a key is only taken in the provisioning state (provisioning input held at boot)"
            ),
        }
    }
}

impl core::fmt::Display for WireError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::VersionMismatch { device, host } => write!(
                f,
                "protocol version mismatch: device speaks {device}, host sent {host}; update the older side"
            ),
            Self::BadFrame => write!(f, "a damaged frame was dropped"),
            Self::Unexpected => write!(f, "request not valid in the device's current state"),
            Self::TableTooLarge { len, max } => write!(f, "table of {len} bytes exceeds the slot's {max} bytes"),
            Self::ChunkOffset { expected, got } => write!(f, "chunk at offset {got}, expected {expected}"),
            Self::ChunkOverrun { len, end } => write!(f, "chunk ends at {end}, past the table's {len} bytes"),
            Self::Incomplete { received, len } => write!(f, "upload incomplete: {received} of {len} bytes"),
            Self::TableCrc { expected, actual } => {
                write!(f, "table CRC is {actual:#010x}, announced {expected:#010x}")
            }
            Self::Table(e) => write!(f, "malformed table: {e}"),
            Self::NoTable(kind) => write!(f, "no active {kind:?} table"),
            Self::DimMismatch { expected, got } => write!(f, "dimension {got}, expected {expected}"),
            Self::NonFinite => write!(f, "a feature value is NaN or infinite"),
            Self::UnknownConcept(c) => write!(f, "no motor program for concept {c}"),
            Self::Flash => write!(f, "flash operation failed"),
            Self::Busy { retry_ms } => write!(f, "busy erasing flash; ask again in {retry_ms} ms"),
            Self::Unauthenticated(why) => write!(f, "unauthenticated: {why}"),
            Self::Replayed { mark } => write!(
                f,
                "replayed: the counter is not above the {mark} the device accepted last"
            ),
            Self::TableTag(kind) => write!(
                f,
                "the {kind:?} table's tag is not this device's (made for another device, or altered)"
            ),
            Self::RolledBack { active, offered } => write!(
                f,
                "rolled back: the table's sequence {offered} is below the active table's {active} \
                 (activate it as an explicit rollback to take it)"
            ),
            Self::Program(e) => write!(f, "program to play once: {e}"),
        }
    }
}
