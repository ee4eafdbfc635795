//! The learner's and perception's arguments, shared by `eval` and `teach`, checked into their configs.

use anyhow::Result;
use clap::{Args, ValueEnum};

use marionette_host::data::FeatureConfig;
use marionette_host::hmm::{HmmConfig, Init, Topology};
use marionette_host::learner::{ExemplarHmm, LearnerConfig, LlMin, Rules};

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
    /// Resample demonstrations to this frame rate (Hz) before taking displacements.
    #[arg(long)]
    resample_hz: Option<f64>,
    /// Normalise each gesture's bounding-box diagonal to this size before taking displacements.
    #[arg(long)]
    scale_to: Option<f64>,
}

impl LearnArgs {
    pub fn configs(&self) -> Result<(LearnerConfig, FeatureConfig)> {
        anyhow::ensure!(self.states >= 1, "--states must be at least 1");
        anyhow::ensure!(self.num_th >= 1, "--num-th must be at least 1");
        anyhow::ensure!(self.k_cutoff.is_finite(), "--k-cutoff must be finite");
        let features = features(self.resample_hz, self.scale_to)?;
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
        Ok((learner, features))
    }
}

/// Perception's config from `--resample-hz` and `--scale-to`, checked.
pub fn features(resample_hz: Option<f64>, scale_to: Option<f64>) -> Result<FeatureConfig> {
    if let Some(hz) = resample_hz {
        anyhow::ensure!(
            hz > 0.0 && hz.is_finite(),
            "--resample-hz must be positive, got {hz}"
        );
    }
    if let Some(s) = scale_to {
        anyhow::ensure!(
            s > 0.0 && s.is_finite(),
            "--scale-to must be positive, got {s}"
        );
    }
    Ok(FeatureConfig {
        resample_hz,
        scale_to,
        ..FeatureConfig::default()
    })
}
