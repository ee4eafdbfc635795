//! The protocol over a serial port: each packet as `COBS(packet) ++ 0x00`.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::time::{Duration, Instant};

use marionette_protocol::frame::FrameDecoder;

use super::{LinkError, Transport};

/// A serial port (or pseudo-terminal) carrying COBS frames.
pub struct SerialTransport {
    port: Box<dyn serialport::SerialPort>,
    path: String,
    decoder: Box<FrameDecoder>,
    /// Packets already decoded from bytes read together with an earlier one.
    pending: VecDeque<Vec<u8>>,
}

impl SerialTransport {
    /// Opens `path` (raw, 115200 baud; a pseudo-terminal ignores the rate), without taking an exclusive
    /// lock so that a test harness can watch the same pty.
    pub fn open(path: &str) -> Result<Self, LinkError> {
        let io = |e: &dyn std::fmt::Display| LinkError::Io {
            link: format!("serial {path}"),
            why: e.to_string(),
        };
        let mut port = serialport::new(path, 115_200)
            .timeout(Duration::from_millis(20))
            .open_native()
            .map_err(|e| io(&e))?;
        port.set_exclusive(false).map_err(|e| io(&e))?;
        let mut t = SerialTransport {
            port: Box::new(port),
            path: path.to_string(),
            decoder: Box::default(),
            pending: VecDeque::new(),
        };
        // A zero first flushes whatever noise the device's receiver holds (empty frames are ignored).
        t.port.write_all(&[0]).map_err(|e| io(&e))?;
        Ok(t)
    }

    fn io(&self, e: impl std::fmt::Display) -> LinkError {
        LinkError::Io {
            link: self.describe(),
            why: e.to_string(),
        }
    }
}

impl Transport for SerialTransport {
    fn send(&mut self, packet: &[u8]) -> Result<(), LinkError> {
        let mut frame = vec![0; marionette_protocol::MAX_FRAME];
        let n =
            marionette_protocol::frame::frame_packet(packet, &mut frame).map_err(|e| self.io(e))?;
        self.port.write_all(&frame[..n]).map_err(|e| self.io(e))?;
        self.port.flush().map_err(|e| self.io(e))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, LinkError> {
        let deadline = Instant::now() + timeout;
        let mut buf = [0u8; 256];
        loop {
            if let Some(p) = self.pending.pop_front() {
                return Ok(Some(p));
            }
            match self.port.read(&mut buf) {
                Ok(n) => {
                    for &b in &buf[..n] {
                        // Damaged frames are dropped here; the client's retry covers them.
                        if let Some(Ok(packet)) = self.decoder.push(b) {
                            self.pending.push_back(packet.to_vec());
                        }
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) => return Err(self.io(e)),
            }
            if self.pending.is_empty() && Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    fn describe(&self) -> String {
        format!("serial {}", self.path)
    }
}
