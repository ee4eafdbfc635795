//! One client of the device over any [`Transport`].
//!
//! Every command gets a fresh tag (a sequence number the device echoes). When no reply comes in time the
//! client sends the very same packet again, tag and all; the device answers a repeated tag from its reply
//! cache instead of running the command twice.
//!
//! With a [`Signer`] every request is signed with the device's key and a fresh counter, and only replies
//! sealed by the device for that very request are taken (plain refusals aside, which a device sends when
//! it cannot check a signature): a forged reply on the bus is dropped and the real one awaited. A sealed
//! `Replayed{mark}` (the counter fell behind the device's) moves the counter past the mark and sends the
//! request once more.

use std::time::{Duration, Instant};

use marionette_protocol::auth::{Key, MAC_LEN};
use marionette_protocol::frame::{decode_body, FrameError};
use marionette_protocol::host::request_packet;
use marionette_protocol::message::{
    BestGuess, Capacities, DemoBegin, FeatureFrame, HelloReply, Ranking, Request, Response, SetKey,
    TableKind, TableStatus, WireError,
};
use marionette_protocol::signed::{encode_signed_request, open_response};
use marionette_protocol::{MAX_PACKET, PROTOCOL_VERSION};

use crate::error::LinkError;
use crate::signer::Signer;
use crate::transport::Transport;

/// How long [`Client::request`] keeps asking a device that answers `Busy`: an upload's erase takes one
/// round per flash sector (2 s each on the STM32F405), and a device playing a program says `Busy` until
/// the program ends.
pub const BUSY_FOR_AT_MOST: Duration = Duration::from_secs(120);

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

/// A table as the device took it: sealed with this sequence, this length and CRC (what `TableStatus` reports
/// once it is active).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Uploaded {
    /// The sequence it was given.
    pub sequence: u32,
    /// Its length in bytes.
    pub len: u32,
    /// The CRC-32 of its sealed bytes.
    pub crc: u32,
}

/// A connected device: what it said in its hello, and the link to it.
pub struct Client<T: Transport> {
    transport: T,
    cfg: ClientConfig,
    next_tag: u8,
    /// Set by `connect`, so always present afterwards.
    hello: Option<HelloReply>,
    /// Packets received that were not the awaited reply (other tags, undecodable), for [`LinkError::Silent`].
    stray: u64,
    signer: Option<Signer>,
}

/// A packet ready to send, and for a signed one the tag its reply's seal covers.
struct Outgoing {
    packet: Vec<u8>,
    mac: Option<[u8; MAC_LEN]>,
}

fn short(req: &Request) -> String {
    let s = format!("{req:?}");
    let end = s.find(['(', '{', ' ']).unwrap_or(s.len());
    s[..end].to_string()
}

impl<T: Transport> Client<T> {
    /// Says hello (unsigned) and checks that the device speaks our protocol version.
    pub fn connect(transport: T, cfg: ClientConfig) -> Result<Self, LinkError> {
        Self::connect_with(transport, cfg, None)
    }

    /// Says hello, signed with `signer`, and checks the protocol version; from then on every request is
    /// signed. A device without this key refuses the hello (`Unauthenticated`).
    pub fn connect_signed(
        transport: T,
        cfg: ClientConfig,
        signer: Signer,
    ) -> Result<Self, LinkError> {
        Self::connect_with(transport, cfg, Some(signer))
    }

