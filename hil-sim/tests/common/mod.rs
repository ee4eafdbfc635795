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
    /// The controller sent frames before the host's flow control, in the last reply.
    pub ran_ahead: bool,
}

impl<P: Read + Write> SlcanHost<P> {
    pub fn new(port: P, ids: CanIds) -> Self {
        Self {
            port,
            ids,
            lines: LineReader::new(),
            seen: Vec::new(),
            ran_ahead: false,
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
        self.exchange_in_blocks(packet, 0, timeout)
    }

    /// Sends `packet` as one ISO-TP message; `None` when the controller's flow control does not come.
    pub fn send_message(&mut self, packet: &[u8], deadline: Instant) -> Option<()> {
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
        Some(())
    }

    /// [`SlcanHost::exchange`], asking the controller for flow control every `block_size` frames.
    pub fn exchange_in_blocks(
        &mut self,
        packet: &[u8],
        block_size: u8,
        timeout: Duration,
    ) -> Option<Vec<u8>> {
        let deadline = Instant::now() + timeout;
        self.send_message(packet, deadline)?;
        let cfg = IsoTpConfig {
            block_size,
            ..IsoTpConfig::new(self.ids.host_to_device, self.ids.extended)
        };
        let mut rx = IsoTpReceiver::<4095>::new(cfg);
        let mut ahead = std::collections::VecDeque::new();
        self.ran_ahead = false;
        loop {
            let f = match ahead.pop_front() {
                Some(f) => f,
                None => self.next_frame(deadline)?,
            };
            match rx.on_frame(f.payload()) {
                RxEvent::Complete(p) => return Some(p.to_vec()),
                RxEvent::FlowControl(fc) => {
                    // A sender that ignores flow control would have sent more frames by now.
                    std::thread::sleep(Duration::from_millis(5));
                    while let Some(line) = self.next_line(Duration::from_millis(1)) {
                        if let Ok(f) = slcan::parse_frame(&line) {
                            if f.id == self.ids.device_to_host {
                                self.ran_ahead = true;
                                ahead.push_back(f);
                            }
                        }
                    }
                    self.send_frame(&fc)
                }
                RxEvent::Pending => {}
                RxEvent::Failed(e, _) => panic!("ISO-TP reply failed: {e}"),
            }
        }
    }
}
