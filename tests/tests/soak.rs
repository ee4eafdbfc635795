//! The link soak: a signed host pushes model and motor tables, plays and recalls through `hil-sim` with
//! byte faults in both directions of the serial line (a flipped bit and a dropped byte each at 1e-3 per
//! byte) and power cuts at random flash writes, for a bounded time (`MARIONETTE_SOAK_SECS`, 90 s by
//! default; seed `MARIONETTE_SOAK_SEED`, 1). After every step it checks that the active tables are ones the
//! host pushed whole (the last one pushed, or the one before when the push did not finish), that no reply
//! was wrong (statuses as expected, the same ranking for the same table and demonstration every time), and,
//! at the end, that the servos never left their limits or their slew rate. It prints what it did, the
//! faults hil-sim injected, and the three counts that must be zero.

use std::collections::HashMap;
use std::ffi::OsString;
use std::path::Path;
use std::time::{Duration, Instant};

use marionette_link::hil_sim::POWER_CUT;
use marionette_link::signer::write_new_key;
use marionette_link::{Client, ClientConfig, HilSim, LinkError, SerialTransport, Signer};
use marionette_protocol::table::{example_model_table, motor_table, seal, ProgramSpec};
use marionette_protocol::*;
use marionette_tests::{chain, start_hil_sim};
use serialport::TTYPort;

type SerialClient = Client<SerialTransport<TTYPort>>;

/// splitmix64, seeded: the same seed gives the same operations and power cuts.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The identity of a table as the device reports it.
fn id(table: &[u8]) -> (u32, u32) {
    (table.len() as u32, crc32(table))
}

/// Motor tables whose pulses go past the player's limits (1000..2000 µs) on purpose: the device clamps.
fn motor_tables() -> Vec<Vec<u8>> {
    (0..3u16)
        .map(|v| {
            let kf: Vec<[u16; 8]> = (0..5u16)
                .map(|k| core::array::from_fn(|c| 600 + (k * 400 + c as u16 * 50 + v * 100) % 1900))
                .collect();
            motor_table(&[ProgramSpec {
                concept_id: 1,
                timing: marionette_protocol::table::Timing::from_rate_hz(4),
                keyframes: &kf,
            }])
            .unwrap()
        })
        .collect()
}

#[derive(Default)]
struct Tally {
    pushes: [u64; 2],
    plays: u64,
    recalls: u64,
    silent: u64,
    sessions: u64,
    power_cuts: u64,
    corrupt_activations: u64,
    wrong_replies: Vec<String>,
}

/// What the host knows of one table kind: the tables that may be active (one, or after unfinished pushes
/// the pushed ones and the one before; `None` is no table).
#[derive(Clone, Debug, PartialEq)]
struct Expect(Vec<Option<(u32, u32)>>);

impl Expect {
    fn allows(&self, active: Option<(u32, u32)>) -> bool {
        self.0.contains(&active)
    }

    /// The active table when it is known for sure.
    fn known(&self) -> Option<Option<(u32, u32)>> {
        (self.0.len() == 1).then(|| self.0[0])
    }
}

fn connect(sim: &HilSim, key: &Path) -> Result<SerialClient, LinkError> {
    let port = SerialTransport::open(&sim.serial().display().to_string())?;
    let config = ClientConfig {
        timeout: Duration::from_millis(150),
        tries: 30,
    };
    let signer = Signer::from_key_file(key).expect("the key file");
    Client::connect_signed(port, config, signer)
}

/// The tables the host pushes, and the key it seals them with.
struct Known<'a> {
    tables: [&'a [Vec<u8>]; 2],
    auth: auth::Authenticator,
}

/// The active table of `kind` as the identity of the pushed table it is (the host sealed it with a sequence
/// of its choosing and the key's tag), or its own `(len, crc)` when it is none of them.
fn active(
    c: &mut SerialClient,
    kind: TableKind,
    known: &Known<'_>,
) -> Result<Option<(u32, u32)>, LinkError> {
    let Some(a) = c.table_status(kind)?.active else {
        return Ok(None);
    };
    let i = usize::from(kind == TableKind::Motor);
    let pushed = known.tables[i].iter().find(|t| {
        let mut sealed = t.to_vec();
        seal(&mut sealed, a.sequence, Some(&known.auth)).is_ok() && id(&sealed) == (a.len, a.crc)
    });
    Ok(Some(pushed.map_or((a.len, a.crc), |t| id(t))))
}

