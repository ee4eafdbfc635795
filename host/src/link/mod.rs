//! Talking to the marionette's controller: one [`Client`] over any [`Transport`] — a serial port carrying
//! COBS frames ([`serial`]), or CAN through an SLCAN adapter carrying ISO-TP messages ([`slcan`]).
//!
//! Every command gets a fresh tag (a sequence number the device echoes). When no reply comes in time the
//! client sends the very same packet again, tag and all; the device answers a repeated tag from its reply
//! cache instead of running the command twice.

pub mod serial;
pub mod slcan;

use std::time::{Duration, Instant};

use marionette_protocol::frame::FrameError;
use marionette_protocol::host::{decode_response, request_packet};
use marionette_protocol::message::{
    Capacities, DemoBegin, FeatureFrame, HelloReply, Ranking, Request, Response, TableKind,
    TableStatus, WireError,
};
use marionette_protocol::PROTOCOL_VERSION;

/// Moves whole packets (`header ++ body ++ CRC`) to and from the device.
pub trait Transport {
    /// Sends one packet.
    fn send(&mut self, packet: &[u8]) -> Result<(), LinkError>;
    /// The next packet from the device, or `None` when none came within `timeout`.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, LinkError>;
    /// What this is, for messages: `serial /dev/pts/3`, `SLCAN /tmp/can`.
    fn describe(&self) -> String;
}

/// Why talking to the device failed. Every message names the link.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The port could not be opened or used.
    #[error("{link}: {why}")]
    Io {
        /// The link.
        link: String,
        /// What the OS said.
        why: String,
    },
    /// Nothing came back.
    #[error("{link}: no reply to {what} after {tries} tries of {timeout:?} (is the device connected and powered?)")]
    Silent {
        /// The link.
        link: String,
        /// The command.
        what: String,
        /// Attempts made.
        tries: u32,
        /// Per attempt.
        timeout: Duration,
    },
    /// The device speaks another protocol version.
    #[error("{link}: the device speaks protocol version {device}, this host speaks {host}; update the older side")]
    Version {
        /// The link.
        link: String,
        /// Device's version.
        device: u16,
        /// Ours.
        host: u16,
    },
    /// The device refused a command.
    #[error("{link}: the device refused {what}: {error}")]
    Refused {
        /// The link.
        link: String,
        /// The command.
        what: String,
        /// Its reason.
        error: WireError,
    },
    /// A reply that makes no sense for the command.
    #[error("{link}: unexpected reply to {what}: {reply}")]
    Unexpected {
        /// The link.
        link: String,
        /// The command.
        what: String,
        /// What came.
        reply: String,
    },
    /// Something we wanted to send does not fit the device.
    #[error("{link}: {why}")]
    Capacity {
        /// The link.
        link: String,
        /// What does not fit.
        why: String,
    },
}

/// Timeouts and retries of a client.
#[derive(Clone, Copy, Debug)]
pub struct ClientConfig {
    /// How long to wait for each reply.
    pub timeout: Duration,
    /// How many times a command is sent before giving up.
    pub tries: u32,
}

impl Default for ClientConfig {
    fn default() -> Self {
        ClientConfig {
            timeout: Duration::from_millis(700),
            tries: 4,
        }
    }
}

/// A connected device: what it said in its hello, and the link to it.
pub struct Client<T: Transport> {
    transport: T,
    cfg: ClientConfig,
    next_tag: u8,
    /// Set by `connect`, so always present afterwards.
    hello: Option<HelloReply>,
}

fn short(req: &Request) -> String {
    let s = format!("{req:?}");
    let end = s.find(['(', '{', ' ']).unwrap_or(s.len());
    s[..end].to_string()
}

