//! Authentication against the `hil-sim` binary, over serial and over CAN, through the host's client: the
//! owner provisions the device and works as before; unsigned, forged, other-key and replayed changes are
//! refused with their reason and leave the active tables and the servos as they were; `Stop` works for
//! anyone; a rolled-back or another device's table is refused.

use std::ffi::OsStr;
use std::path::Path;
use std::time::Duration;

use marionette_link::signer::write_new_key;
use marionette_link::{
    AnyTransport, Client, ClientConfig, HilSim, LinkError, SerialTransport, Signer, SlcanTransport,
    Transport,
};
use marionette_protocol::auth::{Authenticator, Key};
use marionette_protocol::can::CanIds;
use marionette_protocol::frame::decode_body;
use marionette_protocol::signed::{encode_signed_request, open_response};
use marionette_protocol::table::{example_model_table, motor_table, ProgramSpec};
use marionette_protocol::*;
use marionette_tests::{chain, start_hil_sim};

type AnyClient = Client<AnyTransport>;

fn transport(sim: &HilSim, can: bool) -> AnyTransport {
    if can {
        AnyTransport::Slcan(
            SlcanTransport::open(&sim.can().display().to_string(), CanIds::default()).unwrap(),
        )
    } else {
        AnyTransport::Serial(SerialTransport::open(&sim.serial().display().to_string()).unwrap())
    }
}

fn config() -> ClientConfig {
    ClientConfig {
        timeout: Duration::from_millis(500),
        tries: 3,
    }
}

fn motor() -> Vec<u8> {
    let kf: Vec<[u16; 8]> = (0..6).map(|k| [1300 + 60 * k as u16; 8]).collect();
    motor_table(&[ProgramSpec {
        concept_id: 1,
        timing: marionette_protocol::table::Timing::from_rate_hz(1),
        keyframes: &kf,
    }])
    .unwrap()
}

/// The error a refused request got.
fn refusal(r: Result<impl std::fmt::Debug, LinkError>) -> WireError {
    match r {
        Err(LinkError::Refused { error, .. }) => error,
        other => panic!("expected a refusal, got {other:?}"),
    }
}

/// Pulse-width changes in hil-sim's PWM log (lines after the `#` header).
fn pwm_changes(log: &Path) -> usize {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .count()
}

fn statuses(c: &mut AnyClient) -> [Option<ActiveTable>; 2] {
    [TableKind::Models, TableKind::Motor].map(|k| c.table_status(k).unwrap().active)
}

