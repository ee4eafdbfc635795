//! Authentication on the device: provisioning, signed changes, replays, the signed host's demonstration,
//! the watchdog, and the key store under power cuts.

mod common;

use common::{table_of, Hmm, RecordingPwm, Rng, TestClock};
use marionette_firmware::fake_flash::FakeNor;
use marionette_firmware::keystore::{KeyState, KeyStore, COUNTER_LEASE};
use marionette_firmware::{Device, PlayerConfig, PlayerState, StorageLayout};
use marionette_protocol::auth::{Authenticator, Key, MAC_LEN};
use marionette_protocol::frame::{decode_body, encode_packet};
use marionette_protocol::signed::{encode_signed_request, open_response};
use marionette_protocol::table::{motor_table, seal, table_chunks, ProgramSpec};
use marionette_protocol::*;

type Dev<'a> = Device<FakeNor<'a>, RecordingPwm, TestClock>;

const LAYOUT: StorageLayout = StorageLayout::packed(64 * 1024, 8 * 1024).with_keys(4096);
const KEY: [u8; 32] = [0x5A; 32];

fn boot(mem: &mut [u8]) -> Dev<'_> {
    Device::new(
        FakeNor::new(mem, 4096),
        RecordingPwm::default(),
        TestClock::default(),
        LAYOUT,
        PlayerConfig::DEFAULT,
    )
    .unwrap()
}

/// A device provisioned with `KEY` (booted in the provisioning state, given the key).
fn provisioned(mem: &mut [u8]) -> Dev<'_> {
    let mut dev = boot(mem);
    dev.set_provisioning(true);
    let r = plain(&mut dev, 1, &Request::SetKey(SetKey { key: KEY }));
    assert_eq!(r, Some(Response::Ok));
    assert!(!dev.gate().provisioning() && dev.gate().has_key());
    dev
}

fn plain(dev: &mut Dev<'_>, tag: u8, req: &Request) -> Option<Response> {
    let mut p = [0u8; MAX_PACKET];
    let n = encode_packet(Header::request(tag), req, &mut p).unwrap();
    let mut out = [0u8; MAX_PACKET];
    let len = dev.handle_packet(&p[..n], &mut out)?;
    let reply = open_response(&out[..len]).unwrap();
    assert!(
        reply.seal.is_none(),
        "an unsigned request gets a plain reply"
    );
    Some(decode_body(reply.body).unwrap())
}

/// A host holding a key and a counter.
struct Host {
    auth: Authenticator,
    counter: u64,
    tag: u8,
}

impl Host {
    fn new(key: [u8; 32], counter: u64) -> Self {
        Self {
            auth: Authenticator::new(&Key::from_bytes(key)),
            counter,
            tag: 1,
        }
    }

    /// The next signed packet for `req`, with its tag.
    fn sign(&mut self, req: &Request) -> (Vec<u8>, [u8; MAC_LEN]) {
        self.counter += 1;
        self.tag = self.tag % 255 + 1;
        let mut p = vec![0u8; MAX_PACKET];
        let (n, mac) =
            encode_signed_request(self.tag, req, self.counter, &self.auth, &mut p).unwrap();
        p.truncate(n);
        (p, mac)
    }

    /// Sends a packet; returns the reply and whether its seal verified (`None` when unsealed).
    fn send(
        &self,
        dev: &mut Dev<'_>,
        packet: &[u8],
        mac: &[u8; MAC_LEN],
    ) -> Option<(Response, Option<bool>)> {
        let mut out = [0u8; MAX_PACKET];
        let len = dev.handle_packet(packet, &mut out)?;
        let reply = open_response(&out[..len]).unwrap();
        let sealed = reply.seal.map(|s| s.verify(&self.auth, mac));
        Some((decode_body(reply.body).unwrap(), sealed))
    }

    /// Signs and sends; asserts the reply is sealed by the device's key.
    fn request(&mut self, dev: &mut Dev<'_>, req: &Request) -> Option<Response> {
        let (p, mac) = self.sign(req);
        let (r, sealed) = self.send(dev, &p, &mac)?;
        assert_eq!(sealed, Some(true), "{req:?} -> {r:?} is sealed");
        Some(r)
    }
}

