//! A stroke as a browser delivers it, made into the learner's data form as it comes.
//!
//! Browsers deliver pointer events at 60–240 Hz, coalesced, in CSS pixels of whatever size the drawing
//! area has. The learner's data (the $1 study's gestures, `data/dollar1/`) are points in pixels of a
//! screen of about 320 × 320, one every 16 ms (the median interval of `relational.jsonl`). So the page
//! scales the area to [`AREA`] × [`AREA`] data pixels (uniformly; the area is square) and sends each
//! event with its own time stamp; here the stroke is resampled in time to one point every [`STEP_MS`]
//! from the first event (linear interpolation between the events around each point; the last event is
//! kept, so the stroke ends where it ended). A stroke drawn at 240 Hz then makes the same frames, and
//! the same displacement per frame, as one drawn at the data's rate.

/// The drawing area's side in the data's pixels.
pub const AREA: f64 = 320.0;

/// The time between two points of a stroke in the data form (ms).
pub const STEP_MS: f64 = 16.0;

/// A stroke that cannot be taken.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StrokeError {
    /// A coordinate or time that is not a finite number.
    #[error("a pointer event with a coordinate or time that is not a finite number: {0:?}")]
    NotFinite([f64; 3]),
    /// More points than a demonstration may hold.
    #[error("the stroke is longer than {max} points ({} s at one point every {STEP_MS} ms)", *max as f64 * STEP_MS / 1000.0)]
    TooLong {
        /// The limit.
        max: usize,
    },
    /// Fewer than two points: a tap, not a stroke.
    #[error("a stroke needs the pointer to move while it is down (got a tap)")]
    Tap,
}

