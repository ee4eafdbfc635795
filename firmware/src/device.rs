//! The dispatcher: turns packets into replies, drives the scorer, the player and the storage.
//!
//! Never panics on any input: every request is checked against the device's state and capacities, and
//! refused with a [`WireError`] that leaves everything stored as it was.

use marionette_protocol::auth::{Key, MAC_LEN};
use marionette_protocol::frame::{decode_body, encode_packet, FrameError};
use marionette_protocol::signed::{encode_sealed_response, open_request, Signature};
use marionette_protocol::{
    Capacities, ClockSource, DeviceInfo, Header, HelloReply, Request, Response, StorageKind,
    TableKind, TableStatus, WireError, MAX_PACKET, PROTOCOL_VERSION,
};

use crate::gate::{Check, Gate, Sender};
use crate::hal::{Clock, Flash, Pwm};
use crate::keystore::{KeyState, COUNTER_LEASE};
use crate::player::{InvalidPlayerConfig, Player, PlayerConfig};
use crate::reply_cache::ReplyCache;
use crate::scorer::Scorer;
use crate::scratch::{Scratch, ScratchSpace, ONCE_CONCEPT};
use crate::storage::{Admission, LayoutError, Storage, StorageLayout};
use crate::{BestGuess, CHANNELS, FIRMWARE_VERSION, MAX_DIM, MAX_MODELS, MAX_PROGRAMS, MAX_STATES};
use marionette_protocol::once::ProgramError;

#[derive(Debug, Clone, Copy)]
struct Demo {
    dim: u8,
    report_every: u16,
    /// Who began it: a signed host's demonstration is fed and ended only by signed requests.
    owner: Sender,
}

/// Why a device does not boot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum BootError {
    /// The slot layout does not fit the flash.
    Layout(LayoutError),
    /// The servo limits contradict themselves.
    Player(InvalidPlayerConfig),
}

impl core::fmt::Display for BootError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Layout(e) => e.fmt(f),
            Self::Player(e) => e.fmt(f),
        }
    }
}

/// The controller: storage, scorer and player over the board's peripherals.
pub struct Device<F: Flash, P: Pwm, C: Clock, S: ScratchSpace = Scratch> {
    storage: Storage<F>,
    scorer: Scorer,
    player: Player,
    pwm: P,
    clock: C,
    demo: Option<Demo>,
    last_rx_us: u64,
    info: DeviceInfo,
    gate: Gate,
    /// The last unsigned request's reply, and the last signed one's: a stranger's traffic never pushes
    /// the signed host's reply out before its retry comes.
    open_replies: ReplyCache,
    signed_replies: ReplyCache,
    /// The program played once from RAM, and whether the player plays it (rather than the motor table's).
    scratch: S,
    playing_once: bool,
}

fn plain(tag: u8, reply: &Response, out: &mut [u8]) -> Option<usize> {
    encode_packet(Header::response(tag), reply, out).ok()
}

impl<F: Flash, P: Pwm, C: Clock> Device<F, P, C> {
    /// Boots: mounts the table slots (newest valid wins) and puts the servos at rest. The program played
    /// once lives in the device itself.
    pub fn new(
        flash: F,
        pwm: P,
        clock: C,
        layout: StorageLayout,
        player: PlayerConfig,
    ) -> Result<Self, BootError> {
        Self::with_scratch(flash, pwm, clock, layout, player, Scratch::new())
    }
}

impl<F: Flash, P: Pwm, C: Clock, S: ScratchSpace> Device<F, P, C, S> {
    /// As [`Device::new`], with the program played once kept in `scratch` (a board's own memory).
    pub fn with_scratch(
        flash: F,
        pwm: P,
        clock: C,
        layout: StorageLayout,
        player: PlayerConfig,
        scratch: S,
    ) -> Result<Self, BootError> {
        let player = Player::new(player).map_err(BootError::Player)?;
        let storage = Storage::mount(flash, layout).map_err(BootError::Layout)?;
        let keys = storage.keys.state();
        let gate = Gate::new(keys.key.as_ref(), keys.lease_end);
        let mut device = Self {
            storage,
            scorer: Scorer::new(),
            player,
            pwm,
            clock,
            demo: None,
            last_rx_us: 0,
            info: DeviceInfo {
                board: heapless::String::try_from("unnamed board").unwrap_or_default(),
                core_hz: 0,
                clock: ClockSource::Host,
                storage: StorageKind::File,
                can: false,
                provisioning: false,
            },
            gate,
            open_replies: ReplyCache::new(),
            signed_replies: ReplyCache::new(),
            scratch,
            playing_once: false,
        };
        device.last_rx_us = device.clock.now_us();
        device.tick();
        Ok(device)
    }

