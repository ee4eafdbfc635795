//! The host's f64 scores against the firmware's f32 streaming scorer, fed the learner's models through the
//! protocol's table, and the link client driving the real firmware dispatcher over an
//! in-memory transport.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::path::Path;
use std::rc::Rc;
use std::time::Duration;

use marionette_firmware::fake_flash::FakeNor;
use marionette_firmware::{Clock, Device, PlayerConfig, Pwm, StorageLayout};
use marionette_host::data::{self, Demo, FeatureConfig};
use marionette_host::hmm::Topology;
use marionette_host::learner::{Learner, LearnerConfig, OracleTeacher};
use marionette_host::tables::model_table_for;
use marionette_link::{Client, ClientConfig, LinkError, Transport};
use marionette_protocol::message::{Capacities, TableKind};
use marionette_protocol::table::ModelTable;

fn demos() -> Vec<Demo> {
    data::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/relational.jsonl"))
        .unwrap()
}

/// A memory learned from every other demo (prototypes and exemplars of all six concepts), with the
/// learner's models of `topology` (its default is left-to-right).
fn learned(topology: Topology) -> (Learner, Vec<Demo>) {
    let all = demos();
    let feats = FeatureConfig::default();
    let mut config = LearnerConfig::default();
    config.hmm.topology = topology;
    let mut l = Learner::new(config, 3);
    let mut t = OracleTeacher::new();
    let (train, test): (Vec<_>, Vec<_>) =
        all.into_iter().enumerate().partition(|(i, _)| i % 2 == 0);
    for (_, d) in &train {
        t.present(&d.concept);
        l.observe(&feats.extract(d), &mut t).unwrap();
    }
    (l, test.into_iter().map(|(_, d)| d).collect())
}

fn f32_frames(x: &marionette_host::hmm::Sequence) -> Vec<f32> {
    x.as_slice().iter().map(|&v| v as f32).collect()
}

#[test]
fn firmware_f32_scores_agree_with_the_host_and_rank_alike() {
    agree_and_rank_alike(LearnerConfig::default().hmm.topology);
}

#[test]
fn firmware_f32_scores_of_ergodic_models_agree_with_the_host_and_rank_alike() {
    agree_and_rank_alike(Topology::Ergodic);
}

fn agree_and_rank_alike(topology: Topology) {
    let (l, test) = learned(topology);
    let table = model_table_for(&l.memory, &Capacities::DEFAULT_DEVICE).unwrap();
    assert!(table.left_out.is_empty());
    let parsed = ModelTable::parse(&table.bytes).unwrap();
    assert_eq!(parsed.len(), l.memory.models.len());
    let feats = FeatureConfig::default();
    let mut worst: f64 = 0.0;
    for d in &test {
        let x = feats.extract(d);
        let frames = f32_frames(&x);
        let mut host: Vec<(f64, u16)> = Vec::new();
        let mut dev: Vec<(f64, u16)> = Vec::new();
        for view in parsed.models() {
            let m = l.memory.model(view.id as u32).unwrap();
            let h = m.hmm.log_likelihood(&x);
            let f = marionette_firmware::score_sequence(&view, &frames) as f64;
            let tol = (1e-3 * h.abs()).max(1e-2);
            assert!(
                (h - f).abs() <= tol,
                "demo {} model {}: host {h}, firmware {f}",
                d.id,
                view.id
            );
            worst = worst.max((h - f).abs() / h.abs().max(1.0));
            host.push((h, view.id));
            dev.push((f, view.id));
        }
        let order = |v: &mut Vec<(f64, u16)>| {
            v.sort_by(|a, b| b.0.total_cmp(&a.0));
            v.iter().map(|p| p.1).collect::<Vec<_>>()
        };
        let (ho, fo) = (order(&mut host), order(&mut dev));
        // Same ranking, except between models whose host scores are within the tolerance of each other.
        for (k, (a, b)) in ho.iter().zip(&fo).enumerate() {
            if a != b {
                let (ha, hb) = (host[k].0, host.iter().find(|p| p.1 == *b).unwrap().0);
                assert!(
                    (ha - hb).abs() <= (1e-3 * ha.abs()).max(1e-2),
                    "demo {}: rank {k} host {a}, firmware {b}",
                    d.id
                );
            }
        }
        assert_eq!(ho[0], fo[0], "demo {}: best model differs", d.id);
    }
    eprintln!(
        "{topology:?}: worst relative difference {worst:e} over {} demos",
        test.len()
    );
}

