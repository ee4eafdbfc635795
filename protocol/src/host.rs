//! Host-side conveniences (feature `std`): framing to and from `Vec`s.

use crate::frame::{self, Direction, FrameDecoder, FrameError, Header};
use crate::message::{Request, Response};
use crate::MAX_FRAME;

/// The frame (COBS, with its 0x00) carrying `request` with `tag`.
pub fn encode_request(tag: u8, request: &Request) -> Result<Vec<u8>, FrameError> {
    let mut out = vec![0; MAX_FRAME];
    let n = frame::encode_frame(Header::request(tag), request, &mut out)?;
    out.truncate(n);
    Ok(out)
}

/// The frame carrying `response` with `tag` (what a device, or an emulator, sends).
pub fn encode_response(tag: u8, response: &Response) -> Result<Vec<u8>, FrameError> {
    let mut out = vec![0; MAX_FRAME];
    let n = frame::encode_frame(Header::response(tag), response, &mut out)?;
    out.truncate(n);
    Ok(out)
}

/// The bare packet (for ISO-TP) carrying `request`.
pub fn request_packet(tag: u8, request: &Request) -> Result<Vec<u8>, FrameError> {
    let mut out = vec![0; crate::MAX_PACKET];
    let n = frame::encode_packet(Header::request(tag), request, &mut out)?;
    out.truncate(n);
    Ok(out)
}

/// Decodes a bare packet carrying a response.
pub fn decode_response(packet: &[u8]) -> Result<(Header, Response), FrameError> {
    frame::decode_packet(packet, Direction::Response)
}

/// Decodes a bare packet carrying a request.
pub fn decode_request(packet: &[u8]) -> Result<(Header, Request), FrameError> {
    frame::decode_packet(packet, Direction::Request)
}

/// Collects responses from a byte stream.
#[derive(Default)]
pub struct ResponseReader {
    decoder: Box<FrameDecoder>,
}

impl ResponseReader {
    /// An empty reader.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds bytes; returns every frame they complete, decoded or with the reason it was dropped.
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<Result<(Header, Response), FrameError>> {
        let mut out = Vec::new();
        for &b in bytes {
            if let Some(r) = self.decoder.push(b) {
                out.push(r.and_then(decode_response));
            }
        }
        out
    }
}