    /// What the device can hold (deterministic: part of the hello reply).
    pub fn capacities(&self) -> Capacities {
        Capacities {
            max_models: MAX_MODELS as u16,
            max_states: MAX_STATES as u8,
            max_dim: MAX_DIM as u8,
            channels: CHANNELS as u8,
            max_programs: MAX_PROGRAMS as u16,
            max_model_table: self.storage.models.capacity(),
            max_motor_table: self.storage.motor.capacity(),
            max_packet: MAX_PACKET as u16,
        }
    }

    /// The reply to a hello.
    pub fn hello_reply(&self) -> HelloReply {
        HelloReply {
            protocol_version: PROTOCOL_VERSION,
            firmware_version: FIRMWARE_VERSION,
            capacities: self.capacities(),
        }
    }

    /// What the firmware runs on, as [`Request::DeviceInfo`] reports it. A board sets its own with
    /// [`Device::set_info`]; until then it says `unnamed board`, host clock, file storage.
    pub fn info(&self) -> &DeviceInfo {
        &self.info
    }

    /// Sets what [`Device::info`] reports (the board, its clock and storage as it found them at boot).
    pub fn set_info(&mut self, info: DeviceInfo) {
        self.info = info;
    }

    /// Enters or leaves the provisioning state: a board calls it at boot when a person holds its
    /// provisioning input (`hil-sim --provisioning`). In that state a key is taken (`SetKey`, which ends
    /// the state) and unsigned changes are carried out; outside it only signed changes are, so a device
    /// without a key takes none.
    pub fn set_provisioning(&mut self, on: bool) {
        self.gate.set_provisioning(on);
    }

    /// The authentication state: key, provisioning state, counter mark.
    pub fn gate(&self) -> &Gate {
        &self.gate
    }

    /// The storage (tables, flash).
    pub fn storage(&self) -> &Storage<F> {
        &self.storage
    }

    /// The storage, for fault injection.
    pub fn storage_mut(&mut self) -> &mut Storage<F> {
        &mut self.storage
    }

    /// The player.
    pub fn player(&self) -> &Player {
        &self.player
    }

    /// The scorer.
    pub fn scorer(&self) -> &Scorer {
        &self.scorer
    }

    /// The PWM outputs.
    pub fn pwm(&self) -> &P {
        &self.pwm
    }

    /// The clock.
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// The clock, to advance an emulated one.
    pub fn clock_mut(&mut self) -> &mut C {
        &mut self.clock
    }

    /// Shuts down, giving the peripherals back (a reboot mounts the flash again).
    pub fn into_parts(self) -> (F, P, C) {
        (self.storage.into_flash(), self.pwm, self.clock)
    }

    /// True when a [`WireError::Busy`] reply promised a flash erase: the board runs
    /// [`Device::erase_step`] once that reply has left (the erase stalls the chip, see
    /// [`Flash::erase_stall_ms`]).
    pub fn erase_due(&self) -> bool {
        self.storage.models.erase_due() || self.storage.motor.erase_due()
    }

    /// Runs the promised erase (one sector). A failure is reported to the next `TableBegin` as
    /// [`WireError::Flash`].
    pub fn erase_step(&mut self) {
        for kind in [TableKind::Models, TableKind::Motor] {
            let (slots, flash) = self.storage.slots_mut(kind);
            let _ = slots.erase_step(flash);
        }
        // The host was told to wait: its silence is not a lost link.
        self.last_rx_us = self.clock.now_us();
    }