fn owner_and_strangers(can: bool) {
    let dir = tempfile::tempdir().unwrap();
    let key_path = dir.path().join("device.key");
    let key = write_new_key(&key_path).unwrap();
    let pwm_log = dir.path().join("pwm.log");
    let args = [
        OsStr::new("--provisioning"),
        OsStr::new("--pwm-log"),
        pwm_log.as_os_str(),
    ];
    let sim = start_hil_sim(&args);

    // The owner provisions, then signs everything.
    let mut owner = Client::connect(transport(&sim, can), config()).unwrap();
    owner.provision(&key).unwrap();
    owner.set_signer(Some(Signer::from_key_file(&key_path).unwrap()));
    owner
        .upload(TableKind::Models, &example_model_table(3, 4, 0.0))
        .unwrap();
    owner.upload(TableKind::Motor, &motor()).unwrap();
    let before = statuses(&mut owner);
    let ranking = owner.score(&[vec![0.1, 0.2], vec![0.3, -0.1]]).unwrap();
    assert_eq!(ranking.frames, 2);
    // Provisioning ended with the key: a second key is refused.
    assert_eq!(
        refusal(owner.provision(&Key::from_bytes([9; 32]))),
        WireError::Unauthenticated(AuthError::NotProvisioning)
    );
    drop(owner);

    // A stranger without the key: every change refused, saying why; hello, status, scoring and stop open.
    let mut stranger = Client::connect(transport(&sim, can), config()).unwrap();
    let missing = WireError::Unauthenticated(AuthError::Missing);
    assert_eq!(
        refusal(stranger.upload(TableKind::Motor, &motor())),
        missing
    );
    assert_eq!(refusal(stranger.play(1)), missing);
    assert_eq!(
        refusal(stranger.request(&Request::TableActivate(TableKind::Models))),
        missing
    );
    assert_eq!(statuses(&mut stranger), before);
    stranger.stop().unwrap();
    // Forged: signed with another key.
    stranger.set_signer(Some(Signer::in_memory(&Key::from_bytes([0x33; 32]))));
    assert_eq!(
        refusal(stranger.play(1)),
        WireError::Unauthenticated(AuthError::BadTag)
    );
    stranger.stop().unwrap();
    drop(stranger);

    // Replayed: a request the owner's key signed, sent again after the device accepted a later one.
    let auth = Authenticator::new(&key);
    let mut raw = transport(&sim, can);
    let counter = u64::MAX / 4;
    let exchange = |raw: &mut AnyTransport, tag: u8, counter: u64, req: &Request| {
        let mut p = [0u8; MAX_PACKET];
        let (n, mac) = encode_signed_request(tag, req, counter, &auth, &mut p).unwrap();
        raw.send(&p[..n]).unwrap();
        loop {
            let reply = raw.recv(Duration::from_secs(2)).unwrap().expect("a reply");
            let r = open_response(&reply).unwrap();
            if r.tag == tag {
                assert!(r.seal.unwrap().verify(&auth, &mac), "the reply is sealed");
                return (p[..n].to_vec(), decode_body::<Response>(r.body).unwrap());
            }
        }
    };
    let status = Request::TableStatus(TableKind::Motor);
    let (recorded, first) = exchange(
        &mut raw,
        10,
        counter,
        &Request::Play(Play { concept_id: 1 }),
    );
    assert_eq!(first, Response::Ok);
    exchange(&mut raw, 11, counter + 1, &Request::Stop);
    exchange(&mut raw, 12, counter + 2, &status);
    raw.send(&recorded).unwrap();
    let reply = raw.recv(Duration::from_secs(2)).unwrap().expect("a reply");
    let r = open_response(&reply).unwrap();
    assert_eq!(
        decode_body::<Response>(r.body).unwrap(),
        Response::Error(WireError::Replayed { mark: counter + 2 })
    );
    // The replayed Play did not start: nothing moves while the host is silent (the log is written every
    // 50 ms: let what the accepted Play and Stop did reach it first).
    std::thread::sleep(Duration::from_millis(300));
    let moved = pwm_changes(&pwm_log);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(
        pwm_changes(&pwm_log),
        moved,
        "a replayed Play moved the servos"
    );
    drop(raw);

    // The owner's client works on, moving its counter past the mark the raw sender left.
    let mut owner = Client::connect_signed(
        transport(&sim, can),
        config(),
        Signer::from_key_file(&key_path).unwrap(),
    )
    .unwrap_or_else(|e| panic!("{}", chain(&e)));
    assert_eq!(
        statuses(&mut owner),
        before,
        "the active tables are as they were"
    );
    owner.play(1).unwrap();
    owner.keep_alive().unwrap();
    owner.stop().unwrap();
}

#[test]
fn over_serial_only_the_owner_changes_the_device() {
    owner_and_strangers(false);
}

#[test]
fn over_can_only_the_owner_changes_the_device() {
    owner_and_strangers(true);
}

/// The Python signer (tests/python/signed_client.py, written from the protocol README alone) against a
/// device the host's client provisioned: accepted, and its forgeries refused.
fn python_signer(can: bool) {
    marionette_tests::require_python_modules();
    let dir = tempfile::tempdir().unwrap();
    let key_path = dir.path().join("device.key");
    let key = write_new_key(&key_path).unwrap();
    let sim = start_hil_sim(&[OsStr::new("--provisioning")]);
    let mut owner = Client::connect(transport(&sim, can), config()).unwrap();
    owner.provision(&key).unwrap();
    drop(owner);
    let port = if can { sim.can() } else { sim.serial() };
    let mut args = vec![port.as_os_str(), OsStr::new("--key"), key_path.as_os_str()];
    if can {
        args.push(OsStr::new("--can"));
    }
    let out = marionette_tests::run_python("signed_client.py", &args, Duration::from_secs(60));
    let text = format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "signed_client.py failed:\n{text}");
    assert!(text.contains("all checks passed"), "{text}");
    assert_eq!(sim.terminate().unwrap().code(), Some(0));
}