/// The firmware's dispatcher in memory, with a transport that can lose replies.
struct InMemory {
    device: Device<FakeNor<'static>, NullPwm, StepClock>,
    replies: VecDeque<Vec<u8>>,
    /// Replies to drop, counted from now.
    drop_next: usize,
    /// Requests the device executed (not answered from a cache).
    sent: Rc<RefCell<usize>>,
}

struct NullPwm;
impl Pwm for NullPwm {
    fn set_pulse_us(&mut self, _channel: usize, _us: u16) {}
}

struct StepClock(std::cell::Cell<u64>);
impl Clock for StepClock {
    fn now_us(&self) -> u64 {
        self.0.set(self.0.get() + 100);
        self.0.get()
    }
}

impl InMemory {
    fn new() -> Self {
        let mem: &'static mut [u8] =
            Box::leak(vec![0xFF; StorageLayout::DEFAULT.end()].into_boxed_slice());
        let flash = FakeNor::new(mem, 4096);
        let mut device = Device::new(
            flash,
            NullPwm,
            StepClock(std::cell::Cell::new(0)),
            StorageLayout::DEFAULT,
            PlayerConfig::DEFAULT,
        )
        .unwrap();
        // In its provisioning state, never given a key: it takes the client's unsigned uploads.
        device.set_provisioning(true);
        InMemory {
            device,
            replies: VecDeque::new(),
            drop_next: 0,
            sent: Rc::new(RefCell::new(0)),
        }
    }
}

impl Transport for InMemory {
    fn send(&mut self, packet: &[u8]) -> Result<(), LinkError> {
        *self.sent.borrow_mut() += 1;
        let mut out = vec![0; 1100];
        if let Some(n) = self.device.handle_packet(packet, &mut out) {
            if self.drop_next > 0 {
                self.drop_next -= 1;
            } else {
                self.replies.push_back(out[..n].to_vec());
            }
        }
        Ok(())
    }
    fn recv(&mut self, _timeout: Duration) -> Result<Option<Vec<u8>>, LinkError> {
        Ok(self.replies.pop_front())
    }
    fn describe(&self) -> String {
        "in-memory device".into()
    }
}

#[test]
fn the_client_uploads_the_learned_models_and_the_device_ranks_demos_like_the_host() {
    let (l, test) = learned(LearnerConfig::default().hmm.topology);
    let mut c = Client::connect(
        InMemory::new(),
        ClientConfig {
            timeout: Duration::from_millis(1),
            tries: 3,
        },
    )
    .unwrap();
    let table = model_table_for(&l.memory, c.capacities()).unwrap();
    c.upload(TableKind::Models, &table.bytes).unwrap();
    let status = c.table_status(TableKind::Models).unwrap();
    assert_eq!(status.active.unwrap().count as usize, l.memory.models.len());
    let feats = FeatureConfig::default();
    let mut same = 0;
    for d in test.iter().take(30) {
        let x = feats.extract(d);
        let frames: Vec<Vec<f32>> = x
            .frames()
            .map(|f| f.iter().map(|&v| v as f32).collect())
            .collect();
        let ranking = c.score(&frames).unwrap();
        assert_eq!(ranking.frames as usize, x.len());
        assert_eq!(ranking.scores.len(), l.memory.models.len());
        let host_best = l
            .score(&x)
            .into_iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap()
            .0;
        same += usize::from(ranking.scores[0].model_id as u32 == host_best);
    }
    assert!(
        same >= 29,
        "device and host agree on the best model for {same} of 30 demos"
    );
}

