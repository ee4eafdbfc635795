//! The settings of planning, babbling, performing and practice.

use serde::{Deserialize, Serialize};

use super::babble::BabbleConfig;
use super::mlp::TrainConfig;

/// Planning settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanConfig {
    /// Diagonal of the target's bounding box in camera pixels.
    pub size_px: f64,
    /// Temporary goals along the path.
    pub goals: usize,
    /// Fastest servo change a program may ask for, µs a second (the device allows 1000).
    pub max_rate_us_per_s: f64,
    /// Shortest gesture, seconds.
    pub min_seconds: f64,
    /// Time the hand gets to reach the first pose, seconds.
    pub lead_in_seconds: f64,
    /// The inverse model's training.
    pub train: TrainConfig,
    /// Babbling.
    pub babble: BabbleConfig,
    /// Goals babbling adds past each end of the path, this far beyond it along the path's direction
    /// there (pixels), so that the inverse model interpolates at the ends instead of extrapolating.
    pub beyond_ends_px: f64,
    /// Practice rounds after babbling, at most: each plays the program and re-aims every point by where
    /// the hand missed it; the re-aimed program is played once more at the end, and the one that played
    /// best is kept (recognised as its concept first, then the wider margin within `margin_rms_ceiling`,
    /// else the smaller error; at most `rehearsals + 1` plays; none with 0). Practice stops early once a
    /// play is recognised with an error of at most `practised_rms`, or with a margin of at least
    /// `practised_margin` (see `practice`).
    pub rehearsals: usize,
    /// See `rehearsals`: an rms_error_fraction this small, recognised, needs no more practice.
    pub practised_rms: f64,
    /// How much of the miss a practice round re-aims by (halved after each round that played worse than
    /// the best, which is re-aimed from again).
    pub rehearsal_gain: f64,
    /// Whether a concept's babbling starts from what the robot knows of its body.
    pub body: BodyMode,
    /// Known poses whose hand position lies this close to a new path are what is known there: they
    /// train the inverse model that probes the path, and the concept's own (pixels).
    pub known_radius_px: f64,
    /// Probe the path with the known poses' inverse model only when at least this many lie near it.
    pub min_known_pairs: usize,
    /// The body model is forgotten when the camera sees the rest pose farther than this from where it
    /// saw it when the model was learned (pixels).
    pub rest_moved_px: f64,
    /// Rounds of probing the goals the known poses miss, at most (see `seeds_from`).
    #[serde(default = "default_probe_rounds")]
    pub probe_rounds: usize,
    /// A recognised practice play whose margin over the runner-up concept is at least this (log-likelihood
    /// per frame) needs no more practice even above `practised_rms`, up to `margin_rms_ceiling`.
    #[serde(default = "default_practised_margin")]
    pub practised_margin: Option<f64>,
    /// See `practised_margin`.
    #[serde(default = "default_margin_rms_ceiling")]
    pub margin_rms_ceiling: f64,
    /// With `practised_margin` set, a play within `practised_rms` stops practice only when recognised by
    /// at least this margin (per frame): the tick at 0.012 by 0.18 was a chevron in 2 of 5 performances.
    #[serde(default = "default_close_margin")]
    pub close_margin: f64,
    /// A practice round re-aims only the points the hand missed by at least this (pixels).
    #[serde(default)]
    pub reaim_above_px: f64,
    /// Fastest servo change at the path's corners (µs a second; `max_rate_us_per_s` when `None`): see
    /// `timing`.
    #[serde(default = "default_corner_rate")]
    pub corner_rate_us_per_s: Option<f64>,
    /// A point of the path is a corner where it turns by more than this (degrees) within
    /// `timing::CORNER_REACH_PX` on either side.
    #[serde(default = "default_corner_turn_deg")]
    pub corner_turn_deg: f64,
}

fn default_practised_margin() -> Option<f64> {
    PlanConfig::default().practised_margin
}

fn default_margin_rms_ceiling() -> f64 {
    PlanConfig::default().margin_rms_ceiling
}

fn default_close_margin() -> f64 {
    PlanConfig::default().close_margin
}

fn default_corner_rate() -> Option<f64> {
    PlanConfig::default().corner_rate_us_per_s
}

fn default_corner_turn_deg() -> f64 {
    PlanConfig::default().corner_turn_deg
}

fn default_probe_rounds() -> usize {
    PlanConfig::default().probe_rounds
}

/// How a concept's babbling uses what babbling for other concepts found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum BodyMode {
    /// Every pose tried for any concept stays in the memory's body model; a new concept babbles only
    /// where its path leaves what is known.
    #[default]
    Growing,
    /// Each concept babbles from nothing (the body model is left as it is).
    PerConcept,
}

impl Default for PlanConfig {
    fn default() -> Self {
        PlanConfig {
            size_px: 90.0,
            goals: 40,
            max_rate_us_per_s: 500.0,
            min_seconds: 6.0,
            lead_in_seconds: 1.0,
            train: TrainConfig::default(),
            babble: BabbleConfig::default(),
            beyond_ends_px: 6.0,
            rehearsals: 5,
            practised_rms: 0.03,
            rehearsal_gain: 0.8,
            body: BodyMode::Growing,
            known_radius_px: 10.0,
            min_known_pairs: 30,
            rest_moved_px: 3.0,
            probe_rounds: 3,
            practised_margin: Some(0.5),
            margin_rms_ceiling: 0.05,
            close_margin: 0.25,
            reaim_above_px: 0.0,
            corner_rate_us_per_s: Some(250.0),
            corner_turn_deg: 45.0,
        }
    }
}
