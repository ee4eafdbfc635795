//! Host and device in one process: the emulated device served on an in-memory link, as postcard-rpc's
//! test channels do. Tests hold the host's end ([`MemoryPort`], `std::io::Read + Write`) and the device.

use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use marionette_protocol::can::CanIds;

use crate::can_adapter::SlcanAdapter;
use crate::device::{BootError, SharedDevice, SimConfig, SimDevice};
use crate::faults::FaultConfig;
use crate::port::{duplex, MemoryPort};
use crate::serial::SerialRunner;

/// A device served by a thread of this process. Dropping it stops the thread.
pub struct InProcessSim {
    device: SharedDevice,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<io::Result<()>>>,
}

impl InProcessSim {
    /// Boots a device and serves COBS frames on an in-memory serial link; returns the host's end.
    pub fn serial(
        config: &SimConfig,
        faults: FaultConfig,
    ) -> Result<(Self, MemoryPort), BootError> {
        let mut runner = SerialRunner::new(faults);
        Self::serve(SimDevice::boot_shared(config)?, move |dev, io, stop| {
            runner.serve(dev, io, stop)
        })
    }

    /// Boots a device behind an emulated SLCAN adapter; the host's end speaks SLCAN lines.
    pub fn slcan(config: &SimConfig, ids: CanIds) -> Result<(Self, MemoryPort), BootError> {
        let mut adapter = SlcanAdapter::new(ids);
        Self::serve(SimDevice::boot_shared(config)?, move |dev, io, stop| {
            adapter.serve(dev, io, stop)
        })
    }

    fn serve(
        device: SharedDevice,
        mut serve: impl FnMut(&SharedDevice, &mut MemoryPort, &AtomicBool) -> io::Result<()>
            + Send
            + 'static,
    ) -> Result<(Self, MemoryPort), BootError> {
        let (host, mut dev_end) = duplex();
        let stop = Arc::new(AtomicBool::new(false));
        let (d, s) = (device.clone(), stop.clone());
        let thread = std::thread::spawn(move || serve(&d, &mut dev_end, &s));
        Ok((
            Self {
                device,
                stop,
                thread: Some(thread),
            },
            host,
        ))
    }

    /// The device (lock it with [`crate::device::lock`]).
    pub fn device(&self) -> &SharedDevice {
        &self.device
    }

    /// Stops serving; returns how the link thread ended.
    pub fn stop(&mut self) -> io::Result<()> {
        self.stop.store(true, Ordering::SeqCst);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(r)) => r.or_else(|e| match e.kind() {
                // The host dropped its end first: that is how a test usually ends.
                io::ErrorKind::BrokenPipe => Ok(()),
                _ => Err(e),
            }),
            Some(Err(_)) => Err(io::Error::other("the link thread panicked")),
            None => Ok(()),
        }
    }

    /// Stops serving and hands the device back (to reboot it on the same flash, for instance).
    pub fn into_device(mut self) -> io::Result<SimDevice> {
        self.stop()?;
        let device = self.device.clone();
        drop(self);
        Arc::try_unwrap(device)
            .map(|m| m.into_inner().unwrap_or_else(|e| e.into_inner()))
            .map_err(|_| {
                io::Error::other("the device is still shared (a clone of device() is alive)")
            })
    }
}

impl Drop for InProcessSim {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}