/// `table` with the tag of `KEY`, as the device's owner sends it.
fn owned(mut table: Vec<u8>) -> Vec<u8> {
    seal(
        &mut table,
        1,
        Some(&Authenticator::new(&Key::from_bytes(KEY))),
    )
    .unwrap();
    table
}

fn motor() -> Vec<u8> {
    let kf = [[1200u16; 8], [1800; 8]];
    owned(
        motor_table(&[ProgramSpec {
            concept_id: 2,
            timing: marionette_protocol::table::Timing::from_rate_hz(2),
            keyframes: &kf,
        }])
        .unwrap(),
    )
}

fn models() -> Vec<u8> {
    let mut rng = Rng(5);
    let hmms: Vec<Hmm> = (0..3).map(|_| Hmm::random(&mut rng, 3, 2, false)).collect();
    owned(table_of(&hmms))
}

const UNAUTH_MISSING: Option<Response> = Some(Response::Error(WireError::Unauthenticated(
    AuthError::Missing,
)));

#[test]
fn a_key_is_taken_only_in_the_provisioning_state_and_survives_a_reboot() {
    let mut mem = vec![0xFF; LAYOUT.end()];
    let mut dev = boot(&mut mem);
    let set = Request::SetKey(SetKey { key: KEY });
    assert_eq!(
        plain(&mut dev, 1, &set),
        Some(Response::Error(WireError::Unauthenticated(
            AuthError::NotProvisioning
        )))
    );
    assert!(!dev.gate().has_key());
    drop(dev);
    let mut dev = provisioned(&mut mem);
    // The state ended with the key: a second key is refused until a person holds the input again.
    assert_eq!(
        plain(&mut dev, 2, &Request::SetKey(SetKey { key: [1; 32] })),
        Some(Response::Error(WireError::Unauthenticated(
            AuthError::NotProvisioning
        )))
    );
    drop(dev);
    let mut dev = boot(&mut mem);
    assert!(dev.gate().has_key(), "the key is in flash");
    let mut host = Host::new(KEY, 10);
    assert_eq!(host.request(&mut dev, &Request::Stop), Some(Response::Ok));
}

#[test]
fn a_device_without_a_key_takes_changes_only_in_the_provisioning_state() {
    let mut mem = vec![0xFF; LAYOUT.end()];
    let mut dev = boot(&mut mem);
    let no_key = Some(Response::Error(WireError::Unauthenticated(
        AuthError::NoKey,
    )));
    let chunks = table_chunks(TableKind::Motor, &motor());
    assert_eq!(plain(&mut dev, 1, &chunks[0]), no_key);
    assert_eq!(
        plain(&mut dev, 2, &Request::TableActivate(TableKind::Motor)),
        no_key
    );
    assert_eq!(
        plain(&mut dev, 3, &Request::Play(Play { concept_id: 1 })),
        no_key
    );
    let status = plain(&mut dev, 4, &Request::TableStatus(TableKind::Motor));
    assert!(
        matches!(
            status,
            Some(Response::TableStatus(TableStatus { active: None, .. }))
        ),
        "{status:?}"
    );
    // Open requests stay open; a signed one cannot be checked.
    assert_eq!(plain(&mut dev, 5, &Request::Stop), Some(Response::Ok));
    let host = Host::new(KEY, 10);
    let (p, mac) = Host::new(KEY, 10).sign(&Request::Play(Play { concept_id: 1 }));
    assert_eq!(
        host.send(&mut dev, &p, &mac),
        Some((
            Response::Error(WireError::Unauthenticated(AuthError::NoKey)),
            None
        )),
        "refused plainly: there is no key to seal with"
    );

    // The same device booted with its provisioning input held takes them unsigned.
    drop(dev);
    let mut dev = boot(&mut mem);
    dev.set_provisioning(true);
    // Begin, chunks, activate.
    for (i, r) in chunks.iter().enumerate() {
        let reply = plain(&mut dev, 10 + i as u8, r);
        assert!(!matches!(reply, Some(Response::Error(_))), "{reply:?}");
    }
    let status = plain(&mut dev, 2, &Request::TableStatus(TableKind::Motor));
    assert!(
        matches!(
            status,
            Some(Response::TableStatus(TableStatus {
                active: Some(_),
                ..
            }))
        ),
        "{status:?}"
    );
}

