//! Starting `hil-sim` as a process and waiting for its `ready` block: what end-to-end tests and the
//! host's link tests use. The process is killed when the handle is dropped, also on a failing test.

use std::ffi::OsStr;
use std::io::{self, BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

use crate::ready::{Endpoints, ReadyError};

/// How long [`HilSimProcess::spawn`] waits for `ready` by default.
pub const READY_TIMEOUT: Duration = Duration::from_secs(20);

/// Why the process could not be started, reached or stopped.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// The program could not be run.
    #[error("starting {program}: {source}")]
    Spawn {
        /// The program.
        program: PathBuf,
        /// What failed.
        source: io::Error,
    },
    /// It printed no complete `ready` block in time, or a wrong one.
    #[error("{program} did not get ready: {source}")]
    NotReady {
        /// The program.
        program: PathBuf,
        /// What was wrong.
        source: ReadyError,
    },
    /// It did not exit in time after a signal.
    #[error("{program} (pid {pid}) did not exit within {timeout:?} of {signal}; killed it")]
    NoExit {
        /// The program.
        program: PathBuf,
        /// Its pid.
        pid: u32,
        /// The signal sent.
        signal: Signal,
        /// How long it was given.
        timeout: Duration,
    },
    /// Signalling or waiting failed.
    #[error("{program}: {source}")]
    Io {
        /// The program.
        program: PathBuf,
        /// What failed.
        source: io::Error,
    },
}

/// A running `hil-sim` process.
pub struct HilSimProcess {
    program: PathBuf,
    child: Child,
    endpoints: Endpoints,
    stdout: Receiver<String>,
    exited: Option<ExitStatus>,
}

impl HilSimProcess {
    /// Runs `program` with `args` (stdout piped, stderr inherited) and waits up to `timeout` for `ready`.
    pub fn spawn<I, S>(program: &Path, args: I, timeout: Duration) -> Result<Self, ProcessError>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        let mut child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|source| ProcessError::Spawn {
                program: program.to_owned(),
                source,
            })?;
        let (tx, rx) = mpsc::channel();
        let out = child.stdout.take().map(BufReader::new);
        std::thread::spawn(move || {
            for line in out
                .into_iter()
                .flat_map(|o| o.lines())
                .map_while(Result::ok)
            {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let deadline = Instant::now() + timeout;
        let lines = std::iter::from_fn(|| {
            let left = deadline.saturating_duration_since(Instant::now());
            match rx.recv_timeout(left) {
                Ok(line) => Some(Ok(line)),
                Err(RecvTimeoutError::Timeout) => Some(Err(io::Error::new(
                    io::ErrorKind::TimedOut,
                    format!("no ready block within {timeout:?}"),
                ))),
                Err(RecvTimeoutError::Disconnected) => None,
            }
        });
        let endpoints = match Endpoints::read_ready(lines) {
            Ok(e) => e,
            Err(source) => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(ProcessError::NotReady {
                    program: program.to_owned(),
                    source,
                });
            }
        };
        Ok(Self {
            program: program.to_owned(),
            child,
            endpoints,
            stdout: rx,
            exited: None,
        })
    }

    /// Where it can be reached.
    pub fn endpoints(&self) -> &Endpoints {
        &self.endpoints
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Waits up to `timeout` for a line `event` on its stdout (such as [`crate::ready::POWER_CUT`]).
    pub fn wait_for_line(&self, event: &str, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.stdout.recv_timeout(left) {
                Ok(line) if line.trim_end() == event => return true,
                Ok(_) => {}
                Err(_) => return false,
            }
        }
    }

    /// Sends `signal` and waits up to `timeout` for the exit; kills it if it does not exit.
    pub fn stop_with(
        &mut self,
        signal: Signal,
        timeout: Duration,
    ) -> Result<ExitStatus, ProcessError> {
        let io = |source| ProcessError::Io {
            program: self.program.clone(),
            source,
        };
        if let Some(status) = self.exited {
            return Ok(status);
        }
        kill(Pid::from_raw(self.child.id() as i32), signal).map_err(|e| io(e.into()))?;
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(status) = self.child.try_wait().map_err(io)? {
                self.exited = Some(status);
                return Ok(status);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        self.exited = self.child.wait().ok();
        Err(ProcessError::NoExit {
            program: self.program.clone(),
            pid: self.child.id(),
            signal,
            timeout,
        })
    }

    /// SIGTERM, then the exit status (killed after 10 s).
    pub fn terminate(mut self) -> Result<ExitStatus, ProcessError> {
        self.stop_with(Signal::SIGTERM, Duration::from_secs(10))
    }
}

impl Drop for HilSimProcess {
    fn drop(&mut self) {
        if self.exited.is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
