//! An emulated SLCAN (Lawicel) USB-CAN adapter with the controller on its bus: SLCAN lines in, CAN frames
//! carried as ISO-TP, one protocol packet per ISO-TP message.
//!
//! The adapter answers commands as python-can expects: `\r` for OK, BEL for an error, `z\r`/`Z\r` for a
//! frame it put on the bus; frames from the controller come out as `tIIILDD..\r` lines while the channel
//! is open. The controller answers on `ids.device_to_host`, listening on `ids.host_to_device`.

use std::collections::VecDeque;
use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use marionette_protocol::can::{CanFrame, CanIds};
use marionette_protocol::isotp::{IsoTpConfig, IsoTpReceiver, IsoTpSender, RxEvent};
use marionette_protocol::slcan::{self, Command, LineReader};
use marionette_protocol::MAX_PACKET;

use crate::device::{lock, SharedDevice};
use crate::port::BytePort;
use crate::serial::TICK;

/// How long the controller waits for the host's flow control (ISO 15765-2's N_Bs).
pub const FLOW_CONTROL_TIMEOUT: Duration = Duration::from_secs(1);

/// The adapter and the controller's CAN interface.
pub struct SlcanAdapter {
    ids: CanIds,
    open: bool,
    lines: LineReader<64>,
    pending: VecDeque<Vec<u8>>,
    rx: Box<IsoTpReceiver<MAX_PACKET>>,
}

impl SlcanAdapter {
    /// An adapter, closed, whose controller uses `ids`.
    pub fn new(ids: CanIds) -> Self {
        Self {
            ids,
            open: false,
            lines: LineReader::new(),
            pending: VecDeque::new(),
            rx: Box::new(IsoTpReceiver::new(Self::tx_config(ids))),
        }
    }

    fn tx_config(ids: CanIds) -> IsoTpConfig {
        IsoTpConfig::new(ids.device_to_host, ids.extended)
    }

    /// Runs until `stop` is set or the port fails.
    pub fn serve(
        &mut self,
        device: &SharedDevice,
        io: &mut impl BytePort,
        stop: &AtomicBool,
    ) -> io::Result<()> {
        while !stop.load(Ordering::SeqCst) {
            let heard = self.read_lines(io, TICK)?;
            while let Some(line) = self.pending.pop_front() {
                self.handle_line(&line, device, io)?;
            }
            let mut dev = lock(device);
            if heard {
                dev.heard_host();
            }
            if !dev.power().is_cut() {
                dev.firmware_mut().tick();
            }
        }
        Ok(())
    }

    /// Reads what the host sent; true when it sent anything.
    fn read_lines(&mut self, io: &mut impl BytePort, timeout: Duration) -> io::Result<bool> {
        let mut buf = [0u8; 1024];
        let n = io.read_timeout(&mut buf, timeout)?;
        for &b in &buf[..n] {
            match self.lines.push(b) {
                Some(Ok(line)) => self.pending.push_back(line.to_vec()),
                // An overlong line is answered with an error, like any malformed one.
                Some(Err(_)) => self.pending.push_back(b"?".to_vec()),
                None => {}
            }
        }
        Ok(n > 0)
    }

    fn handle_line(
        &mut self,
        line: &[u8],
        device: &SharedDevice,
        io: &mut impl BytePort,
    ) -> io::Result<()> {
        let reply: &[u8] = match slcan::parse(line) {
            Ok(Command::Empty | Command::Bitrate(_) | Command::BitTiming(..)) => slcan::OK,
            Ok(Command::Timestamps(_)) => slcan::OK,
            Ok(Command::Open | Command::ListenOnly) => {
                self.open = true;
                slcan::OK
            }
            Ok(Command::Close) => {
                self.open = false;
                slcan::OK
            }
            Ok(Command::Version) => b"V1013\r",
            Ok(Command::Serial) => b"NMRNT\r",
            Ok(Command::Flags) => b"F00\r",
            Ok(Command::Transmit(_)) if !self.open => slcan::ERROR,
            Ok(Command::Transmit(frame)) => {
                io.write_bytes(if frame.extended { b"Z\r" } else { b"z\r" })?;
                return self.on_bus(frame, device, io);
            }
            Err(_) => slcan::ERROR,
        };
        io.write_bytes(reply)
    }

    /// A frame the host put on the bus reaches the controller.
    fn on_bus(
        &mut self,
        frame: CanFrame,
        device: &SharedDevice,
        io: &mut impl BytePort,
    ) -> io::Result<()> {
        if frame.id != self.ids.host_to_device || frame.extended != self.ids.extended || frame.rtr {
            return Ok(());
        }
        let packet = match self.rx.on_frame(frame.payload()) {
            RxEvent::Complete(p) => p.to_vec(),
            RxEvent::FlowControl(fc) | RxEvent::Failed(_, Some(fc)) => return self.emit(&fc, io),
            RxEvent::Pending | RxEvent::Failed(_, None) => return Ok(()),
        };
        let mut out = [0u8; MAX_PACKET];
        let reply = {
            let mut dev = lock(device);
            let power = dev.power().clone();
            if power.is_cut() {
                return Ok(());
            }
            let n = dev.firmware_mut().handle_packet(&packet, &mut out);
            n.filter(|_| !power.is_cut())
        };
        match reply {
            Some(n) => self.send_message(&out[..n], io),
            None => Ok(()),
        }
    }

    /// Sends one ISO-TP message, waiting for the host's flow control; other lines that arrive meanwhile
    /// are kept for later. A host that never sends flow control gets the transfer abandoned.
    fn send_message(&mut self, data: &[u8], io: &mut impl BytePort) -> io::Result<()> {
        let Ok(mut tx) = IsoTpSender::new(Self::tx_config(self.ids), data) else {
            return Ok(());
        };
        let mut deadline = Instant::now() + FLOW_CONTROL_TIMEOUT;
        while !tx.is_done() && self.open {
            if let Some(frame) = tx.next_frame() {
                self.emit(&frame, io)?;
                if tx.st_min_us() > 0 && !tx.is_done() {
                    std::thread::sleep(Duration::from_micros(tx.st_min_us() as u64));
                }
                continue;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            let seen = self.pending.len();
            self.read_lines(io, left.min(TICK))?;
            let fresh: Vec<Vec<u8>> = self.pending.drain(seen..).collect();
            for line in fresh {
                match self.flow_control(&line) {
                    Some(fc) => {
                        io.write_bytes(b"z\r")?;
                        if tx.on_flow_control(fc.payload()).is_err() {
                            return Ok(());
                        }
                        deadline = Instant::now() + FLOW_CONTROL_TIMEOUT;
                    }
                    None => self.pending.push_back(line),
                }
            }
        }
        Ok(())
    }

    /// The line as a flow-control frame for the controller, if it is one.
    fn flow_control(&self, line: &[u8]) -> Option<CanFrame> {
        match slcan::parse(line) {
            Ok(Command::Transmit(f))
                if f.id == self.ids.host_to_device
                    && f.extended == self.ids.extended
                    && f.payload().first().is_some_and(|b| b >> 4 == 3) =>
            {
                Some(f)
            }
            _ => None,
        }
    }

    /// A frame from the controller, as the adapter reports a received frame.
    fn emit(&self, frame: &CanFrame, io: &mut impl BytePort) -> io::Result<()> {
        if !self.open {
            return Ok(());
        }
        let mut line = [0u8; 32];
        match slcan::encode_frame(frame, &mut line) {
            Ok(n) => io.write_bytes(&line[..n]),
            Err(_) => Ok(()),
        }
    }
}