impl<T: Transport> Client<T> {
    /// Says hello and checks that the device speaks our protocol version.
    pub fn connect(transport: T, cfg: ClientConfig) -> Result<Self, LinkError> {
        // Start tags where a restarted host is unlikely to repeat the device's last one.
        let next_tag = (std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos())
            % 250) as u8
            + 1;
        let mut c = Client {
            transport,
            cfg,
            next_tag,
            hello: None,
        };
        let reply = c.request(&Request::Hello(marionette_protocol::message::Hello {
            protocol_version: PROTOCOL_VERSION,
        }))?;
        match reply {
            Response::Hello(h) if h.protocol_version == PROTOCOL_VERSION => c.hello = Some(h),
            Response::Hello(h) => return Err(c.version_error(h.protocol_version)),
            other => return Err(c.unexpected("Hello", &other)),
        }
        Ok(c)
    }

    /// The device's hello: its versions and capacities.
    pub fn hello(&self) -> &HelloReply {
        self.hello.as_ref().expect("connect() stores the hello")
    }

    /// The device's capacities.
    pub fn capacities(&self) -> &Capacities {
        &self.hello().capacities
    }

    /// The link, for messages.
    pub fn describe(&self) -> String {
        self.transport.describe()
    }

    fn version_error(&self, device: u16) -> LinkError {
        LinkError::Version {
            link: self.describe(),
            device,
            host: PROTOCOL_VERSION,
        }
    }

    fn unexpected(&self, what: &str, reply: &Response) -> LinkError {
        LinkError::Unexpected {
            link: self.describe(),
            what: what.into(),
            reply: format!("{reply:?}"),
        }
    }

    fn take_tag(&mut self) -> u8 {
        let t = self.next_tag;
        // Tag 0 is what a device uses when it cannot read a header; never use it for a command.
        self.next_tag = if t == 255 { 1 } else { t + 1 };
        t
    }

    /// Waits for the reply tagged `tag`; replies to older commands are dropped. A version mismatch is
    /// reported as such whatever its tag.
    fn await_reply(&mut self, tag: u8, timeout: Duration) -> Result<Option<Response>, LinkError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(packet) = self.transport.recv(left)? else {
                return Ok(None);
            };
            match decode_response(&packet) {
                Ok((h, Response::Error(WireError::VersionMismatch { device, .. })))
                    if h.tag == tag || h.tag == 0 =>
                {
                    return Err(self.version_error(device));
                }
                Ok((h, r)) if h.tag == tag => return Ok(Some(r)),
                Ok(_) => continue,
                Err(FrameError::Version { got, .. }) => return Err(self.version_error(got as u16)),
                // A damaged packet: wait on (the retry will cover it).
                Err(_) => continue,
            }
        }
    }

    /// Sends `req` and returns the device's reply, retrying with the same tag on silence. A refusal
    /// (`Response::Error`) becomes [`LinkError::Refused`].
    pub fn request(&mut self, req: &Request) -> Result<Response, LinkError> {
        let tag = self.take_tag();
        let packet = request_packet(tag, req).map_err(|e| LinkError::Capacity {
            link: self.describe(),
            why: e.to_string(),
        })?;
        for _ in 0..self.cfg.tries {
            self.transport.send(&packet)?;
            match self.await_reply(tag, self.cfg.timeout)? {
                Some(Response::Error(error)) => {
                    return Err(LinkError::Refused {
                        link: self.describe(),
                        what: short(req),
                        error,
                    })
                }
                Some(r) => return Ok(r),
                None => continue,
            }
        }
        Err(LinkError::Silent {
            link: self.describe(),
            what: short(req),
            tries: self.cfg.tries,
            timeout: self.cfg.timeout,
        })
    }

    fn expect_ok(&mut self, req: &Request) -> Result<(), LinkError> {
        match self.request(req)? {
            Response::Ok | Response::Received { .. } => Ok(()),
            other => Err(self.unexpected(&short(req), &other)),
        }
    }

    /// The active table of `kind`, if any.
    pub fn table_status(&mut self, kind: TableKind) -> Result<TableStatus, LinkError> {
        match self.request(&Request::TableStatus(kind))? {
            Response::TableStatus(s) => Ok(s),
            other => Err(self.unexpected("TableStatus", &other)),
        }
    }

    /// Uploads a whole table and activates it. The device writes it to its inactive slot and switches only
    /// when it is whole and verified, so on any failure its previous table stays active.
    pub fn upload(&mut self, kind: TableKind, table: &[u8]) -> Result<(), LinkError> {
        let max = match kind {
            TableKind::Models => self.capacities().max_model_table,
            TableKind::Motor => self.capacities().max_motor_table,
        } as usize;
        if table.len() > max {
            return Err(LinkError::Capacity {
                link: self.describe(),
                why: format!(
                    "a {kind:?} table of {} bytes does not fit the device's {max}",
                    table.len()
                ),
            });
        }
        let mut reqs = marionette_protocol::table::table_chunks(kind, table);
        let activate = reqs.pop().expect("table_chunks ends with an activate");
        for r in &reqs {
            self.expect_ok(r)?;
        }
        self.expect_ok(&Request::TableVerify(kind))?;
        self.expect_ok(&activate)
    }

    /// Streams a demonstration's feature frames and returns the device's ranking of every loaded model.
    /// Frames get no reply, so the ranking's frame count is checked; a demo that lost frames on the way
    /// is sent again.
    pub fn score(&mut self, frames: &[Vec<f32>]) -> Result<Ranking, LinkError> {
        let dim = frames.first().map_or(0, |f| f.len());
        if dim == 0
            || dim > self.capacities().max_dim as usize
            || frames.iter().any(|f| f.len() != dim)
        {
            return Err(LinkError::Capacity {
                link: self.describe(),
                why: format!(
                    "frames of dimension {dim} (the device takes 1..={}, all alike)",
                    self.capacities().max_dim
                ),
            });
        }
        for _ in 0..self.cfg.tries {
            self.expect_ok(&Request::DemoBegin(DemoBegin {
                dim: dim as u8,
                report_every: 0,
            }))?;
            for f in frames {
                let values =
                    heapless::Vec::from_slice(f).expect("dimension checked against the device");
                let tag = self.take_tag();
                let packet = request_packet(tag, &Request::Frame(FeatureFrame { values }))
                    .map_err(|e| LinkError::Capacity {
                        link: self.describe(),
                        why: e.to_string(),
                    })?;
                self.transport.send(&packet)?;
            }
            match self.request(&Request::DemoEnd)? {
                Response::Ranking(r) if r.frames as usize == frames.len() => return Ok(r),
                Response::Ranking(_) => continue,
                other => return Err(self.unexpected("DemoEnd", &other)),
            }
        }
        Err(LinkError::Silent {
            link: self.describe(),
            what: "a whole demonstration's frames".into(),
            tries: self.cfg.tries,
            timeout: self.cfg.timeout,
        })
    }

    /// Plays a concept's motor program.
    pub fn play(&mut self, concept_id: u16) -> Result<(), LinkError> {
        self.expect_ok(&Request::Play(marionette_protocol::message::Play {
            concept_id,
        }))
    }

    /// Stops all motion at once.
    pub fn stop(&mut self) -> Result<(), LinkError> {
        self.expect_ok(&Request::Stop)
    }

    /// Keeps the device's watchdog fed during playback.
    pub fn keep_alive(&mut self) -> Result<(), LinkError> {
        self.request(&Request::Hello(marionette_protocol::message::Hello {
            protocol_version: PROTOCOL_VERSION,
        }))
        .map(|_| ())
    }

    /// The transport, e.g. to inject faults in tests.
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }
}

