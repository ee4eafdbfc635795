//! The host's side of authentication: the key file, the counter file beside it, and the [`Signer`] that
//! the client signs requests with (protocol README section 10).
//!
//! * Key file `KEY`: 64 lowercase hexadecimal digits and a newline, mode 0600, written once by
//!   [`write_new_key`] (which refuses to overwrite).
//! * Counter file `KEY.counter`: one decimal number, the end of the host's last counter lease (every counter
//!   below it may have been used). [`Signer`] reserves 1024 counters at a time, before using them: it writes
//!   the new end to `KEY.counter.tmp`, syncs it and renames it over `KEY.counter`, holding an exclusive lock
//!   on the key file meanwhile, so two processes with one key get disjoint leases and a crash never makes a
//!   counter be used twice. A lease starts above the stored end and above the current Unix time in
//!   microseconds.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

use marionette_protocol::auth::{Authenticator, Key, KeyError, KEY_LEN};
use nix::fcntl::{Flock, FlockArg};

/// Counters reserved per write of the counter file.
pub const HOST_LEASE: u64 = 1024;

/// Why a key or counter file could not be used. Messages name the file and never show the key.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum KeyFileError {
    /// The key file cannot be read.
    #[error("cannot read the key file {path}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        #[source]
        source: io::Error,
    },
    /// The key file does not hold a key.
    #[error("{path} is not a key file (64 hexadecimal digits, as `marionette keygen` writes)")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong with its text.
        #[source]
        source: KeyError,
    },
    /// `write_new_key` found a file there already.
    #[error(
        "{path} exists; a key is never overwritten (remove it first if you mean to replace it)"
    )]
    Exists {
        /// The file.
        path: PathBuf,
    },
    /// A key or counter file cannot be written.
    #[error("cannot write {path}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        #[source]
        source: io::Error,
    },
    /// The counter file does not hold a counter.
    #[error("{path} does not hold a counter (one decimal number); remove it to start above the current time")]
    Counter {
        /// The file.
        path: PathBuf,
    },
    /// The key file cannot be locked while the counter lease is written.
    #[error("cannot lock the key file {path} to reserve counters")]
    Lock {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        #[source]
        source: io::Error,
    },
    /// The operating system gave no random bytes.
    #[error("the operating system's random number generator failed")]
    Random(#[source] getrandom::Error),
    /// The counters are used up (a device's mark near 2^64).
    #[error("the counter cannot grow past {0}")]
    Exhausted(u64),
}

/// Reads the key in `path`.
pub fn read_key(path: &Path) -> Result<Key, KeyFileError> {
    let text = fs::read_to_string(path).map_err(|source| KeyFileError::Read {
        path: path.to_owned(),
        source,
    })?;
    Key::parse_hex(&text).map_err(|source| KeyFileError::Parse {
        path: path.to_owned(),
        source,
    })
}

/// Makes a new random key and writes it to `path` (mode 0600); refuses when `path` exists.
pub fn write_new_key(path: &Path) -> Result<Key, KeyFileError> {
    let mut bytes = [0u8; KEY_LEN];
    getrandom::fill(&mut bytes).map_err(KeyFileError::Random)?;
    let key = Key::from_bytes(bytes);
    let mut file = OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(|source| match source.kind() {
            io::ErrorKind::AlreadyExists => KeyFileError::Exists {
                path: path.to_owned(),
            },
            _ => KeyFileError::Write {
                path: path.to_owned(),
                source,
            },
        })?;
    let mut hex = [0u8; 2 * KEY_LEN + 1];
    key.write_hex((&mut hex[..2 * KEY_LEN]).try_into().expect("64 bytes"));
    hex[2 * KEY_LEN] = b'\n';
    file.write_all(&hex)
        .and_then(|()| file.sync_all())
        .map_err(|source| KeyFileError::Write {
            path: path.to_owned(),
            source,
        })?;
    Ok(key)
}

/// The counter file of the key file `key_path`: `KEY.counter`.
pub fn counter_path(key_path: &Path) -> PathBuf {
    let mut name = key_path.as_os_str().to_owned();
    name.push(".counter");
    PathBuf::from(name)
}

fn now_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

