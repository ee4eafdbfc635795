//! The learner's and perception's arguments, shared by `eval` and `teach`, checked into their configs.

use std::path::Path;

use anyhow::Result;
use clap::{Args, ValueEnum};

use marionette_host::data::{FeatureConfig, PathShape, ShapeFrames};
use marionette_host::hmm::{HmmConfig, Init, Topology};
use marionette_host::learner::{ExemplarHmm, LearnerConfig, LlMin, Memory, Rules};

#[derive(Clone, Copy, ValueEnum)]
enum TopologyArg {
    LeftToRight,
    Ergodic,
}

#[derive(Clone, Copy, ValueEnum)]
enum InitArg {
    TimeSegments,
    KmeansGmm,
}

/// What a frame of a shape perception holds.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ShapeFramesArg {
    /// (dx, dy) from one resampled point to the next.
    Steps,
    /// (x, y, ux, uy): position and unit direction to the next point.
    PositionsAndDirections,
}

impl From<ShapeFramesArg> for ShapeFrames {
    fn from(a: ShapeFramesArg) -> Self {
        match a {
            ShapeFramesArg::Steps => ShapeFrames::Steps,
            ShapeFramesArg::PositionsAndDirections => ShapeFrames::PositionsAndDirections,
        }
    }
}

/// A shape perception's frames unless told otherwise.
const DEFAULT_SHAPE_FRAMES: ShapeFrames = ShapeFrames::PositionsAndDirections;
/// A shape perception's size (the box's larger side) unless told otherwise.
const DEFAULT_SHAPE_SIZE: f64 = 100.0;

#[derive(Clone, Copy, ValueEnum)]
enum RulesArg {
    /// The paper's rules, exactly (its Tables 1-3).
    Paper,
    /// Recall and guesses by every concept's best model, prototypes and exemplars alike (host/README.md).
    AllModels,
}

#[derive(Clone, Copy, ValueEnum)]
enum LlMinArg {
    PerDemo,
    PerFrame,
}

/// The learner's and perception's parameters (defaults: the paper's and the measured winners, host/README.md).
#[derive(Args, Clone)]
pub struct LearnArgs {
    /// The learner's rules.
    #[arg(long, value_enum, default_value_t = RulesArg::AllModels)]
    rules: RulesArg,
    /// HMM states of an exemplar (one demo); default: --states.
    #[arg(long)]
    exemplar_states: Option<usize>,
    /// Covariance floor of an exemplar; default 1.0 with all-models, --cov-floor with the paper's rules.
    #[arg(long)]
    exemplar_cov_floor: Option<f64>,
    /// Strength of an exemplar's covariance prior, in frames; default 3 with all-models, 1 with the paper's.
    #[arg(long)]
    exemplar_cov_prior: Option<f64>,
    /// The most models memory holds (0: unbounded); default 64 (the device's table) with all-models,
    /// unbounded with the paper's rules.
    #[arg(long)]
    max_models: Option<usize>,
    /// HMM states per exemplar and prototype.
    #[arg(long, default_value_t = 10)]
    states: usize,
    /// HMM topology.
    #[arg(long, value_enum, default_value_t = TopologyArg::LeftToRight)]
    topology: TopologyArg,
    /// Largest forward jump of a left-to-right HMM.
    #[arg(long, default_value_t = 1)]
    max_jump: usize,
    /// State initialisation.
    #[arg(long, value_enum, default_value_t = InitArg::TimeSegments)]
    init: InitArg,
    /// Covariance floor as a fraction of the data's mean variance.
    #[arg(long, default_value_t = HmmConfig::default().cov_floor)]
    cov_floor: f64,
    /// Largest number of Baum-Welch iterations.
    #[arg(long, default_value_t = HmmConfig::default().max_iter)]
    max_iter: usize,
    /// How ll_min is compared.
    #[arg(long, value_enum, default_value_t = LlMinArg::PerDemo)]
    ll_min: LlMinArg,
    /// K_cutoff in D_cutoff = mu - K_cutoff * sigma.
    #[arg(long, default_value_t = 0.5)]
    k_cutoff: f64,
    /// Exemplars of a concept that start clustering.
    #[arg(long, default_value_t = 3)]
    num_th: usize,
    /// Generated sequences per Kulic distance.
    #[arg(long, default_value_t = 5)]
    distance_samples: usize,
    #[command(flatten)]
    pub perception: PerceptionArgs,
}