/// Checks the statuses against what the host expects; settles an unfinished push by what the device says.
fn check_tables(
    c: &mut SerialClient,
    expect: &mut [Expect; 2],
    t: &mut Tally,
    known: &Known<'_>,
) -> Result<(), LinkError> {
    for (i, kind) in [TableKind::Models, TableKind::Motor]
        .into_iter()
        .enumerate()
    {
        let a = active(c, kind, known)?;
        if expect[i].allows(a) {
            expect[i] = Expect(vec![a]);
        } else {
            t.corrupt_activations += 1;
            t.wrong_replies
                .push(format!("{kind:?} active {a:?}, expected {:?}", expect[i]));
        }
    }
    Ok(())
}

#[test]
fn soak_pushes_plays_and_recalls_through_faults_and_power_cuts() {
    let budget = Duration::from_secs(env_or("MARIONETTE_SOAK_SECS", 90));
    let seed = env_or("MARIONETTE_SOAK_SEED", 1);
    let mut rng = Rng(seed);
    let dir = tempfile::tempdir().unwrap();
    let (flash, pwm_log, report) = (
        dir.path().join("flash.bin"),
        dir.path().join("pwm.log"),
        dir.path().join("faults.txt"),
    );
    let key = dir.path().join("device.key");
    let device_key = write_new_key(&key).unwrap();
    let models: Vec<Vec<u8>> = [(2, 3, 0.0), (3, 3, 0.7), (2, 4, -0.4)]
        .iter()
        .map(|&(m, s, shift)| example_model_table(m, s, shift))
        .collect();
    let motors = motor_tables();
    let known = Known {
        tables: [&models, &motors],
        auth: auth::Authenticator::new(&device_key),
    };
    let demo: Vec<Vec<f32>> = (0..12)
        .map(|k| vec![0.1 * k as f32, -0.05 * k as f32])
        .collect();

    // Provisioning, on a clean line: the owner gives the device its key.
    let sim = start_hil_sim(&[
        OsString::from("--provisioning"),
        "--flash".into(),
        flash.clone().into(),
    ]);
    let port = SerialTransport::open(&sim.serial().display().to_string()).unwrap();
    let mut owner = Client::connect(port, ClientConfig::default()).unwrap();
    owner.provision(&device_key).unwrap();
    drop(owner);
    sim.terminate().unwrap();

    let mut t = Tally::default();
    let mut expect = [Expect(vec![None]), Expect(vec![None])];
    let mut rankings: HashMap<(u32, u32), Ranking> = HashMap::new();
    let start = Instant::now();
    while start.elapsed() < budget {
        t.sessions += 1;
        let cut = 3 + rng.below(150);
        let args: Vec<OsString> = vec![
            "--flash".into(),
            flash.clone().into(),
            "--pwm-log".into(),
            pwm_log.clone().into(),
            "--fault-report".into(),
            report.clone().into(),
            "--flip-prob".into(),
            "0.001".into(),
            "--drop-prob".into(),
            "0.001".into(),
            "--fault-seed".into(),
            rng.next().to_string().into(),
            "--power-cut-after".into(),
            cut.to_string().into(),
        ];
        let sim = start_hil_sim(&args);
        let mut c = match connect(&sim, &key) {
            Ok(c) => c,
            Err(e) => panic!("session {}: {}", t.sessions, chain(&e)),
        };
        // The last session's unfinished push (cut by the power) settles to one of its two tables.
        if let Err(e) = check_tables(&mut c, &mut expect, &mut t, &known) {
            panic!("status after boot: {}", chain(&e));
        }
        while start.elapsed() < budget {
            let result = match rng.below(4) {
                0 | 1 => {
                    let k = rng.below(2) as usize;
                    let (kind, table) = if k == 0 {
                        (TableKind::Models, &models[rng.below(3) as usize])
                    } else {
                        (TableKind::Motor, &motors[rng.below(3) as usize])
                    };
                    t.pushes[k] += 1;
                    // Until the push is acknowledged, the new table or what was there before.
                    expect[k].0.push(Some(id(table)));
                    c.upload(kind, table).map(|_| {
                        expect[k] = Expect(vec![Some(id(table))]);
                    })
                }
                2 => {
                    t.plays += 1;
                    let played = c.play(1);
                    match (&played, expect[1].known()) {
                        (Ok(()), Some(None)) => t
                            .wrong_replies
                            .push("Play answered Ok with no motor table".into()),
                        (Err(LinkError::Refused { error, .. }), Some(Some(_))) => {
                            t.wrong_replies.push(format!("Play refused: {error}"))
                        }
                        _ => {}
                    }
                    played
                        .or_else(|e| match e {
                            LinkError::Refused { .. } => Ok(()),
                            e => Err(e),
                        })
                        .and_then(|()| {
                            for _ in 0..3 {
                                std::thread::sleep(Duration::from_millis(100));
                                c.keep_alive()?;
                            }
                            c.stop()
                        })
                }
                _ => {
                    t.recalls += 1;
                    match c.score(&demo) {
                        Ok(r) => {
                            if let Some(Some(table)) = expect[0].known() {
                                let first = rankings.entry(table).or_insert_with(|| r.clone());
                                if *first != r {
                                    t.wrong_replies.push(format!(
                                        "ranking for {table:?} changed: {r:?} after {first:?}"
                                    ));
                                }
                            }
                            Ok(())
                        }
                        // No model table yet.
                        Err(LinkError::Refused {
                            error: WireError::NoTable(TableKind::Models),
                            ..
                        }) if expect[0].allows(None) => Ok(()),
                        Err(e) => Err(e),
                    }
                }
            };
            let result = result.and_then(|()| check_tables(&mut c, &mut expect, &mut t, &known));
            match result {
                Ok(()) => {}
                Err(_) if sim.wait_for_line(POWER_CUT, Duration::from_millis(200)) => {
                    t.power_cuts += 1;
                    break;
                }
                Err(LinkError::Silent { .. }) => t.silent += 1,
                Err(e) => t.wrong_replies.push(chain(&e)),
            }
        }
        drop(c);
        sim.terminate().unwrap();
    }

    let (violations, frames) = servo_violations(&pwm_log);
    let faults = std::fs::read_to_string(&report).unwrap_or_default();
    let (mut sums, mut sessions) = ([0u64; 8], 0);
    for line in faults.lines() {
        sessions += 1;
        let numbers = line
            .split_whitespace()
            .filter_map(|w| w.split_once('=').and_then(|(_, v)| v.parse::<u64>().ok()));
        for (s, n) in sums.iter_mut().zip(numbers) {
            *s += n;
        }
    }
    println!(
        "soak (seed {seed}, {:.0} s): {} sessions, {} power cuts; {} model pushes, {} motor pushes, {} plays, \
         {} recalls, {} commands silent through every retry",
        start.elapsed().as_secs_f64(),
        t.sessions,
        t.power_cuts,
        t.pushes[0],
        t.pushes[1],
        t.plays,
        t.recalls,
        t.silent
    );
    println!(
        "faults injected ({sessions} sessions): to the device {} bytes, {} dropped, {} flipped; to the host \
         {} bytes, {} dropped, {} flipped",
        sums[0], sums[1], sums[2], sums[4], sums[5], sums[6]
    );
    println!(
        "corrupt activations: {}, wrong replies: {}, servo limit or slew violations: {} (in {frames} PWM changes)",
        t.corrupt_activations,
        t.wrong_replies.len(),
        violations.len()
    );
    assert_eq!(t.corrupt_activations, 0, "{:?}", t.wrong_replies);
    assert!(t.wrong_replies.is_empty(), "{:#?}", t.wrong_replies);
    assert!(violations.is_empty(), "{violations:#?}");
    assert!(
        t.power_cuts > 0 && sums[2] > 0 && sums[6] > 0,
        "the soak injected no faults"
    );
    assert!(t.pushes[0] + t.pushes[1] > 0 && t.plays > 0 && t.recalls > 0);
}

