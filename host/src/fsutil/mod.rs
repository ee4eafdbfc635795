//! Files a command writes: never half-written ([`write_atomic`], [`AtomicFile`]), and never over what is
//! not its own ([`Outputs`]: not one of its inputs, not a symbolic link's target, not a device node, not a
//! file that no earlier run of the same command wrote, which the output folder's [`MANIFEST`] records).

mod atomic;
mod manifest;
mod outputs;

pub use atomic::{write_atomic, AtomicFile};
pub use manifest::{ManifestError, MANIFEST};
pub use outputs::{OutputError, Outputs};