    /// Runs the player; call it at least every 20 ms.
    pub fn tick(&mut self) {
        let now = self.clock.now_us();
        let program = match self.player.state() {
            crate::PlayerState::Playing { .. } if self.playing_once => {
                self.scratch.space().and_then(Scratch::program)
            }
            crate::PlayerState::Playing { concept_id, .. } => {
                self.storage.motor_table().and_then(|t| t.find(concept_id))
            }
            _ => None,
        };
        self.player
            .tick(program, now, self.last_rx_us, &mut self.pwm);
    }

    /// Handles one packet (header + body + CRC, no COBS); writes the reply packet into `out` and returns its
    /// length, or `None` when there is no reply (a streamed frame, or unrecognisable noise).
    pub fn handle_packet(&mut self, packet: &[u8], out: &mut [u8]) -> Option<usize> {
        let tag = packet.get(3).copied().unwrap_or(0);
        let incoming = match open_request(packet) {
            Ok(incoming) => incoming,
            Err(FrameError::Version { got, .. }) => {
                let e = WireError::VersionMismatch {
                    device: PROTOCOL_VERSION,
                    host: got as u16,
                };
                return plain(tag, &Response::Error(e), out);
            }
            Err(FrameError::TooShort { .. } | FrameError::Cobs) => return None,
            Err(_) => return plain(tag, &Response::Error(WireError::BadFrame), out),
        };
        let request = decode_body::<Request>(incoming.body).ok();
        // A checked packet ends in its CRC: with the tag it identifies a retry.
        let n = packet.len();
        let crc = u32::from_le_bytes([packet[n - 4], packet[n - 3], packet[n - 2], packet[n - 1]]);
        let key = (incoming.tag, crc);
        match (incoming.signature, request) {
            (None, Some(request)) => self.handle_unsigned(key, request, out),
            (None, None) => plain(tag, &Response::Error(WireError::BadFrame), out),
            // The signature first: a bad one is reported as such even when the body is garbled too.
            (Some(signature), request) => self.handle_signed(key, &signature, request, out),
        }
    }

    fn handle_unsigned(
        &mut self,
        key: (u8, u32),
        request: Request,
        out: &mut [u8],
    ) -> Option<usize> {
        let tag = key.0;
        // Streamed frames get no reply and are never retried one by one (the host checks the ranking's
        // frame count); identical consecutive frames under one tag are normal.
        if matches!(request, Request::Frame(_)) {
            self.open_replies.key = None;
            let r = self.run(request, Sender::Anyone)?;
            return plain(tag, &r, out);
        }
        if let Some(len) = self.open_replies.hit(key, out) {
            if self.gate.feeds_watchdog(Sender::Anyone) {
                self.last_rx_us = self.clock.now_us();
            }
            return len;
        }
        let len = self
            .run(request, Sender::Anyone)
            .and_then(|r| plain(tag, &r, out));
        self.open_replies.store(key, len, out);
        len
    }

    fn handle_signed(
        &mut self,
        key: (u8, u32),
        signature: &Signature<'_>,
        request: Option<Request>,
        out: &mut [u8],
    ) -> Option<usize> {
        let tag = key.0;
        let check = self.gate.check(signature);
        if let Check::Refused(why) = check {
            // Stop is carried out whatever its signature; nothing else is, and the refusal is plain
            // (there is no key, or not this one, to seal it with).
            if matches!(request, Some(Request::Stop)) {
                self.player.stop();
                return plain(tag, &Response::Ok, out);
            }
            return plain(tag, &Response::Error(WireError::Unauthenticated(why)), out);
        }
        let Some(request) = request else {
            return plain(tag, &Response::Error(WireError::BadFrame), out);
        };
        match check {
            Check::Refused(_) => None,
            Check::Replayed { mark } => {
                if let Some(len) = self.signed_replies.hit(key, out) {
                    return len;
                }
                let reply = if matches!(request, Request::Stop) {
                    self.player.stop();
                    Response::Ok
                } else {
                    Response::Error(WireError::Replayed { mark })
                };
                self.sealed(tag, &signature.tag, &reply, out)
            }
            Check::Fresh => {
                let is_frame = matches!(request, Request::Frame(_));
                let reply = match self.lease(signature.counter) {
                    Ok(()) => {
                        self.gate.accept(signature.counter);
                        self.run(request, Sender::Owner)
                    }
                    Err(e) => {
                        if matches!(request, Request::Stop) {
                            self.player.stop();
                        }
                        Some(Response::Error(e))
                    }
                };
                let len = reply.and_then(|r| self.sealed(tag, &signature.tag, &r, out));
                if is_frame {
                    self.signed_replies.key = None;
                } else {
                    self.signed_replies.store(key, len, out);
                }
                len
            }
        }
    }

