//! The serial side of the emulated controller: COBS frames over a byte port, through fault injection,
//! into the firmware's own [`SerialPort`].

use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use marionette_firmware::{Link, SerialPort};

use crate::device::{lock, SharedDevice};
use crate::faults::{FaultConfig, FaultyStream};
use crate::port::BytePort;

/// How often the link thread wakes up with nothing to read, to run the player.
pub const TICK: Duration = Duration::from_millis(5);

/// Collects what the firmware writes during one call.
struct Outbox(Vec<u8>);

impl Link for Outbox {
    fn read(&mut self, _: &mut [u8]) -> usize {
        0
    }

    fn write(&mut self, bytes: &[u8]) {
        self.0.extend_from_slice(bytes);
    }
}

/// Serves the device on one serial byte port.
pub struct SerialRunner {
    port: Box<SerialPort>,
    to_device: FaultyStream,
    to_host: FaultyStream,
}

impl SerialRunner {
    /// A runner that injects `faults` (use `FaultConfig::default()` for a clean line).
    pub fn new(faults: FaultConfig) -> Self {
        Self {
            port: Box::new(SerialPort::new()),
            to_device: faults.to_device(),
            to_host: faults.to_host(),
        }
    }

    /// What the faults did so far, towards the device and towards the host.
    pub fn fault_counts(&self) -> [std::sync::Arc<crate::faults::FaultCounts>; 2] {
        [self.to_device.counts(), self.to_host.counts()]
    }

    /// Runs until `stop` is set or the port fails.
    pub fn serve(
        &mut self,
        device: &SharedDevice,
        io: &mut impl BytePort,
        stop: &AtomicBool,
    ) -> io::Result<()> {
        let mut buf = [0u8; 4096];
        while !stop.load(Ordering::SeqCst) {
            let now = Instant::now();
            let wait = [self.to_device.next_due(), self.to_host.next_due()]
                .into_iter()
                .flatten()
                .map(|t| t.saturating_duration_since(now))
                .fold(TICK, Duration::min);
            let n = io.read_timeout(&mut buf, wait)?;
            let out = self.step(device, &buf[..n], Instant::now());
            if !out.is_empty() {
                io.write_bytes(&out)?;
            }
        }
        Ok(())
    }

    /// Takes bytes from the host at `now`, lets the device handle those due, runs the player; returns the
    /// bytes due to the host. Nothing comes back once power is cut.
    pub fn step(&mut self, device: &SharedDevice, input: &[u8], now: Instant) -> Vec<u8> {
        self.to_device.push(input, now);
        let mut due = Vec::new();
        self.to_device.pop_due(now, &mut due);
        let mut outbox = Outbox(Vec::new());
        {
            let mut dev = lock(device);
            if !input.is_empty() {
                dev.heard_host();
            }
            let power = dev.power().clone();
            if power.is_cut() {
                self.to_device.clear();
                self.to_host.clear();
                return Vec::new();
            }
            for b in due {
                let before = outbox.0.len();
                self.port.feed(dev.firmware_mut(), &[b], &mut outbox);
                if power.is_cut() {
                    // The reply to the request that lost power is never sent.
                    outbox.0.truncate(before);
                    break;
                }
            }
            if !power.is_cut() {
                dev.firmware_mut().tick();
            }
        }
        self.to_host.push(&outbox.0, now);
        let mut out = Vec::new();
        self.to_host.pop_due(now, &mut out);
        out
    }
}