#[test]
fn python_signer_over_serial() {
    python_signer(false);
}

#[test]
fn python_signer_over_can() {
    python_signer(true);
}

/// Rollback and copied tables, over serial: a table whose sequence is below the active one's is refused
/// (`RolledBack`, naming both) unless sent with the owner's signed `TableActivateRollback`, and a table
/// sealed with another device's key is refused (`TableTag`); each refusal leaves the active table as it was.
#[test]
fn a_rolled_back_or_foreign_table_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let key_path = dir.path().join("device.key");
    let key = write_new_key(&key_path).unwrap();
    let sim = start_hil_sim(&[OsStr::new("--provisioning")]);
    let mut owner = Client::connect(transport(&sim, false), config()).unwrap();
    owner.provision(&key).unwrap();
    owner.set_signer(Some(Signer::from_key_file(&key_path).unwrap()));
    let active = |c: &mut AnyClient| c.table_status(TableKind::Models).unwrap().active.unwrap();
    let old = example_model_table(3, 4, 0.0);
    let new = example_model_table(2, 3, 5.0);
    let first = owner.upload(TableKind::Models, &old).unwrap();
    let second = owner.upload(TableKind::Models, &new).unwrap();
    assert_eq!((first.sequence, second.sequence), (1, 2));
    let now = active(&mut owner);
    assert_eq!((now.sequence, now.crc), (2, second.crc));

    // The old table at its old sequence: refused, naming both sequences.
    assert_eq!(
        refusal(owner.upload_as(TableKind::Models, &old, 1, false)),
        WireError::RolledBack {
            active: 2,
            offered: 1
        }
    );
    assert_eq!(active(&mut owner), now);
    // Nobody else may ask for the rollback (the serial port takes one client at a time).
    drop(owner);
    let mut stranger = Client::connect(transport(&sim, false), config()).unwrap();
    assert_eq!(
        refusal(stranger.request(&Request::TableActivateRollback(TableKind::Models))),
        WireError::Unauthenticated(AuthError::Missing)
    );
    drop(stranger);
    let mut owner = Client::connect_signed(
        transport(&sim, false),
        config(),
        Signer::from_key_file(&key_path).unwrap(),
    )
    .unwrap_or_else(|e| panic!("{}", chain(&e)));
    assert_eq!(active(&mut owner), now);
    // The owner's explicit rollback takes it: the very table of the first upload is active again.
    let back = owner
        .upload_as(TableKind::Models, &old, 1, true)
        .unwrap_or_else(|e| panic!("{}", chain(&e)));
    assert_eq!(back.crc, first.crc);
    let now = active(&mut owner);
    assert_eq!((now.sequence, now.crc), (1, first.crc));

    // A table sealed with another device's key (copied from it), uploaded through the owner's signed
    // requests: whole and valid, but not this device's.
    let mut foreign = new.clone();
    let other = Authenticator::new(&Key::from_bytes([0x44; 32]));
    marionette_protocol::table::seal(&mut foreign, 5, Some(&other)).unwrap();
    let mut reqs = marionette_protocol::table::table_chunks(TableKind::Models, &foreign);
    let activate = reqs.pop().expect("table_chunks ends with an activate");
    for r in &reqs {
        owner.request(r).unwrap_or_else(|e| panic!("{}", chain(&e)));
    }
    assert_eq!(
        owner
            .request(&Request::TableVerify(TableKind::Models))
            .unwrap(),
        Response::Ok
    );
    assert_eq!(
        refusal(owner.request(&activate)),
        WireError::TableTag(TableKind::Models)
    );
    assert_eq!(active(&mut owner), now);
    // The same table sealed by the owner is taken.
    let sealed = owner.upload(TableKind::Models, &new).unwrap();
    assert_eq!(active(&mut owner).sequence, sealed.sequence);
    assert_eq!(sealed.sequence, 2);
    drop(owner);
    assert_eq!(sim.terminate().unwrap().code(), Some(0));
}