/// Where counters come from.
#[derive(Debug)]
enum Leases {
    /// Reserved in the counter file beside the key file.
    File { key: PathBuf, counter: PathBuf },
    /// Kept in this process only (a key that never outlives it, as in tests).
    Memory,
}

/// A key and its counter: what the client signs with.
#[derive(Debug)]
pub struct Signer {
    auth: Authenticator,
    leases: Leases,
    next: u64,
    end: u64,
}

impl Signer {
    /// The key in `key_path`, counters from `KEY.counter` beside it (created when missing).
    pub fn from_key_file(key_path: &Path) -> Result<Self, KeyFileError> {
        let key = read_key(key_path)?;
        let mut s = Self {
            auth: Authenticator::new(&key),
            leases: Leases::File {
                key: key_path.to_owned(),
                counter: counter_path(key_path),
            },
            next: 0,
            end: 0,
        };
        s.reserve(0)?;
        Ok(s)
    }

    /// `key` with counters kept in memory only, starting at the current time in microseconds.
    pub fn in_memory(key: &Key) -> Self {
        let start = now_us();
        Self {
            auth: Authenticator::new(key),
            leases: Leases::Memory,
            next: start,
            end: u64::MAX,
        }
    }

    /// The authenticator of the key.
    pub fn authenticator(&self) -> &Authenticator {
        &self.auth
    }

    /// The next counter (reserving a new lease when this one is used up).
    pub fn next_counter(&mut self) -> Result<u64, KeyFileError> {
        if self.next >= self.end {
            self.reserve(self.end)?;
        }
        let c = self.next;
        self.next += 1;
        Ok(c)
    }

    /// Continues above `mark` (a sealed `Replayed{mark}` said the device accepted up to it).
    pub fn skip_past(&mut self, mark: u64) -> Result<(), KeyFileError> {
        let floor = mark.checked_add(1).ok_or(KeyFileError::Exhausted(mark))?;
        if self.next >= floor {
            return Ok(());
        }
        match self.leases {
            Leases::Memory => {
                self.next = floor;
                Ok(())
            }
            Leases::File { .. } if floor < self.end => {
                self.next = floor;
                Ok(())
            }
            Leases::File { .. } => self.reserve(floor),
        }
    }

    /// Reserves a lease starting at or above `floor`, the stored end and the current time.
    fn reserve(&mut self, floor: u64) -> Result<(), KeyFileError> {
        let Leases::File { key, counter } = &self.leases else {
            self.end = u64::MAX;
            return Ok(());
        };
        let lock_file = File::open(key).map_err(|source| KeyFileError::Read {
            path: key.clone(),
            source,
        })?;
        let _lock = Flock::lock(lock_file, FlockArg::LockExclusive).map_err(|(_, e)| {
            KeyFileError::Lock {
                path: key.clone(),
                source: io::Error::from(e),
            }
        })?;
        let stored = read_counter(counter)?;
        let start = stored.max(floor).max(now_us());
        let end = start
            .checked_add(HOST_LEASE)
            .ok_or(KeyFileError::Exhausted(start))?;
        write_counter(counter, end)?;
        self.next = start;
        self.end = end;
        Ok(())
    }
}

fn read_counter(path: &Path) -> Result<u64, KeyFileError> {
    let mut text = String::new();
    match File::open(path) {
        Ok(mut f) => f
            .read_to_string(&mut text)
            .map_err(|source| KeyFileError::Read {
                path: path.to_owned(),
                source,
            })?,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(0),
        Err(source) => {
            return Err(KeyFileError::Read {
                path: path.to_owned(),
                source,
            })
        }
    };
    text.trim().parse().map_err(|_| KeyFileError::Counter {
        path: path.to_owned(),
    })
}

fn write_counter(path: &Path, end: u64) -> Result<(), KeyFileError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let err = |source| KeyFileError::Write {
        path: path.to_owned(),
        source,
    };
    let mut f = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(&tmp)
        .map_err(err)?;
    writeln!(f, "{end}")
        .and_then(|()| f.sync_all())
        .map_err(err)?;
    fs::rename(&tmp, path).map_err(err)?;
    // The rename itself is durable once the folder is synced.
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        File::open(dir).and_then(|d| d.sync_all()).map_err(err)?;
    }
    Ok(())
}
