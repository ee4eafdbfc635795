//! The protocol over CAN through an SLCAN (Lawicel) USB adapter: each packet is one ISO-TP message on
//! classic frames, the adapter speaks ASCII lines over a serial port.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::time::{Duration, Instant};

use marionette_protocol::can::{CanFrame, CanIds};
use marionette_protocol::isotp::{IsoTpConfig, IsoTpReceiver, IsoTpSender, RxEvent, MAX_MESSAGE};
use marionette_protocol::slcan::{self, LineReader};

use super::{LinkError, Transport};

/// A CAN link through an SLCAN adapter on a serial port.
pub struct SlcanTransport {
    port: Box<dyn serialport::SerialPort>,
    path: String,
    ids: CanIds,
    lines: Box<LineReader<64>>,
    rx: Box<IsoTpReceiver<MAX_MESSAGE>>,
    /// Frames from the device read while waiting for something else.
    frames: VecDeque<CanFrame>,
    /// How long to wait for the device's flow control.
    timeout: Duration,
}

impl SlcanTransport {
    /// Opens the adapter at `path` and its CAN channel at 500 kbit/s (`C`, `S6`, `O`). Replies and acks are
    /// not relied on: some adapters send none.
    pub fn open(path: &str, ids: CanIds) -> Result<Self, LinkError> {
        let io = |e: &dyn std::fmt::Display| LinkError::Io {
            link: format!("SLCAN {path}"),
            why: e.to_string(),
        };
        let mut port = serialport::new(path, 115_200)
            .timeout(Duration::from_millis(20))
            .open_native()
            .map_err(|e| io(&e))?;
        port.set_exclusive(false).map_err(|e| io(&e))?;
        let host = IsoTpConfig::new(ids.host_to_device, ids.extended);
        let mut t = SlcanTransport {
            port: Box::new(port),
            path: path.to_string(),
            ids,
            lines: Box::default(),
            rx: Box::new(IsoTpReceiver::new(host)),
            frames: VecDeque::new(),
            timeout: Duration::from_millis(1000),
        };
        t.port.write_all(b"C\rS6\rO\r").map_err(|e| io(&e))?;
        Ok(t)
    }

    fn io(&self, e: impl std::fmt::Display) -> LinkError {
        LinkError::Io {
            link: self.describe(),
            why: e.to_string(),
        }
    }

    fn write_frame(&mut self, f: &CanFrame) -> Result<(), LinkError> {
        let mut line = [0u8; 32];
        let n = slcan::encode_frame(f, &mut line).map_err(|e| self.io(e))?;
        self.port.write_all(&line[..n]).map_err(|e| self.io(e))
    }

    /// Reads adapter lines until a frame from the device arrives or `deadline` passes.
    fn next_frame(&mut self, deadline: Instant) -> Result<Option<CanFrame>, LinkError> {
        let mut buf = [0u8; 128];
        loop {
            if let Some(f) = self.frames.pop_front() {
                return Ok(Some(f));
            }
            match self.port.read(&mut buf) {
                Ok(n) => {
                    for &b in &buf[..n] {
                        if let Some(Ok(line)) = self.lines.push(b) {
                            // OKs, BELs and `z`/`Z` acks are not frames; frames on other ids are others'.
                            if let Ok(f) = slcan::parse_frame(line) {
                                if f.id == self.ids.device_to_host
                                    && f.extended == self.ids.extended
                                    && !f.rtr
                                {
                                    self.frames.push_back(f);
                                }
                            }
                        }
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) => return Err(self.io(e)),
            }
            if self.frames.is_empty() && Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }
}

impl Transport for SlcanTransport {
    fn send(&mut self, packet: &[u8]) -> Result<(), LinkError> {
        let cfg = IsoTpConfig::new(self.ids.host_to_device, self.ids.extended);
        let mut tx = IsoTpSender::new(cfg, packet).map_err(|e| self.io(e))?;
        while !tx.is_done() {
            if let Some(f) = tx.next_frame() {
                self.write_frame(&f)?;
                let st = tx.st_min_us();
                if st > 0 {
                    std::thread::sleep(Duration::from_micros(st as u64));
                }
                continue;
            }
            // Waiting for the device's flow control; other frames meanwhile are kept for `recv`.
            let deadline = Instant::now() + self.timeout;
            loop {
                let Some(f) = self.next_frame(deadline)? else {
                    // The message is lost: the client hears no reply and sends it again under the same tag
                    // (the device drops the half message when the new first frame comes).
                    return Ok(());
                };
                if f.payload().first().is_some_and(|b| b >> 4 == 3) {
                    tx.on_flow_control(f.payload()).map_err(|e| self.io(e))?;
                    break;
                }
                self.frames.push_back(f);
                if self.frames.len() > 1024 {
                    self.frames.pop_front();
                }
            }
        }
        self.port.flush().map_err(|e| self.io(e))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, LinkError> {
        let deadline = Instant::now() + timeout;
        loop {
            let Some(f) = self.next_frame(deadline)? else {
                return Ok(None);
            };
            let fc = match self.rx.on_frame(f.payload()) {
                RxEvent::Complete(bytes) => return Ok(Some(bytes.to_vec())),
                RxEvent::FlowControl(fc) => Some(fc),
                RxEvent::Failed(_, fc) => fc,
                RxEvent::Pending => None,
            };
            if let Some(fc) = fc {
                self.write_frame(&fc)?;
            }
        }
    }

    fn describe(&self) -> String {
        format!("SLCAN {}", self.path)
    }
}
