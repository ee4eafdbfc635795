//! A body for tests: the hil-sim plant and camera driven by the firmware's player, in simulated time (no
//! threads, no ptys), so babbling and performing run in a fraction of real time and reproducibly.

use marionette_firmware::player::SERVO_FRAME_US;
use marionette_firmware::{Player, PlayerConfig, Pwm};
use marionette_hil_sim::camera::Camera;
use marionette_hil_sim::{Plant, PlantConfig};
use marionette_protocol::table::{motor_table, MotorTable, ProgramSpec};

use super::{Body, Frame, MotorError, Pose, CHANNELS};

struct Outputs([u16; CHANNELS]);

impl Pwm for Outputs {
    fn set_pulse_us(&mut self, channel: usize, pulse_us: u16) {
        self.0[channel] = pulse_us;
    }
}

pub struct SimBody {
    pub plant: Plant,
    camera: Camera,
    player: Player,
    out: Outputs,
    now_us: u64,
    next_frame_us: f64,
}

impl SimBody {
    pub fn new(seed: u64) -> Self {
        let mut config = PlantConfig::default_config();
        config.camera.seed = seed;
        SimBody {
            camera: Camera::new(config.camera.clone()),
            plant: Plant::new(config),
            player: Player::new(PlayerConfig::DEFAULT),
            out: Outputs([1500; CHANNELS]),
            now_us: 0,
            next_frame_us: 0.0,
        }
    }
}

impl Body for SimBody {
    fn play(
        &mut self,
        keyframes: &[Pose],
        rate_hz: u16,
        tail_ms: f64,
    ) -> Result<Vec<Frame>, MotorError> {
        let table = motor_table(&[ProgramSpec {
            concept_id: 1,
            frame_rate_hz: rate_hz,
            keyframes,
        }])
        .map_err(MotorError::Table)?;
        let table = MotorTable::parse(&table).map_err(MotorError::Table)?;
        let start = self.now_us;
        let end =
            start + ((keyframes.len() - 1) as f64 * 1e6 / rate_hz as f64 + tail_ms * 1000.0) as u64;
        self.player.play(1, start);
        let frame_us = 1e6 / self.plant.config().camera.fps;
        let mut frames = Vec::new();
        while self.now_us < end {
            self.player
                .tick(table.find(1), self.now_us, self.now_us, &mut self.out);
            self.plant.command(&self.out.0);
            for _ in 0..(SERVO_FRAME_US / 1000) {
                self.plant.step();
                self.now_us += 1000;
                if self.now_us as f64 >= self.next_frame_us {
                    self.next_frame_us += frame_us;
                    if let Some(xy) = self.camera.observe(self.plant.pos) {
                        frames.push(Frame {
                            t_ms: (self.now_us - start) as f64 / 1000.0,
                            xy,
                        });
                    }
                }
            }
        }
        Ok(frames)
    }
}