    /// Makes sure the stored lease covers `counter` before it is accepted, so that after a reboot no
    /// counter up to it is accepted again.
    fn lease(&mut self, counter: u64) -> Result<(), WireError> {
        let (keys, flash) = self.storage.keys_mut();
        if counter <= keys.state().lease_end {
            return Ok(());
        }
        let state = KeyState {
            key: keys.state().key.clone(),
            lease_end: counter.saturating_add(COUNTER_LEASE),
        };
        keys.write(flash, state).map_err(|_| WireError::Flash)
    }

    fn sealed(
        &self,
        tag: u8,
        request_tag: &[u8; MAC_LEN],
        reply: &Response,
        out: &mut [u8],
    ) -> Option<usize> {
        let auth = self.gate.authenticator()?;
        encode_sealed_response(tag, reply, request_tag, auth, out).ok()
    }

    /// Handles one request from anyone (unsigned); `None` when it gets no reply.
    pub fn handle(&mut self, request: Request) -> Option<Response> {
        self.run(request, Sender::Anyone)
    }

    /// Carries out a request from `sender` if the gate lets it through; `None` when it gets no reply.
    /// Requests the gate counts as the host's feed the player's watchdog (during playback a signed host
    /// sends one at least every 500 ms; a `Hello` will do).
    fn run(&mut self, request: Request, sender: Sender) -> Option<Response> {
        if self.gate.feeds_watchdog(sender) {
            self.last_rx_us = self.clock.now_us();
        }
        let owned_demo = self.demo.is_some_and(|d| d.owner == Sender::Owner);
        let result = self
            .gate
            .permit(&request, sender, owned_demo)
            .and_then(|()| self.dispatch(request, sender));
        Some(match result {
            Ok(Some(r)) => r,
            Ok(None) => return None,
            Err(e) => Response::Error(e),
        })
    }

