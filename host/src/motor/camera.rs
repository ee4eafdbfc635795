//! The host's end of hil-sim's camera: a Unix socket streaming `t_ms x y` lines (see hil-sim's README).
//! A reader thread keeps the recent frames with the host time each arrived.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::os::unix::net::UnixStream;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::MotorError;

/// Frames kept: minutes at 30 frames a second.
const KEEP: usize = 1 << 14;

/// A camera frame as it arrived.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraFrame {
    /// When the host read it.
    pub received: Instant,
    /// The camera's own time stamp, ms.
    pub t_ms: u64,
    /// Image position, pixels.
    pub xy: [f64; 2],
}

/// A connected camera.
pub struct CameraClient {
    path: String,
    frames: Arc<Mutex<VecDeque<CameraFrame>>>,
}

fn parse(line: &str) -> Option<(u64, [f64; 2])> {
    let mut it = line.split_ascii_whitespace();
    let t = it.next()?.parse().ok()?;
    let x = it.next()?.parse().ok()?;
    let y = it.next()?.parse().ok()?;
    it.next().is_none().then_some((t, [x, y]))
}

impl CameraClient {
    /// Connects to the camera socket at `path` and waits for its first frame (up to 2 s).
    pub fn connect(path: &str) -> Result<Self, MotorError> {
        let io = |what| {
            move |source| MotorError::CameraIo {
                path: path.into(),
                what,
                source,
            }
        };
        let stream = UnixStream::connect(path).map_err(io("cannot connect"))?;
        let frames: Arc<Mutex<VecDeque<CameraFrame>>> = Arc::default();
        let sink = frames.clone();
        std::thread::Builder::new()
            .name("camera".into())
            .spawn(move || {
                for line in BufReader::new(stream).lines() {
                    let Ok(line) = line else { return };
                    if let Some((t_ms, xy)) = parse(&line) {
                        let mut f = sink.lock().unwrap_or_else(|e| e.into_inner());
                        if f.len() == KEEP {
                            f.pop_front();
                        }
                        f.push_back(CameraFrame {
                            received: Instant::now(),
                            t_ms,
                            xy,
                        });
                    }
                }
            })
            .map_err(io("cannot start its reader"))?;
        let client = CameraClient {
            path: path.into(),
            frames,
        };
        let deadline = Instant::now() + Duration::from_secs(2);
        while client
            .since(Instant::now() - Duration::from_secs(3))
            .is_empty()
        {
            if Instant::now() > deadline {
                return Err(MotorError::Camera {
                    path: path.into(),
                    why: "no frame within 2 s".into(),
                });
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(client)
    }

    /// Its socket path.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The camera's time stamp of the newest frame that has arrived, and how far it is from the one
    /// before (ms); `None` before two frames.
    pub fn newest_t_ms(&self) -> Option<(f64, f64)> {
        let f = self.frames.lock().unwrap_or_else(|e| e.into_inner());
        let mut it = f.iter().rev();
        let (a, b) = (it.next()?, it.next()?);
        Some((a.t_ms as f64, a.t_ms.saturating_sub(b.t_ms) as f64))
    }

    /// The frames that arrived at or after `t`.
    pub fn since(&self, t: Instant) -> Vec<CameraFrame> {
        let f = self.frames.lock().unwrap_or_else(|e| e.into_inner());
        f.iter().filter(|c| c.received >= t).copied().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_parse_as_hil_sim_writes_them() {
        assert_eq!(parse("1234 320.0 240.5"), Some((1234, [320.0, 240.5])));
        assert_eq!(parse("1234 320.0"), None);
        assert_eq!(parse("x 1 2"), None);
    }

    #[test]
    fn a_missing_socket_is_named_in_the_error() {
        let e = CameraClient::connect("/nonexistent/cam.sock")
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("/nonexistent/cam.sock"), "{e}");
    }
}