    /// [`Client::connect`] or [`Client::connect_signed`].
    pub fn connect_with(
        transport: T,
        cfg: ClientConfig,
        signer: Option<Signer>,
    ) -> Result<Self, LinkError> {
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
            stray: 0,
            signer,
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

    /// The signer, when requests are signed.
    pub fn signer(&self) -> Option<&Signer> {
        self.signer.as_ref()
    }

    /// Signs every request from now on with `signer`, or none with `None`.
    pub fn set_signer(&mut self, signer: Option<Signer>) {
        self.signer = signer;
    }

    /// Gives the device its key: `SetKey`, sent unsigned (the device has no key to check it with, or a
    /// key being replaced). Only a device in its provisioning state takes it.
    pub fn provision(&mut self, key: &Key) -> Result<(), LinkError> {
        let signer = self.signer.take();
        let r = self.expect_ok(&Request::SetKey(SetKey {
            key: *key.as_bytes(),
        }));
        self.signer = signer;
        r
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

    pub(crate) fn unexpected(&self, what: &str, reply: &Response) -> LinkError {
        LinkError::Unexpected {
            link: self.describe(),
            what: what.into(),
            reply: format!("{reply:?}"),
        }
    }

    fn frame_error(&self, req: &Request, source: FrameError) -> LinkError {
        LinkError::Frame {
            link: self.describe(),
            what: short(req),
            source,
        }
    }

    fn take_tag(&mut self) -> u8 {
        let t = self.next_tag;
        // Tag 0 is what a device uses when it cannot read a header; never use it for a command.
        self.next_tag = if t == 255 { 1 } else { t + 1 };
        t
    }

    fn signing_error(&self, source: crate::signer::KeyFileError) -> LinkError {
        LinkError::Counter {
            link: self.describe(),
            source,
        }
    }

    /// The packet for `req` with `tag`: signed with a fresh counter when there is a signer.
    fn build(&mut self, tag: u8, req: &Request) -> Result<Outgoing, LinkError> {
        let Some(signer) = self.signer.as_mut() else {
            let packet = request_packet(tag, req).map_err(|e| self.frame_error(req, e))?;
            return Ok(Outgoing { packet, mac: None });
        };
        let counter = match signer.next_counter() {
            Ok(c) => c,
            Err(e) => return Err(self.signing_error(e)),
        };
        let mut packet = vec![0u8; MAX_PACKET];
        match encode_signed_request(tag, req, counter, signer.authenticator(), &mut packet) {
            Ok((n, mac)) => {
                packet.truncate(n);
                Ok(Outgoing {
                    packet,
                    mac: Some(mac),
                })
            }
            Err(e) => Err(self.frame_error(req, e)),
        }
    }

    /// Waits for the reply tagged `tag` (for a signed request, sealed for the request tagged `mac`);
    /// replies to older commands, damaged packets and forgeries are dropped. A version mismatch is
    /// reported as such whatever its tag.
    fn await_reply(
        &mut self,
        tag: u8,
        mac: Option<[u8; MAC_LEN]>,
        stop: bool,
        timeout: Duration,
    ) -> Result<Option<Response>, LinkError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(packet) = self.transport.recv(left)? else {
                return Ok(None);
            };
            let incoming = match open_response(&packet) {
                Ok(r) => r,
                Err(FrameError::Version { got, .. }) => return Err(self.version_error(got as u16)),
                // A damaged packet: wait on (the retry will cover it).
                Err(_) => {
                    self.stray += 1;
                    continue;
                }
            };
            let Ok(reply) = decode_body::<Response>(incoming.body) else {
                self.stray += 1;
                continue;
            };
            if let Response::Error(WireError::VersionMismatch { device, .. }) = reply {
                if incoming.seal.is_none() && (incoming.tag == tag || incoming.tag == 0) {
                    return Err(self.version_error(device));
                }
            }
            if incoming.tag != tag {
                self.stray += 1;
                continue;
            }
            let genuine = match (mac, incoming.seal) {
                (None, None) => true,
                (None, Some(_)) => false,
                (Some(m), Some(seal)) => self
                    .signer
                    .as_ref()
                    .is_some_and(|s| seal.verify(s.authenticator(), &m)),
                // What a device answers plainly to a signed request it could not check (a `Stop` it
                // carries out all the same).
                (Some(_), None) => {
                    matches!(
                        reply,
                        Response::Error(WireError::Unauthenticated(_) | WireError::BadFrame)
                    ) || (stop && reply == Response::Ok)
                }
            };
            if genuine {
                return Ok(Some(reply));
            }
            // A forgery, or a reply to another host's request: not ours.
            self.stray += 1;
        }
    }

    /// Sends `req` and returns the device's reply, retrying with the same packet on silence. A refusal
    /// (`Response::Error`) becomes [`LinkError::Refused`]. A device that answers `Busy{retry_ms}` (it is
    /// about to erase flash and cannot listen) gets the request again, under a new tag, after `retry_ms`,
    /// for at most [`BUSY_FOR_AT_MOST`]; then the `Busy` refusal is returned.
    pub fn request(&mut self, req: &Request) -> Result<Response, LinkError> {
        let started = Instant::now();
        loop {
            match self.request_once(req) {
                Err(LinkError::Refused {
                    error: WireError::Busy { retry_ms },
                    ..
                }) if started.elapsed() < BUSY_FOR_AT_MOST => {
                    std::thread::sleep(Duration::from_millis(retry_ms.into()));
                }
                other => return other,
            }
        }
    }

