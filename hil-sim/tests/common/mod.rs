//! Shared by the hil-sim tests: the protocol's golden vectors, read from `protocol/tests/golden.rs` so
//! that there is one copy of them, and a host-side SLCAN + ISO-TP exchange.
#![allow(dead_code)]

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use marionette_protocol::can::CanIds;
use marionette_protocol::isotp::{IsoTpConfig, IsoTpReceiver, IsoTpSender, RxEvent};
use marionette_protocol::slcan::{self, LineReader};

/// The bytes of golden vector `name` (`HELLO_FRAME`, `REPLY_PACKET`, ...).
pub fn golden(name: &str) -> Vec<u8> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../protocol/tests/golden.rs");
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {path}: {e}"));
    let start = text
        .find(&format!("const {name}: &str ="))
        .unwrap_or_else(|| panic!("no golden vector {name} in {path}"));
    let rest = &text[start..];
    let open = rest.find('"').unwrap() + 1;
    let close = open + rest[open..].find('"').unwrap();
    rest[open..close]
        .split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).unwrap())
        .collect()
}

/// A host on an SLCAN port: opens the channel, sends one packet as ISO-TP, returns the reply packet.
pub struct SlcanHost<P: Read + Write> {
    pub port: P,
    pub ids: CanIds,
    lines: LineReader<64>,
    /// Every line the adapter sent, for assertions.
    pub seen: Vec<Vec<u8>>,
}

impl<P: Read + Write> SlcanHost<P> {
    pub fn new(port: P, ids: CanIds) -> Self {
        Self {
            port,
            ids,
            lines: LineReader::new(),
            seen: Vec::new(),
        }
    }

    pub fn send_line(&mut self, line: &[u8]) {
        self.port.write_all(line).unwrap();
        self.port.write_all(b"\r").unwrap();
    }

    /// The next line from the adapter (an empty one is an OK, `\x07` an error), or `None` on timeout.
    pub fn next_line(&mut self, timeout: Duration) -> Option<Vec<u8>> {
        let deadline = Instant::now() + timeout;
        let mut b = [0u8; 1];
        while Instant::now() < deadline {
            match self.port.read(&mut b) {
                Ok(1) if b[0] == 0x07 => return Some(vec![0x07]),
                Ok(1) => {
                    if let Some(Ok(line)) = self.lines.push(b[0]) {
                        let line = line.to_vec();
                        self.seen.push(line.clone());
                        return Some(line);
                    }
                }
                _ => {}
            }
        }
        None
    }

    fn send_frame(&mut self, frame: &marionette_protocol::can::CanFrame) {
        let mut line = [0u8; 32];
        let n = slcan::encode_frame(frame, &mut line).unwrap();
        self.port.write_all(&line[..n]).unwrap();
    }

    /// The next frame from the controller, skipping acks and OKs.
    fn next_frame(&mut self, deadline: Instant) -> Option<marionette_protocol::can::CanFrame> {
        while let Some(line) = self.next_line(deadline.saturating_duration_since(Instant::now())) {
            if let Ok(f) = slcan::parse_frame(&line) {
                if f.id == self.ids.device_to_host {
                    return Some(f);
                }
            }
        }
        None
    }

    /// Sends `packet` as one ISO-TP message and returns the reply message, if one comes in `timeout`.
    pub fn exchange(&mut self, packet: &[u8], timeout: Duration) -> Option<Vec<u8>> {
        let deadline = Instant::now() + timeout;
        let cfg = IsoTpConfig::new(self.ids.host_to_device, self.ids.extended);
        let mut tx = IsoTpSender::new(cfg, packet).unwrap();
        while !tx.is_done() {
            match tx.next_frame() {
                Some(f) => self.send_frame(&f),
                None => {
                    let fc = self.next_frame(deadline)?;
                    tx.on_flow_control(fc.payload()).unwrap();
                }
            }
        }
        let mut rx = IsoTpReceiver::<4095>::new(cfg);
        loop {
            let f = self.next_frame(deadline)?;
            match rx.on_frame(f.payload()) {
                RxEvent::Complete(p) => return Some(p.to_vec()),
                RxEvent::FlowControl(fc) => self.send_frame(&fc),
                RxEvent::Pending => {}
                RxEvent::Failed(e, _) => panic!("ISO-TP reply failed: {e}"),
            }
        }
    }
}
