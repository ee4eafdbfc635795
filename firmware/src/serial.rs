//! The serial side of a device: COBS frames in and out over a [`Link`], beside [`crate::can`]'s ISO-TP side.
//!
//! The board hands it what its UART received ([`SerialPort::feed`]) or lets it read the link
//! ([`SerialPort::poll`], which also runs the player); every whole frame goes to
//! [`Device::handle_packet`] and its reply goes back framed.

use marionette_protocol::frame::{encode_packet, frame_packet, FrameDecoder, FrameError};
use marionette_protocol::{Header, Response, WireError, MAX_FRAME, MAX_PACKET};

use crate::device::Device;
use crate::hal::{Clock, Flash, Link, Pwm};
use crate::scratch::ScratchSpace;

/// The serial side of a device: COBS frames in and out over a [`Link`].
pub struct SerialPort {
    decoder: FrameDecoder,
    packet: [u8; MAX_PACKET],
    frame: [u8; MAX_FRAME],
}

impl Default for SerialPort {
    fn default() -> Self {
        Self::new()
    }
}

impl SerialPort {
    /// A port with an empty decoder.
    pub const fn new() -> Self {
        Self {
            decoder: FrameDecoder::new(),
            packet: [0; MAX_PACKET],
            frame: [0; MAX_FRAME],
        }
    }

    /// Feeds received bytes to the device and writes its replies to `link`.
    pub fn feed<F: Flash, P: Pwm, C: Clock, S: ScratchSpace>(
        &mut self,
        device: &mut Device<F, P, C, S>,
        bytes: &[u8],
        link: &mut impl Link,
    ) {
        for &b in bytes {
            let reply = match self.decoder.push(b) {
                None => continue,
                Some(Ok(packet)) => device.handle_packet(packet, &mut self.packet),
                Some(Err(FrameError::TooShort { .. } | FrameError::Cobs)) => None,
                Some(Err(_)) => encode_packet(
                    Header::response(0),
                    &Response::Error(WireError::BadFrame),
                    &mut self.packet,
                )
                .ok(),
            };
            if let Some(n) = reply {
                if let Ok(m) = frame_packet(&self.packet[..n], &mut self.frame) {
                    link.write(&self.frame[..m]);
                }
            }
        }
    }

    /// Reads what the link has (up to 4 KiB), handles it, and runs the player.
    pub fn poll<F: Flash, P: Pwm, C: Clock, S: ScratchSpace>(
        &mut self,
        device: &mut Device<F, P, C, S>,
        link: &mut impl Link,
    ) {
        let mut buf = [0u8; 64];
        // At most 4 KiB per call, so that a flooding link cannot starve the servo frames and the watchdog.
        for _ in 0..64 {
            let n = link.read(&mut buf).min(buf.len());
            if n == 0 {
                break;
            }
            self.feed(device, &buf[..n], link);
        }
        device.tick();
    }
}