#[test]
fn unsigned_forged_and_other_key_changes_are_refused_and_change_nothing() {
    let mut mem = vec![0xFF; LAYOUT.end()];
    let mut dev = provisioned(&mut mem);
    let mut host = Host::new(KEY, 100);
    for r in table_chunks(TableKind::Motor, &motor()) {
        assert!(
            !matches!(host.request(&mut dev, &r), Some(Response::Error(_))),
            "{r:?}"
        );
    }
    let active = dev.storage().motor.status();
    assert!(active.is_some());

    // Unsigned: every change is refused; hello, status and stop stay open.
    let begin = Request::TableBegin(TableBegin {
        kind: TableKind::Motor,
        len: 100,
        crc: 0,
    });
    assert_eq!(plain(&mut dev, 9, &begin), UNAUTH_MISSING);
    assert_eq!(
        plain(&mut dev, 10, &Request::Play(Play { concept_id: 2 })),
        UNAUTH_MISSING
    );
    assert_eq!(
        plain(&mut dev, 11, &Request::TableActivate(TableKind::Motor)),
        UNAUTH_MISSING
    );
    assert!(matches!(
        plain(&mut dev, 12, &Request::TableStatus(TableKind::Motor)),
        Some(Response::TableStatus(_))
    ));
    assert!(matches!(
        plain(
            &mut dev,
            13,
            &Request::Hello(Hello {
                protocol_version: PROTOCOL_VERSION
            })
        ),
        Some(Response::Hello(_))
    ));

    // Signed with another key, or altered after signing: refused, plain, saying so.
    let mut stranger = Host::new([0x11; 32], 1 << 40);
    let (p, mac) = stranger.sign(&Request::Play(Play { concept_id: 2 }));
    let bad_tag = Some((
        Response::Error(WireError::Unauthenticated(AuthError::BadTag)),
        None,
    ));
    assert_eq!(stranger.send(&mut dev, &p, &mac), bad_tag);
    let (mut p, mac) = host.sign(&Request::Play(Play { concept_id: 2 }));
    p[5] ^= 1; // concept 2 -> 3, CRC made to match
    let n = p.len() - 4;
    let crc = crc32(&p[..n]).to_le_bytes();
    p[n..].copy_from_slice(&crc);
    assert_eq!(host.send(&mut dev, &p, &mac), bad_tag);

    assert_eq!(
        dev.storage().motor.status(),
        active,
        "the active table is as it was"
    );
    assert_eq!(dev.player().state(), PlayerState::Idle, "no servo moved");
    assert_eq!(dev.player().pulses(), [1500; 8]);
}

#[test]
fn a_replay_is_refused_a_retry_is_answered_from_the_cache_and_stop_always_works() {
    let mut mem = vec![0xFF; LAYOUT.end()];
    let mut dev = provisioned(&mut mem);
    let mut host = Host::new(KEY, 1_000);
    for r in table_chunks(TableKind::Motor, &motor()) {
        host.request(&mut dev, &r);
    }
    let (play, play_mac) = host.sign(&Request::Play(Play { concept_id: 2 }));
    assert_eq!(
        host.send(&mut dev, &play, &play_mac),
        Some((Response::Ok, Some(true)))
    );
    // The reply was lost: the very same packet again is answered from the cache, the same bytes.
    let mut first = [0u8; MAX_PACKET];
    let mut again = [0u8; MAX_PACKET];
    let (stop, stop_mac) = host.sign(&Request::Stop);
    let n1 = dev.handle_packet(&stop, &mut first).unwrap();
    // A stranger's unsigned traffic in between does not push the signed reply out of the cache.
    plain(&mut dev, 77, &Request::TableStatus(TableKind::Motor));
    let n2 = dev.handle_packet(&stop, &mut again).unwrap();
    assert_eq!(first[..n1], again[..n2]);
    let reply = open_response(&again[..n2]).unwrap();
    assert!(reply.seal.unwrap().verify(&host.auth, &stop_mac));

    // The recorded Play, sent later by anyone: refused as replayed (sealed), nothing moves.
    host.request(&mut dev, &Request::TableStatus(TableKind::Motor));
    let mark = host.counter;
    assert_eq!(
        host.send(&mut dev, &play, &play_mac),
        Some((Response::Error(WireError::Replayed { mark }), Some(true)))
    );
    assert_eq!(dev.player().state(), PlayerState::Idle);

    // Stop works unsigned, and with a bad or replayed signature.
    host.request(&mut dev, &Request::Play(Play { concept_id: 2 }));
    assert_eq!(plain(&mut dev, 50, &Request::Stop), Some(Response::Ok));
    assert_eq!(dev.player().state(), PlayerState::Idle);
    host.request(&mut dev, &Request::Play(Play { concept_id: 2 }));
    let mut stranger = Host::new([3; 32], 5);
    let (p, mac) = stranger.sign(&Request::Stop);
    assert_eq!(
        stranger.send(&mut dev, &p, &mac).map(|r| r.0),
        Some(Response::Ok)
    );
    assert_eq!(dev.player().state(), PlayerState::Idle);
}

