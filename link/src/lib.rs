#![doc = include_str!("../README.md")]
#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod any;
pub mod client;
pub mod error;
pub mod hil_sim;
mod once;
pub mod port;
pub mod process;
pub mod ready;
pub mod serial;
pub mod signer;
pub mod slcan;
pub mod transport;

pub use any::{open, open_with, AnyTransport};
pub use client::{Client, ClientConfig, Uploaded, BUSY_FOR_AT_MOST};
pub use error::LinkError;
pub use hil_sim::HilSim;
/// Signals for [`EmulatorProcess::stop_with`].
pub use nix::sys::signal::Signal;
pub use port::Port;
pub use process::{EmulatorProcess, LaunchError, READY_TIMEOUT};
pub use ready::{Ready, ReadyError};
pub use serial::SerialTransport;
pub use signer::{KeyFileError, Signer};
pub use slcan::SlcanTransport;
pub use transport::Transport;