/// Rounds a coordinate to a hundredth of a pixel (the recording stays readable; far below a pixel).
fn round_px(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

/// Resamples a stroke as its events come: [`Resampler::push`] returns the points each event completes.
#[derive(Debug, Clone)]
pub struct Resampler {
    /// Time of the first event (the stroke's zero).
    t0: Option<f64>,
    /// The last event, its time from `t0`.
    last: Option<[f64; 3]>,
    /// Index of the next point to make (at `k · STEP_MS`).
    next_k: u64,
    /// Every point made so far.
    points: Vec<[f64; 3]>,
    max: usize,
}

impl Default for Resampler {
    fn default() -> Self {
        Resampler::new(marionette_host::data::MAX_FRAMES)
    }
}

impl Resampler {
    /// A resampler that refuses strokes of more than `max` points.
    pub fn new(max: usize) -> Self {
        Resampler {
            t0: None,
            last: None,
            next_k: 0,
            points: Vec::new(),
            max,
        }
    }

    /// The points made so far.
    pub fn points(&self) -> &[[f64; 3]] {
        &self.points
    }

    /// Adds one event `[x, y, t_ms]` (data pixels, clamped to the area; any time origin) and returns how
    /// many points it completed (the last ones of [`Resampler::points`]). An event older than the last
    /// is dropped (browsers deliver in order; a late one would only fold the stroke back).
    pub fn push(&mut self, event: [f64; 3]) -> Result<usize, StrokeError> {
        if !event.iter().all(|v| v.is_finite()) {
            return Err(StrokeError::NotFinite(event));
        }
        let t0 = *self.t0.get_or_insert(event[2]);
        let e = [
            event[0].clamp(0.0, AREA),
            event[1].clamp(0.0, AREA),
            event[2] - t0,
        ];
        let before = self.points.len();
        match self.last {
            Some(l) if e[2] < l[2] => return Ok(0),
            Some(l) if e[2] > l[2] => loop {
                let t = self.next_k as f64 * STEP_MS;
                if t > e[2] {
                    break;
                }
                let a = (t - l[2]) / (e[2] - l[2]);
                self.emit([
                    round_px(l[0] + a * (e[0] - l[0])),
                    round_px(l[1] + a * (e[1] - l[1])),
                    t,
                ])?;
            },
            // Two events at one time: the later position counts.
            Some(_) => {}
            None => self.emit([round_px(e[0]), round_px(e[1]), 0.0])?,
        }
        self.last = Some(e);
        Ok(self.points.len() - before)
    }

    fn emit(&mut self, p: [f64; 3]) -> Result<(), StrokeError> {
        if self.points.len() >= self.max {
            return Err(StrokeError::TooLong { max: self.max });
        }
        self.points.push(p);
        self.next_k += 1;
        Ok(())
    }

    /// Ends the stroke: the last event is kept as its last point when it falls after the last point made
    /// (then `Ok(1)`, else `Ok(0)`). A stroke of fewer than two points is a tap.
    pub fn finish(&mut self) -> Result<usize, StrokeError> {
        let mut added = 0;
        if let (Some(l), Some(p)) = (self.last, self.points.last()) {
            if l[2] > p[2] {
                let t = (l[2] * 10.0).round() / 10.0;
                if self.points.len() >= self.max {
                    return Err(StrokeError::TooLong { max: self.max });
                }
                self.points.push([round_px(l[0]), round_px(l[1]), t]);
                added = 1;
            }
        }
        if self.points.len() < 2 {
            return Err(StrokeError::Tap);
        }
        Ok(added)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn resample(events: &[[f64; 3]]) -> Vec<[f64; 3]> {
        let mut r = Resampler::default();
        for e in events {
            r.push(*e).unwrap();
        }
        r.finish().unwrap();
        r.points().to_vec()
    }

    #[test]
    fn a_stroke_at_the_datas_rate_keeps_its_points() {
        let events: Vec<[f64; 3]> = (0..10)
            .map(|i| {
                [
                    10.0 + i as f64 * 3.0,
                    50.0 - i as f64,
                    1000.0 + i as f64 * 16.0,
                ]
            })
            .collect();
        let got = resample(&events);
        let want: Vec<[f64; 3]> = events.iter().map(|e| [e[0], e[1], e[2] - 1000.0]).collect();
        assert_eq!(got, want);
    }

    #[test]
    fn the_same_path_at_four_times_the_rate_makes_the_same_points() {
        // A path with corners, at 16 ms and at 4 ms per event (every 16 ms point among them).
        let corner = |t: f64| {
            if t < 80.0 {
                [20.0 + t, 30.0]
            } else {
                [100.0, 30.0 + (t - 80.0) * 0.5]
            }
        };
        let at = |step: f64, n: usize| -> Vec<[f64; 3]> {
            (0..n)
                .map(|i| {
                    let t = i as f64 * step;
                    let p = corner(t);
                    [p[0], p[1], t + 7.5]
                })
                .collect()
        };
        assert_eq!(resample(&at(16.0, 11)), resample(&at(4.0, 41)));
    }

    #[test]
    fn points_fall_on_the_grid_between_events_and_the_last_event_ends_the_stroke() {
        let got = resample(&[
            [0.0, 0.0, 0.0],
            [10.0, 0.0, 10.0],
            [10.0, 20.0, 30.0],
            [10.0, 20.0, 37.0],
        ]);
        assert_eq!(
            got,
            vec![
                [0.0, 0.0, 0.0],
                [10.0, 6.0, 16.0],
                [10.0, 20.0, 32.0],
                [10.0, 20.0, 37.0]
            ]
        );
    }

    #[test]
    fn late_events_are_dropped_and_out_of_area_points_clamped() {
        let got = resample(&[[5.0, 5.0, 0.0], [-40.0, 400.0, 16.0], [90.0, 90.0, 8.0]]);
        assert_eq!(got, vec![[5.0, 5.0, 0.0], [0.0, AREA, 16.0]]);
    }

    #[test]
    fn bad_strokes_are_refused_by_name() {
        let mut r = Resampler::default();
        let e = r.push([1.0, f64::NAN, 0.0]).unwrap_err();
        assert!(matches!(e, StrokeError::NotFinite(_)), "{e}");
        r.push([1.0, 1.0, 0.0]).unwrap();
        r.push([1.0, 1.0, 0.0]).unwrap();
        assert_eq!(r.finish(), Err(StrokeError::Tap));
        let mut r = Resampler::new(3);
        r.push([1.0, 1.0, 0.0]).unwrap();
        assert_eq!(
            r.push([2.0, 1.0, 100.0]),
            Err(StrokeError::TooLong { max: 3 })
        );
    }
}