#[test]
fn the_counter_survives_a_reboot_and_is_written_once_per_lease() {
    let mut mem = vec![0xFF; LAYOUT.end()];
    let dev = provisioned(&mut mem);
    drop(dev);
    let mut dev = boot(&mut mem);
    let mut host = Host::new(KEY, 5_000);
    let (recorded, mac) = host.sign(&Request::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
    }));
    assert!(matches!(
        host.send(&mut dev, &recorded, &mac),
        Some((Response::Hello(_), Some(true)))
    ));
    let writes = dev.storage().flash().writes();
    for _ in 0..3 * COUNTER_LEASE {
        host.request(&mut dev, &Request::TableStatus(TableKind::Models));
    }
    // One key record per lease of counters (and no erase: a region holds 64 records).
    let records = dev.storage().flash().writes() - writes;
    assert!(
        (1..=3).contains(&records),
        "{records} flash writes for {} requests",
        3 * COUNTER_LEASE
    );
    drop(dev);

    // After the reboot the mark is the stored lease end: the recorded hello is refused; the host's
    // counter is below it too, and continues above the mark the refusal names.
    let mut dev = boot(&mut mem);
    let mark = dev.gate().mark();
    assert!(
        mark >= host.counter,
        "mark {mark} below the last accepted {}",
        host.counter
    );
    assert_eq!(
        host.send(&mut dev, &recorded, &mac),
        Some((Response::Error(WireError::Replayed { mark }), Some(true)))
    );
    // Stop is carried out even with a stale counter.
    assert_eq!(host.request(&mut dev, &Request::Stop), Some(Response::Ok));
    let status = Request::TableStatus(TableKind::Models);
    assert_eq!(
        host.request(&mut dev, &status),
        Some(Response::Error(WireError::Replayed { mark }))
    );
    host.counter = mark;
    assert!(matches!(
        host.request(&mut dev, &status),
        Some(Response::TableStatus(_))
    ));
}