#[test]
fn a_table_that_does_not_fit_is_refused_before_sending() {
    let (l, _) = learned(LearnerConfig::default().hmm.topology);
    let mut c = Client::connect(InMemory::new(), ClientConfig::default()).unwrap();
    let ltm = l.memory.ltm_size();
    let small = Capacities {
        max_models: ltm as u16 + 2,
        ..Capacities::DEFAULT_DEVICE
    };
    let t = model_table_for(&l.memory, &small).unwrap();
    assert_eq!(
        t.models.len(),
        ltm + 2,
        "every prototype and the two newest exemplars"
    );
    assert_eq!(t.left_out.len(), l.memory.wm_size() - 2);
    let newest: Vec<u32> = {
        let mut ex: Vec<u32> = l
            .memory
            .of_kind(marionette_host::learner::ModelKind::Exemplar)
            .map(|m| m.id)
            .collect();
        ex.sort();
        ex[ex.len() - 2..].to_vec()
    };
    assert!(newest.iter().all(|id| t.models.contains(id)));
    let too_small = Capacities {
        max_models: ltm as u16 - 1,
        ..Capacities::DEFAULT_DEVICE
    };
    assert!(
        model_table_for(&l.memory, &too_small).is_err(),
        "prototypes never left out silently"
    );
    let big = vec![0u8; c.capacities().max_model_table as usize + 1];
    let e = c.upload(TableKind::Models, &big).unwrap_err();
    assert!(e.to_string().contains("does not fit"), "{e}");
}

#[test]
fn the_scaled_forward_pass_equals_the_log_domain_reference_on_every_pair() {
    // Cross-class pairs of tight left-to-right models are where a scaled pass loses states (a share below
    // 1e-308); scoring must then fall back to the exact log domain.
    let (l, test) = learned(LearnerConfig::default().hmm.topology);
    let feats = FeatureConfig::default();
    for d in test.iter().step_by(3) {
        let x = feats.extract(d);
        for m in &l.memory.models {
            let fast = m.hmm.log_likelihood(&x);
            let exact = marionette_host::hmm::inference::log_likelihood_log_domain(&m.hmm, &x);
            assert!(
                (fast - exact).abs() <= 1e-9 * exact.abs().max(1.0),
                "demo {} model {}: {fast} vs {exact}",
                d.id,
                m.id
            );
        }
    }
}

#[test]
fn a_lost_reply_is_retried_with_the_same_tag_and_the_command_runs_once() {
    let (l, _) = learned(LearnerConfig::default().hmm.topology);
    let mut c = Client::connect(
        InMemory::new(),
        ClientConfig {
            timeout: Duration::from_millis(1),
            tries: 3,
        },
    )
    .unwrap();
    let table = model_table_for(&l.memory, c.capacities()).unwrap();
    // Lose the replies to the table's begin and to its first chunk: both are sent again with their tags; had
    // the device written the chunk twice, the next chunk's offset would be refused.
    // (`upload_as` with the sequence given: `upload` would first ask the device for its active one.)
    c.transport_mut().drop_next = 2;
    let before = *c.transport_mut().sent.borrow();
    c.upload_as(TableKind::Models, &table.bytes, 1, false)
        .unwrap();
    let sent = *c.transport_mut().sent.borrow() - before;
    let chunks = table.bytes.len().div_ceil(marionette_protocol::MAX_CHUNK);
    assert_eq!(
        sent,
        chunks + 3 + 2,
        "begin, chunks, verify, activate, and two retries"
    );
    assert!(c.table_status(TableKind::Models).unwrap().active.is_some());
    // A device that never answers is reported as silent, naming the link and the command.
    c.transport_mut().drop_next = usize::MAX;
    let e = c.stop().unwrap_err().to_string();
    assert!(
        e.contains("in-memory device") && e.contains("no reply to Stop after 3 tries"),
        "{e}"
    );
}
