//! A pseudo-terminal standing in for a serial port: the emulator holds the master, a client opens the
//! slave by its path (or by a symbolic link the emulator made to it).

use std::io;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::time::Duration;

use nix::errno::Errno;
use nix::fcntl::{fcntl, FcntlArg, OFlag};
use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};

use crate::port::BytePort;

/// Why a pseudo-terminal could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum PtyError {
    /// The kernel refused a pty, raw mode or its name.
    #[error("cannot open a pseudo-terminal{}", link_note(.link))]
    Open {
        /// The symbolic link it was meant for.
        link: Option<PathBuf>,
        /// What failed.
        source: Errno,
    },
    /// The symbolic link could not be made.
    #[error("cannot make the symbolic link {link} to {target}")]
    Link {
        /// The link.
        link: PathBuf,
        /// The pty slave it should point at.
        target: PathBuf,
        /// What failed.
        source: io::Error,
    },
    /// Something that is not a symbolic link is in the way; it is left alone.
    #[error("{0} exists and is not a symbolic link; not replacing it")]
    NotALink(PathBuf),
    /// A symbolic link whose target exists (another emulator's pty, or a file) is in the way; it is left
    /// alone.
    #[error("{} is a live symbolic link (to {}, which exists: another hil-sim's pty?); not replacing it (remove it if it is stale)", link.display(), target.display())]
    LiveLink {
        /// The link.
        link: PathBuf,
        /// What it points to.
        target: PathBuf,
    },
}

fn link_note(link: &Option<PathBuf>) -> String {
    link.as_ref()
        .map(|l| format!(" for {}", l.display()))
        .unwrap_or_default()
}

/// A pty in raw mode. The slave stays open inside the emulator, so reading the master does not fail with
/// EIO while no client has the port open. Dropping it removes the symbolic link, if it still points here.
pub struct Pty {
    master: OwnedFd,
    _slave: OwnedFd,
    slave_path: PathBuf,
    link: Option<PathBuf>,
}

impl Pty {
    /// Opens a pty; with `link`, makes `link` a symbolic link to its slave (replacing a stale link, one
    /// whose target is gone; a live one is refused).
    pub fn open(link: Option<&Path>) -> Result<Self, PtyError> {
        let err = |source| PtyError::Open {
            link: link.map(Path::to_owned),
            source,
        };
        let pty = nix::pty::openpty(None, None).map_err(err)?;
        // Raw: no echo, no CR/LF translation, no signal characters. Binary frames pass untouched.
        let mut t = tcgetattr(&pty.slave).map_err(err)?;
        cfmakeraw(&mut t);
        tcsetattr(&pty.slave, SetArg::TCSANOW, &t).map_err(err)?;
        let flags = OFlag::from_bits_truncate(fcntl(&pty.master, FcntlArg::F_GETFL).map_err(err)?);
        fcntl(&pty.master, FcntlArg::F_SETFL(flags | OFlag::O_NONBLOCK)).map_err(err)?;
        let slave_path = nix::unistd::ttyname(&pty.slave).map_err(err)?;
        let mut pty = Self {
            master: pty.master,
            _slave: pty.slave,
            slave_path,
            link: None,
        };
        if let Some(link) = link {
            replace_link(link, &pty.slave_path)?;
            pty.link = Some(link.to_owned());
        }
        Ok(pty)
    }

    /// The path a client opens: the symbolic link if one was asked for, else the slave itself.
    pub fn path(&self) -> &Path {
        self.link.as_deref().unwrap_or(&self.slave_path)
    }

    /// The slave device (`/dev/pts/N`).
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }
}

fn replace_link(link: &Path, target: &Path) -> Result<(), PtyError> {
    let err = |source| PtyError::Link {
        link: link.to_owned(),
        target: target.to_owned(),
        source,
    };
    match std::fs::symlink_metadata(link) {
        // Stale: what it points to is gone (the pty of an emulator that exited without removing it).
        Ok(m) if m.file_type().is_symlink() && std::fs::metadata(link).is_err() => {
            std::fs::remove_file(link).map_err(err)?
        }
        Ok(m) if m.file_type().is_symlink() => {
            return Err(PtyError::LiveLink {
                link: link.to_owned(),
                target: std::fs::read_link(link).unwrap_or_default(),
            })
        }
        Ok(_) => return Err(PtyError::NotALink(link.to_owned())),
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(err(e)),
    }
    std::os::unix::fs::symlink(target, link).map_err(err)
}

impl Drop for Pty {
    fn drop(&mut self) {
        if let Some(link) = &self.link {
            if std::fs::read_link(link).is_ok_and(|t| t == self.slave_path) {
                let _ = std::fs::remove_file(link);
            }
        }
    }
}

impl BytePort for Pty {
    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
        let mut fds = [PollFd::new(self.master.as_fd(), PollFlags::POLLIN)];
        match poll(
            &mut fds,
            PollTimeout::try_from(ms).unwrap_or(PollTimeout::MAX),
        ) {
            Ok(0) | Err(Errno::EINTR) => return Ok(0),
            Ok(_) => {}
            Err(e) => return Err(e.into()),
        }
        match nix::unistd::read(&self.master, buf) {
            Ok(n) => Ok(n),
            // EIO: the last client just closed the slave; EAGAIN: a spurious wake-up.
            Err(Errno::EAGAIN | Errno::EIO | Errno::EINTR) => {
                std::thread::sleep(timeout.min(Duration::from_millis(5)));
                Ok(0)
            }
            Err(e) => Err(e.into()),
        }
    }

    fn write_bytes(&mut self, mut bytes: &[u8]) -> io::Result<()> {
        let mut stalls = 0;
        while !bytes.is_empty() {
            match nix::unistd::write(&self.master, bytes) {
                Ok(n) => bytes = &bytes[n..],
                Err(Errno::EINTR) => {}
                // The slave's queue is full: wait a little for the client, then drop, as a UART would.
                Err(Errno::EAGAIN) if stalls < 20 => {
                    stalls += 1;
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(Errno::EAGAIN | Errno::EIO) => return Ok(()),
                Err(e) => return Err(e.into()),
            }
        }
        Ok(())
    }
}