/// How strokes become frames. A memory records the perception it was taught with and keeps it: these
/// options set a new memory's and, given for an existing memory, must be what it records.
#[derive(Args, Clone, Debug)]
pub struct PerceptionArgs {
    /// Resample demonstrations to this frame rate (Hz) before taking displacements (0: the recorded
    /// points); default: the recorded points.
    #[arg(long)]
    resample_hz: Option<f64>,
    /// Scale each gesture's bounding-box diagonal to this size before taking displacements (0: keep
    /// pixels); default: the rules' perception (pixels with --rules paper).
    #[arg(long)]
    scale_to: Option<f64>,
    /// Perceive the stroke's shape: resample it to this many points equally spaced along its length,
    /// scaled so that its box's larger side is --shape-size (aspect kept); replaces --resample-hz and
    /// --scale-to (0: displacements instead).
    #[arg(long)]
    resample_path: Option<usize>,
    /// What a shape perception's frames hold (default: positions-and-directions).
    #[arg(long, value_enum)]
    shape_frames: Option<ShapeFramesArg>,
    /// A shape perception's size: its box's larger side (default 100).
    #[arg(long)]
    shape_size: Option<f64>,
}

impl PerceptionArgs {
    /// `base` with what these options set, checked.
    pub fn apply(&self, base: &FeatureConfig) -> Result<FeatureConfig> {
        let given = |v: Option<f64>, name: &str| -> Result<Option<Option<f64>>> {
            match v {
                None => Ok(None),
                Some(0.0) => Ok(Some(None)),
                Some(v) if v > 0.0 && v.is_finite() => Ok(Some(Some(v))),
                Some(v) => anyhow::bail!("--{name} must be positive (or 0 for none), got {v}"),
            }
        };
        let mut f = base.clone();
        if let Some(hz) = given(self.resample_hz, "resample-hz")? {
            f.resample_hz = hz;
        }
        if let Some(s) = given(self.scale_to, "scale-to")? {
            f.scale_to = s;
        }
        // Displacement options given alone turn a shape perception off.
        if self.resample_path.is_none() && (self.resample_hz.is_some() || self.scale_to.is_some()) {
            f.path = None;
        }
        match self.resample_path {
            Some(0) => f.path = None,
            Some(points) => {
                anyhow::ensure!(
                    points >= 2,
                    "--resample-path must be at least 2 points (or 0 for none), got {points}"
                );
                let old = f.path;
                f.path = Some(PathShape {
                    points,
                    frames: old.map_or(DEFAULT_SHAPE_FRAMES, |p| p.frames),
                    size: old.map_or(DEFAULT_SHAPE_SIZE, |p| p.size),
                });
                // The shape replaces the displacement options unless they were given too (an error below).
                if self.resample_hz.is_none() {
                    f.resample_hz = None;
                }
                if self.scale_to.is_none() {
                    f.scale_to = None;
                }
            }
            None => {}
        }
        if self.shape_frames.is_some() || self.shape_size.is_some() {
            let Some(p) = f.path.as_mut() else {
                anyhow::bail!("--shape-frames and --shape-size set a shape perception's: give --resample-path N too");
            };
            if let Some(k) = self.shape_frames {
                p.frames = k.into();
            }
            if let Some(size) = self.shape_size {
                anyhow::ensure!(
                    size > 0.0 && size.is_finite(),
                    "--shape-size must be positive, got {size}"
                );
                p.size = size;
            }
        }
        anyhow::ensure!(
            f.path.is_none() || (f.resample_hz.is_none() && f.scale_to.is_none()),
            "--resample-path perceives the stroke's shape, which replaces --resample-hz and --scale-to: \
             give one or the other"
        );
        Ok(f)
    }

