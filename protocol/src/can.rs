//! Classic CAN frames and the identifiers the protocol uses.

/// A classic CAN frame (at most 8 data bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    /// Identifier: 11 bits, or 29 bits when `extended`.
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// Remote transmission request (no data).
    pub rtr: bool,
    /// Data length, 0..=8.
    pub len: u8,
    /// Data; bytes past `len` are zero.
    pub data: [u8; 8],
}

impl CanFrame {
    /// A data frame; `None` when `data` is longer than 8 bytes or `id` does not fit.
    pub fn new(id: u32, extended: bool, data: &[u8]) -> Option<Self> {
        let max_id = if extended { 0x1FFF_FFFF } else { 0x7FF };
        if data.len() > 8 || id > max_id {
            return None;
        }
        let mut d = [0; 8];
        d[..data.len()].copy_from_slice(data);
        Some(Self {
            id,
            extended,
            rtr: false,
            len: data.len() as u8,
            data: d,
        })
    }

    /// The data bytes.
    pub fn payload(&self) -> &[u8] {
        &self.data[..(self.len as usize).min(8)]
    }
}

/// Default identifier of frames from the host to the device (11-bit).
pub const DEFAULT_HOST_TO_DEVICE_ID: u32 = 0x6A0;
/// Default identifier of frames from the device to the host (11-bit).
pub const DEFAULT_DEVICE_TO_HOST_ID: u32 = 0x6A8;

/// The pair of identifiers one ISO-TP link uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanIds {
    /// Frames host → device (requests, and the host's flow control).
    pub host_to_device: u32,
    /// Frames device → host (responses, and the device's flow control).
    pub device_to_host: u32,
    /// Both identifiers are 29-bit.
    pub extended: bool,
}

impl Default for CanIds {
    /// `0x6A0` host → device and `0x6A8` device → host, 11-bit.
    fn default() -> Self {
        Self {
            host_to_device: DEFAULT_HOST_TO_DEVICE_ID,
            device_to_host: DEFAULT_DEVICE_TO_HOST_ID,
            extended: false,
        }
    }
}