/// PWM changes outside the player's limits (1000..=2000 µs) or steeper than its slew (20 µs per 20 ms
/// servo frame), within each boot (the device's clock starts again at each boot); and how many changes
/// there were.
fn servo_violations(log: &Path) -> (Vec<String>, usize) {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let mut last: [Option<(u64, u16)>; 8] = [None; 8];
    let (mut bad, mut n, mut prev_t) = (Vec::new(), 0, 0u64);
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<u64> = line
            .split_whitespace()
            .filter_map(|w| w.parse().ok())
            .collect();
        let [t, ch, us] = f[..] else {
            continue;
        };
        n += 1;
        if t < prev_t {
            last = [None; 8];
        }
        prev_t = t;
        let (ch, us) = (ch as usize % 8, us as u16);
        if !(1000..=2000).contains(&us) {
            bad.push(format!("{line}: outside 1000..=2000 µs"));
        }
        if let Some((t0, u0)) = last[ch] {
            let frames = (t.saturating_sub(t0)).div_ceil(20_000).max(1);
            if (us as i64 - u0 as i64).unsigned_abs() > 20 * frames {
                bad.push(format!(
                    "{line}: more than 20 µs per frame after {u0} at {t0}"
                ));
            }
        }
        last[ch] = Some((t, us));
    }
    (bad, n)
}