    /// One exchange: a new tag (and counter), resent as it is on silence; once more above the device's
    /// mark after a sealed `Replayed`.
    fn request_once(&mut self, req: &Request) -> Result<Response, LinkError> {
        let heard_before = self.heard();
        let mut resynced = false;
        'fresh: loop {
            let tag = self.take_tag();
            let out = self.build(tag, req)?;
            for _ in 0..self.cfg.tries {
                self.transport.send(&out.packet)?;
                let stop = matches!(req, Request::Stop);
                match self.await_reply(tag, out.mac, stop, self.cfg.timeout)? {
                    Some(Response::Error(WireError::Replayed { mark }))
                        if out.mac.is_some() && !resynced =>
                    {
                        resynced = true;
                        if let Some(signer) = self.signer.as_mut() {
                            if let Err(e) = signer.skip_past(mark) {
                                return Err(self.signing_error(e));
                            }
                        }
                        continue 'fresh;
                    }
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
            return Err(LinkError::Silent {
                link: self.describe(),
                what: short(req),
                tries: self.cfg.tries,
                timeout: self.cfg.timeout,
                heard: self.heard() - heard_before,
            });
        }
    }

    /// Everything that arrived and was not a reply: stray packets and the transport's damaged frames.
    fn heard(&self) -> u64 {
        self.stray + self.transport.dropped()
    }

    pub(crate) fn expect_ok(&mut self, req: &Request) -> Result<(), LinkError> {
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
    ///
    /// The table is sealed first ([`marionette_protocol::table::seal`]): its sequence becomes the active
    /// table's + 1 (asked with `TableStatus`; 1 on an empty device), its tag the device key's (the signer's;
    /// zeros without one). Returns what the device now holds.
    pub fn upload(&mut self, kind: TableKind, table: &[u8]) -> Result<Uploaded, LinkError> {
        let active = self.table_status(kind)?.active;
        let sequence = active.map_or(1, |a| a.sequence.wrapping_add(1).max(1));
        self.upload_as(kind, table, sequence, false)
    }

    /// `table` sealed as this client seals it: with `sequence` and the signer's tag.
    fn sealed(&self, kind: TableKind, table: &[u8], sequence: u32) -> Result<Vec<u8>, LinkError> {
        let mut sealed = table.to_vec();
        let auth = self.signer().map(|s| s.authenticator().clone());
        marionette_protocol::table::seal(&mut sealed, sequence, auth.as_ref()).map_err(
            |source| LinkError::BadTable {
                link: self.describe(),
                kind,
                source,
            },
        )?;
        Ok(sealed)
    }

    /// True when the device's active table of `kind` is `table` (as this client would have sealed it at the
    /// active sequence): an upload would change nothing.
    pub fn holds(&mut self, kind: TableKind, table: &[u8]) -> Result<bool, LinkError> {
        let Some(active) = self.table_status(kind)?.active else {
            return Ok(false);
        };
        let sealed = self.sealed(kind, table, active.sequence)?;
        Ok(
            active.len as usize == sealed.len()
                && active.crc == marionette_protocol::crc32(&sealed),
        )
    }

    /// Uploads a table sealed with `sequence` and activates it; with `rollback` the device takes a sequence
    /// lower than its active table's (`TableActivateRollback`), without it refuses one (`RolledBack`).
    pub fn upload_as(
        &mut self,
        kind: TableKind,
        table: &[u8],
        sequence: u32,
        rollback: bool,
    ) -> Result<Uploaded, LinkError> {
        let max = match kind {
            TableKind::Models => self.capacities().max_model_table,
            TableKind::Motor => self.capacities().max_motor_table,
        } as usize;
        if table.len() > max {
            return Err(LinkError::TableTooLarge {
                link: self.describe(),
                kind,
                len: table.len(),
                max,
            });
        }
        let sealed = self.sealed(kind, table, sequence)?;
        let mut reqs = marionette_protocol::table::table_chunks(kind, &sealed);
        reqs.pop().expect("table_chunks ends with an activate");
        for r in &reqs {
            self.expect_ok(r)?;
        }
        self.expect_ok(&Request::TableVerify(kind))?;
        let activate = if rollback {
            Request::TableActivateRollback(kind)
        } else {
            Request::TableActivate(kind)
        };
        self.expect_ok(&activate)?;
        Ok(Uploaded {
            sequence,
            len: sealed.len() as u32,
            crc: marionette_protocol::crc32(&sealed),
        })
    }

    /// Starts streaming a demonstration of `dim`-D frames; the device sends its best guess so far after
    /// every `report_every` frames (0: none), which [`Client::demo_frame`] returns.
    pub fn demo_begin(&mut self, dim: usize, report_every: u16) -> Result<(), LinkError> {
        if dim == 0 || dim > self.capacities().max_dim as usize {
            return Err(LinkError::FrameShape {
                link: self.describe(),
                dim,
                max: self.capacities().max_dim,
            });
        }
        self.expect_ok(&Request::DemoBegin(DemoBegin {
            dim: dim as u8,
            report_every,
        }))
    }

    /// Sends one frame of the demonstration being streamed. Frames get no reply but a due guess: with
    /// `guess_due` (the caller counts frames against its `report_every`) it waits one timeout for it and
    /// returns it, or `None` when it did not come (a lost frame shows in [`Client::demo_end`]'s count).
    pub fn demo_frame(
        &mut self,
        values: &[f32],
        guess_due: bool,
    ) -> Result<Option<BestGuess>, LinkError> {
        let values = heapless::Vec::from_slice(values).map_err(|_| LinkError::FrameShape {
            link: self.describe(),
            dim: values.len(),
            max: self.capacities().max_dim,
        })?;
        let frame = Request::Frame(FeatureFrame { values });
        let tag = self.take_tag();
        let out = self.build(tag, &frame)?;
        self.transport.send(&out.packet)?;
        if !guess_due {
            return Ok(None);
        }
        match self.await_reply(tag, out.mac, false, self.cfg.timeout)? {
            Some(Response::Guess(g)) => Ok(Some(g)),
            Some(Response::Error(error)) => Err(LinkError::Refused {
                link: self.describe(),
                what: "Frame".into(),
                error,
            }),
            Some(other) => Err(self.unexpected("Frame", &other)),
            None => Ok(None),
        }
    }

    /// Ends the demonstration being streamed: the device's ranking of every loaded model (check its frame
    /// count against the frames sent: frames get no reply, so a lost one shows only there).
    pub fn demo_end(&mut self) -> Result<Ranking, LinkError> {
        match self.request(&Request::DemoEnd)? {
            Response::Ranking(r) => Ok(r),
            other => Err(self.unexpected("DemoEnd", &other)),
        }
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
            return Err(LinkError::FrameShape {
                link: self.describe(),
                dim,
                max: self.capacities().max_dim,
            });
        }
        for _ in 0..self.cfg.tries {
            self.demo_begin(dim, 0)?;
            for f in frames {
                self.demo_frame(f, false)?;
            }
            match self.demo_end()? {
                r if r.frames as usize == frames.len() => return Ok(r),
                _ => continue,
            }
        }
        Err(LinkError::Silent {
            link: self.describe(),
            what: "a whole demonstration's frames".into(),
            tries: self.cfg.tries,
            timeout: self.cfg.timeout,
            heard: 0,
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

    /// Keeps the device's watchdog fed during playback (a device with a key counts only signed requests).
    pub fn keep_alive(&mut self) -> Result<(), LinkError> {
        self.request(&Request::Hello(marionette_protocol::message::Hello {
            protocol_version: PROTOCOL_VERSION,
        }))
        .map(|_| ())
    }

    /// The timeouts and retries in use.
    pub fn config(&self) -> ClientConfig {
        self.cfg
    }

    /// Changes the timeouts and retries from the next command on (a test that expects silence waits less).
    pub fn set_config(&mut self, cfg: ClientConfig) {
        self.cfg = cfg;
    }

    /// The transport back.
    pub fn into_transport(self) -> T {
        self.transport
    }

    /// The transport, e.g. to inject faults in tests.
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }
}
