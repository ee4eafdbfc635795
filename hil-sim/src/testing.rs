//! Helpers for tests that talk to an emulated device: a minimal request/response client over any byte
//! port (a pty opened with `serialport`, a [`crate::MemoryPort`]) and a fixture model table. The host's
//! real link client lives in the host crate; this one only serves the tests.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

use marionette_protocol::host::{encode_request, ResponseReader};
use marionette_protocol::table::{model_table, table_chunks, ModelSpec};
use marionette_protocol::{Header, ModelKind, Request, Response, TableKind};

/// Why an exchange failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The port failed.
    #[error("port: {0}")]
    Io(#[from] io::Error),
    /// No reply with the request's tag in time.
    #[error("no reply to {request} within {timeout:?}")]
    Timeout {
        /// The request, abbreviated.
        request: String,
        /// How long it waited.
        timeout: Duration,
    },
    /// The device refused a step of an upload.
    #[error("{request} got {response:?}")]
    Refused {
        /// The request, abbreviated.
        request: String,
        /// The reply (boxed: a response can be large).
        response: Box<Response>,
    },
}

/// Sends requests with increasing tags and waits for the reply carrying the same tag.
pub struct FrameClient<P: Read + Write> {
    port: P,
    reader: ResponseReader,
    tag: u8,
    early: VecDeque<(Header, Response)>,
    /// How long [`FrameClient::request`] waits.
    pub timeout: Duration,
}

fn name(request: &Request) -> String {
    let s = format!("{request:?}");
    s.chars().take(60).collect()
}

impl<P: Read + Write> FrameClient<P> {
    /// A client on `port` (whose reads should time out, as serial ports and memory ports do).
    pub fn new(port: P) -> Self {
        Self {
            port,
            reader: ResponseReader::new(),
            tag: 0,
            early: VecDeque::new(),
            timeout: Duration::from_secs(5),
        }
    }

    /// The port back.
    pub fn into_inner(self) -> P {
        self.port
    }

    /// Sends `request` without waiting; returns its tag.
    pub fn send(&mut self, request: &Request) -> Result<u8, ClientError> {
        let tag = self.tag;
        self.tag = self.tag.wrapping_add(1);
        let frame = encode_request(tag, request).map_err(|e| io::Error::other(e.to_string()))?;
        self.port.write_all(&frame)?;
        self.port.flush()?;
        Ok(tag)
    }

    /// Every decodable reply that arrives within `timeout` (damaged frames are skipped).
    pub fn collect(&mut self, timeout: Duration) -> Result<Vec<(Header, Response)>, ClientError> {
        let deadline = Instant::now() + timeout;
        let mut out: Vec<_> = self.early.drain(..).collect();
        let mut buf = [0u8; 1024];
        while Instant::now() < deadline {
            match self.port.read(&mut buf) {
                Ok(n) => out.extend(self.reader.feed(&buf[..n]).into_iter().flatten()),
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e.into()),
            }
        }
        Ok(out)
    }

    /// Sends `request` and waits for its reply.
    pub fn request(&mut self, request: &Request) -> Result<Response, ClientError> {
        let tag = self.send(request)?;
        let deadline = Instant::now() + self.timeout;
        let mut buf = [0u8; 1024];
        loop {
            let mine = self.early.iter().position(|(h, _)| h.tag == tag);
            if let Some((_, reply)) = mine.and_then(|i| self.early.remove(i)) {
                return Ok(reply);
            }
            if Instant::now() >= deadline {
                return Err(ClientError::Timeout {
                    request: name(request),
                    timeout: self.timeout,
                });
            }
            match self.port.read(&mut buf) {
                Ok(n) => {
                    let replies = self.reader.feed(&buf[..n]);
                    self.early.extend(replies.into_iter().flatten());
                }
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e.into()),
            }
        }
    }

    /// Uploads and activates a table: begin, chunks, activate, each acknowledged.
    pub fn upload(&mut self, kind: TableKind, table: &[u8]) -> Result<(), ClientError> {
        for request in table_chunks(kind, table) {
            match self.request(&request)? {
                Response::Ok | Response::Received { .. } => {}
                response => {
                    return Err(ClientError::Refused {
                        request: name(&request),
                        response: Box::new(response),
                    })
                }
            }
        }
        Ok(())
    }
}

/// A valid model table of `models` models (2-D, `states` states, left-to-right, unit covariances), model
/// `i` of concept `i`, the means shifted by `shift` so that two fixtures differ.
///
/// # Panics
/// When `models` exceeds the table's capacity (64).
pub fn fixture_model_table(models: usize, states: usize, shift: f32) -> Vec<u8> {
    let n = states.max(1);
    let d = 2;
    let mut log_init = vec![f32::NEG_INFINITY; n];
    log_init[0] = 0.0;
    let mut log_trans = vec![f32::NEG_INFINITY; n * n];
    for i in 0..n {
        if i + 1 < n {
            log_trans[i * n + i] = 0.5f32.ln();
            log_trans[i * n + i + 1] = 0.5f32.ln();
        } else {
            log_trans[i * n + i] = 0.0;
        }
    }
    // U = I packed lower-triangular: (1), (0, 1).
    let chol: Vec<f32> = (0..n).flat_map(|_| [1.0, 0.0, 1.0]).collect();
    let log_norm = vec![-(2.0 * std::f32::consts::PI).ln(); n];
    let names: Vec<String> = (0..models).map(|i| format!("concept{i}")).collect();
    let means: Vec<Vec<f32>> = (0..models)
        .map(|m| {
            (0..n * d)
                .map(|k| shift + m as f32 + (k % d) as f32 * 0.5 + (k / d) as f32)
                .collect()
        })
        .collect();
    let specs: Vec<ModelSpec<'_>> = (0..models)
        .map(|i| ModelSpec {
            id: i as u16,
            kind: ModelKind::Prototype,
            concept_id: i as u16,
            name: &names[i],
            log_init: &log_init,
            log_trans: &log_trans,
            means: &means[i],
            chol: &chol,
            log_norm: &log_norm,
        })
        .collect();
    model_table(&specs).expect("the fixture is a valid table")
}