    fn dispatch(
        &mut self,
        request: Request,
        sender: Sender,
    ) -> Result<Option<Response>, WireError> {
        let now = self.clock.now_us();
        let reply = match request {
            Request::Hello(h) if h.protocol_version != PROTOCOL_VERSION => {
                return Err(WireError::VersionMismatch {
                    device: PROTOCOL_VERSION,
                    host: h.protocol_version,
                })
            }
            Request::Hello(_) => Response::Hello(self.hello_reply()),
            Request::TableStatus(kind) => Response::TableStatus(TableStatus {
                kind,
                active: self.slots(kind).status(),
            }),
            Request::TableBegin(b) => {
                // An erase that stalls the chip must not stop the servo frames of a program.
                let may_stall = self.player.state() == crate::PlayerState::Idle;
                let (slots, flash) = self.storage.slots_mut(b.kind);
                slots.begin(flash, b.len, b.crc, may_stall)?;
                Response::Received { next_offset: 0 }
            }
            Request::TableChunk(c) => {
                let (slots, flash) = self.storage.slots_mut(c.kind);
                Response::Received {
                    next_offset: slots.chunk(flash, c.offset, &c.data)?,
                }
            }
            Request::TableVerify(kind) => {
                self.slots(kind).verify(self.storage.flash())?;
                Response::Ok
            }
            Request::TableActivate(kind) | Request::TableActivateRollback(kind) => {
                let admission = Admission {
                    auth: self.gate.authenticator(),
                    rollback: matches!(request, Request::TableActivateRollback(_)),
                };
                let (slots, flash) = self.storage.slots_mut(kind);
                slots.activate(flash, admission)?;
                // The old table's bytes are no longer what is active: end what used them.
                match kind {
                    TableKind::Models => self.demo = None,
                    TableKind::Motor => self.player.stop(),
                }
                Response::Ok
            }
            Request::DemoBegin(d) => {
                let table = self
                    .storage
                    .model_table()
                    .ok_or(WireError::NoTable(TableKind::Models))?;
                if let Some(dim) = table.dim().filter(|&dim| dim != d.dim as usize) {
                    return Err(WireError::DimMismatch {
                        expected: dim as u8,
                        got: d.dim,
                    });
                }
                if d.dim == 0 || d.dim as usize > MAX_DIM {
                    return Err(WireError::DimMismatch {
                        expected: MAX_DIM as u8,
                        got: d.dim,
                    });
                }
                self.scorer.begin(&table);
                self.demo = Some(Demo {
                    dim: d.dim,
                    report_every: d.report_every,
                    owner: sender,
                });
                Response::Ok
            }
            Request::Frame(f) => {
                let demo = self.demo.ok_or(WireError::Unexpected)?;
                if f.values.len() != demo.dim as usize {
                    return Err(WireError::DimMismatch {
                        expected: demo.dim,
                        got: f.values.len() as u8,
                    });
                }
                if f.values.iter().any(|v| !v.is_finite()) {
                    return Err(WireError::NonFinite);
                }
                let table = self
                    .storage
                    .model_table()
                    .ok_or(WireError::NoTable(TableKind::Models))?;
                self.scorer.push(&table, &f.values);
                let due = demo.report_every > 0
                    && self
                        .scorer
                        .frames()
                        .is_multiple_of(demo.report_every as u32);
                match due.then(|| self.scorer.best(&table)).flatten() {
                    Some((score, decision, name)) => {
                        let mut n = heapless::String::new();
                        let _ = n.push_str(name);
                        Response::Guess(BestGuess {
                            frames: self.scorer.frames(),
                            score,
                            name: n,
                            recognized: decision.recognized,
                            margin: decision.margin,
                        })
                    }
                    None => return Ok(None),
                }
            }
            Request::DemoEnd => {
                self.demo.take().ok_or(WireError::Unexpected)?;
                let table = self
                    .storage
                    .model_table()
                    .ok_or(WireError::NoTable(TableKind::Models))?;
                Response::Ranking(self.scorer.ranking(&table))
            }
            Request::Play(p) => {
                let table = self
                    .storage
                    .motor_table()
                    .ok_or(WireError::NoTable(TableKind::Motor))?;
                table
                    .find(p.concept_id)
                    .ok_or(WireError::UnknownConcept(p.concept_id))?;
                self.playing_once = false;
                self.player.play(p.concept_id, now);
                Response::Ok
            }
            Request::PlayOnce(piece) => {
                piece.check().map_err(WireError::Program)?;
                // A new program overwrites the buffer the player may be reading: that one stops first.
                if piece.first == 0 && self.playing_once {
                    self.player.stop();
                }
                let scratch = self.scratch.space_mut();
                let scratch = scratch.ok_or(WireError::Program(ProgramError::NoRoom))?;
                let received = scratch.take(&piece).map_err(WireError::Program)?;
                if !scratch.complete() {
                    return Ok(Some(Response::Received {
                        next_offset: received.into(),
                    }));
                }
                self.playing_once = true;
                self.player.play(ONCE_CONCEPT, now);
                Response::Ok
            }
            Request::Stop => {
                self.player.stop();
                Response::Ok
            }
            Request::DeviceInfo => Response::DeviceInfo(self.info.clone()),
            Request::SetKey(k) => {
                let key = Key::from_bytes(k.key);
                // The mark only grows, across keys too: what was recorded before stays refused.
                let lease_end = self.gate.mark().max(self.storage.keys.state().lease_end);
                let (keys, flash) = self.storage.keys_mut();
                let state = KeyState {
                    key: Some(key.clone()),
                    lease_end,
                };
                keys.write(flash, state).map_err(|_| WireError::Flash)?;
                self.gate.provisioned(&key);
                Response::Ok
            }
        };
        Ok(Some(reply))
    }

    fn slots(&self, kind: TableKind) -> &crate::storage::TableSlots {
        match kind {
            TableKind::Models => &self.storage.models,
            TableKind::Motor => &self.storage.motor,
        }
    }
}