/// Either link, chosen at run time (`--can` or not).
pub enum AnyTransport {
    /// A serial port with COBS frames.
    Serial(serial::SerialTransport),
    /// An SLCAN adapter with ISO-TP.
    Slcan(slcan::SlcanTransport),
}

impl Transport for AnyTransport {
    fn send(&mut self, packet: &[u8]) -> Result<(), LinkError> {
        match self {
            AnyTransport::Serial(t) => t.send(packet),
            AnyTransport::Slcan(t) => t.send(packet),
        }
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, LinkError> {
        match self {
            AnyTransport::Serial(t) => t.recv(timeout),
            AnyTransport::Slcan(t) => t.recv(timeout),
        }
    }
    fn describe(&self) -> String {
        match self {
            AnyTransport::Serial(t) => t.describe(),
            AnyTransport::Slcan(t) => t.describe(),
        }
    }
}

/// Opens `port` — a serial port, or with `can` an SLCAN adapter on the protocol's default CAN ids — and
/// says hello.
pub fn open(port: &str, can: bool, cfg: ClientConfig) -> Result<Client<AnyTransport>, LinkError> {
    let t = if can {
        AnyTransport::Slcan(slcan::SlcanTransport::open(
            port,
            marionette_protocol::can::CanIds::default(),
        )?)
    } else {
        AnyTransport::Serial(serial::SerialTransport::open(port)?)
    };
    Client::connect(t, cfg)
}