#[test]
fn a_stranger_cannot_reset_feed_or_end_the_signed_hosts_demonstration() {
    let mut mem = vec![0xFF; LAYOUT.end()];
    let mut dev = provisioned(&mut mem);
    let mut host = Host::new(KEY, 1);
    for r in table_chunks(TableKind::Models, &models()) {
        host.request(&mut dev, &r);
    }
    let begin = Request::DemoBegin(DemoBegin {
        dim: 2,
        report_every: 0,
    });
    let frame = Request::Frame(FeatureFrame {
        values: heapless::Vec::from_slice(&[0.5, -0.5]).unwrap(),
    });
    // Scoring is open while no signed demonstration runs.
    assert_eq!(plain(&mut dev, 3, &begin), Some(Response::Ok));
    assert_eq!(plain(&mut dev, 4, &frame), None);
    assert!(matches!(
        plain(&mut dev, 5, &Request::DemoEnd),
        Some(Response::Ranking(_))
    ));

    assert_eq!(host.request(&mut dev, &begin), Some(Response::Ok));
    assert_eq!(host.request(&mut dev, &frame), None);
    assert_eq!(plain(&mut dev, 6, &begin), UNAUTH_MISSING);
    assert_eq!(plain(&mut dev, 7, &frame), UNAUTH_MISSING);
    assert_eq!(plain(&mut dev, 8, &Request::DemoEnd), UNAUTH_MISSING);
    assert_eq!(host.request(&mut dev, &frame), None);
    match host.request(&mut dev, &Request::DemoEnd) {
        Some(Response::Ranking(r)) => assert_eq!(r.frames, 2, "only the host's frames were scored"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn only_the_signed_host_keeps_a_program_in_motion() {
    let mut mem = vec![0xFF; LAYOUT.end()];
    let mut dev = provisioned(&mut mem);
    let mut host = Host::new(KEY, 1);
    // An 8-second program: still playing after the 2 seconds below.
    let kf: Vec<[u16; 8]> = (0..9).map(|k| [1200 + 50 * k as u16; 8]).collect();
    let long = motor_table(&[ProgramSpec {
        concept_id: 2,
        timing: marionette_protocol::table::Timing::from_rate_hz(1),
        keyframes: &kf,
    }])
    .unwrap();
    for r in table_chunks(TableKind::Motor, &owned(long)) {
        host.request(&mut dev, &r);
    }
    let hello = Request::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
    });
    host.request(&mut dev, &Request::Play(Play { concept_id: 2 }));
    // A stranger says hello every 100 ms, and repeats the host's last packet: the watchdog still fires.
    let (p, mac) = host.sign(&hello);
    host.send(&mut dev, &p, &mac);
    for k in 0..100 {
        dev.clock().advance(20_000);
        if k % 5 == 0 {
            plain(&mut dev, 20, &hello);
            host.send(&mut dev, &p, &mac);
        }
        dev.tick();
    }
    assert!(
        matches!(
            dev.player().state(),
            PlayerState::Resting | PlayerState::Idle
        ),
        "{:?}",
        dev.player().state()
    );
    // The host's own signed hellos keep it playing.
    assert_eq!(
        host.request(&mut dev, &Request::Play(Play { concept_id: 2 })),
        Some(Response::Ok)
    );
    for k in 0..100 {
        dev.clock().advance(20_000);
        if k % 10 == 0 {
            host.request(&mut dev, &hello);
        }
        dev.tick();
    }
    assert!(matches!(dev.player().state(), PlayerState::Playing { .. }));
}

#[test]
fn a_power_cut_at_any_key_store_write_leaves_the_old_state_or_the_new() {
    let layout = LAYOUT;
    let states: Vec<KeyState> = (0..70u64)
        .map(|i| KeyState {
            key: Some(Key::from_bytes([i as u8; 32])),
            lease_end: 1000 * i,
        })
        .collect();
    // 70 records: the first region (64 places) fills and the second is erased and started.
    for cut in 0..75 {
        let mut mem = vec![0xFF; layout.end()];
        let mut flash = FakeNor::new(&mut mem, 4096);
        let mut store = KeyStore::mount(layout.keys, &flash);
        flash.cut_power_after(cut);
        let mut done = 0;
        for s in &states {
            if store.write(&mut flash, s.clone()).is_err() {
                break;
            }
            done += 1;
        }
        flash.restore_power();
        let after = KeyStore::mount(layout.keys, &flash);
        let old = if done == 0 {
            KeyState {
                key: None,
                lease_end: 0,
            }
        } else {
            states[done - 1].clone()
        };
        let new = states.get(done).cloned();
        assert!(
            *after.state() == old || Some(after.state().clone()) == new,
            "cut at write {cut}: {:?}",
            after.state().lease_end
        );
        // And it goes on writing from there.
        let mut after = after;
        let next = KeyState {
            key: None,
            lease_end: 999_999,
        };
        after.write(&mut flash, next.clone()).unwrap();
        assert_eq!(*KeyStore::mount(layout.keys, &flash).state(), next);
    }
}

#[test]
fn a_layout_without_a_key_store_cannot_be_provisioned() {
    let layout = StorageLayout::packed(64 * 1024, 8 * 1024);
    let mut mem = vec![0xFF; layout.end()];
    let mut dev = Device::new(
        FakeNor::new(&mut mem, 4096),
        RecordingPwm::default(),
        TestClock::default(),
        layout,
        PlayerConfig::DEFAULT,
    )
    .unwrap();
    dev.set_provisioning(true);
    assert_eq!(
        plain(&mut dev, 1, &Request::SetKey(SetKey { key: KEY })),
        Some(Response::Error(WireError::Flash))
    );
    assert!(!dev.gate().has_key());
}