    /// The perception of `memory` (read from `path`): its own, which these options may only confirm.
    pub fn of_memory(&self, memory: &Memory, path: &Path) -> Result<FeatureConfig> {
        let asked = self.apply(&memory.features)?;
        anyhow::ensure!(
            asked == memory.features,
            "{}: the memory was taught with the perception \"{}\"; the perception options ask for \"{}\" \
             (a memory keeps its perception: leave the options out, or teach a new memory)",
            path.display(),
            memory.features.describe(),
            asked.describe()
        );
        Ok(asked)
    }
}

/// The memory at `path` with its own perception (options that disagree are an error), or a new one with
/// `config`, the perception the options and the rules give, and `seed` when the file does not exist.
pub fn open_memory(
    path: &Path,
    config: &LearnerConfig,
    perception: &PerceptionArgs,
    seed: u64,
) -> Result<Memory> {
    if path.exists() {
        let memory = Memory::load(path)?;
        perception.of_memory(&memory, path)?;
        Ok(memory)
    } else {
        let features = perception.apply(&config.default_features())?;
        Ok(Memory::with_features(config.clone(), features, seed))
    }
}

impl LearnArgs {
    /// The learner's config and a new memory's perception (the options', else the rules' default).
    pub fn configs(&self) -> Result<(LearnerConfig, FeatureConfig)> {
        anyhow::ensure!(self.states >= 1, "--states must be at least 1");
        anyhow::ensure!(self.num_th >= 1, "--num-th must be at least 1");
        anyhow::ensure!(self.k_cutoff.is_finite(), "--k-cutoff must be finite");
        let hmm = HmmConfig {
            n_states: self.states,
            topology: match self.topology {
                TopologyArg::LeftToRight => Topology::LeftToRight {
                    max_jump: self.max_jump,
                },
                TopologyArg::Ergodic => Topology::Ergodic,
            },
            init: match self.init {
                InitArg::TimeSegments => Init::TimeSegments,
                InitArg::KmeansGmm => Init::KMeansGmm,
            },
            cov_floor: self.cov_floor,
            max_iter: self.max_iter,
            ..HmmConfig::default()
        };
        let base = match self.rules {
            RulesArg::Paper => LearnerConfig::paper(),
            RulesArg::AllModels => LearnerConfig {
                rules: Rules::AllModels,
                ..LearnerConfig::default()
            },
        };
        // The rules' exemplar parameters, unless told otherwise.
        let exemplar = ExemplarHmm {
            n_states: self.exemplar_states.or(base.exemplar.n_states),
            cov_floor: self.exemplar_cov_floor.or(base.exemplar.cov_floor),
            cov_prior_frames: self.exemplar_cov_prior.or(base.exemplar.cov_prior_frames),
        };
        anyhow::ensure!(
            exemplar.n_states.is_none_or(|n| n >= 1),
            "--exemplar-states must be at least 1"
        );
        for (v, name) in [
            (exemplar.cov_floor, "--exemplar-cov-floor"),
            (exemplar.cov_prior_frames, "--exemplar-cov-prior"),
        ] {
            anyhow::ensure!(
                v.is_none_or(|v| v > 0.0 && v.is_finite()),
                "{name} must be positive and finite"
            );
        }
        let max_models = match self.max_models {
            Some(0) => None,
            Some(n) => Some(n),
            None => base.max_models,
        };
        let learner = LearnerConfig {
            rules: base.rules,
            exemplar,
            max_models,
            hmm,
            k_cutoff: self.k_cutoff,
            num_th: self.num_th,
            ll_min: match self.ll_min {
                LlMinArg::PerDemo => LlMin::PerDemo,
                LlMinArg::PerFrame => LlMin::PerFrame,
            },
            distance_samples: self.distance_samples,
            min_exemplars_per_cluster: base.min_exemplars_per_cluster,
        };
        let features = self.perception.apply(&learner.default_features())?;
        Ok((learner, features))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(resample_hz: Option<f64>, scale_to: Option<f64>) -> PerceptionArgs {
        PerceptionArgs {
            resample_hz,
            scale_to,
            resample_path: None,
            shape_frames: None,
            shape_size: None,
        }
    }

    #[test]
    fn a_shape_perception_replaces_the_displacement_options_and_keeps_what_is_not_given() {
        let shape = |n| PerceptionArgs {
            resample_path: Some(n),
            ..args(None, None)
        };
        let scaled = FeatureConfig {
            scale_to: Some(100.0),
            ..FeatureConfig::paper()
        };
        let f = shape(32).apply(&scaled).unwrap();
        assert_eq!(f.scale_to, None);
        assert_eq!(
            f.path,
            Some(PathShape {
                points: 32,
                frames: DEFAULT_SHAPE_FRAMES,
                size: DEFAULT_SHAPE_SIZE
            })
        );
        let steps = PerceptionArgs {
            shape_frames: Some(ShapeFramesArg::Steps),
            shape_size: Some(10.0),
            ..args(None, None)
        }
        .apply(&f)
        .unwrap();
        assert_eq!(
            steps.path.map(|p| (p.points, p.frames, p.size)),
            Some((32, ShapeFrames::Steps, 10.0))
        );
        // Displacement options alone turn it off; 0 turns it off; both at once is an error.
        assert_eq!(args(None, Some(50.0)).apply(&f).unwrap().path, None);
        assert_eq!(shape(0).apply(&f).unwrap(), FeatureConfig::paper());
        let both = PerceptionArgs {
            scale_to: Some(50.0),
            ..shape(32)
        };
        assert!(both
            .apply(&scaled)
            .unwrap_err()
            .to_string()
            .contains("replaces"));
        let alone = PerceptionArgs {
            shape_size: Some(10.0),
            ..args(None, None)
        };
        assert!(alone
            .apply(&scaled)
            .unwrap_err()
            .to_string()
            .contains("--resample-path"));
        assert!(shape(1).apply(&scaled).is_err());
    }

    #[test]
    fn options_set_a_new_memorys_perception_and_zero_means_none() {
        let scaled = FeatureConfig {
            scale_to: Some(100.0),
            ..FeatureConfig::paper()
        };
        assert_eq!(args(None, None).apply(&scaled).unwrap(), scaled);
        assert_eq!(
            args(None, Some(0.0)).apply(&scaled).unwrap(),
            FeatureConfig::paper()
        );
        let f = args(Some(60.0), Some(50.0))
            .apply(&FeatureConfig::paper())
            .unwrap();
        assert_eq!((f.resample_hz, f.scale_to), (Some(60.0), Some(50.0)));
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let e = args(None, Some(bad))
                .apply(&scaled)
                .unwrap_err()
                .to_string();
            assert!(e.contains("--scale-to must be positive"), "{e}");
        }
    }

    #[test]
    fn an_existing_memory_keeps_its_perception_and_options_that_disagree_are_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("memory.json");
        let config = LearnerConfig::default();
        // A new memory: the options' perception, recorded.
        let m = open_memory(&path, &config, &args(None, Some(50.0)), 1).unwrap();
        assert_eq!(m.features.scale_to, Some(50.0));
        m.save(&path).unwrap();
        // The same memory again: its own perception, with or without options that say the same.
        for same in [
            args(None, None),
            args(None, Some(50.0)),
            args(Some(0.0), None),
        ] {
            let again = open_memory(&path, &config, &same, 1).unwrap();
            assert_eq!(again.features, m.features);
        }
        for other in [
            args(None, Some(100.0)),
            args(None, Some(0.0)),
            args(Some(60.0), None),
        ] {
            let e = open_memory(&path, &config, &other, 1)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("memory.json")
                    && e.contains("scaled to 50")
                    && e.contains("keeps its perception"),
                "{e}"
            );
        }
    }
}
