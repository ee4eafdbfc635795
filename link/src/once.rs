//! Programs played once from the device's RAM ([`marionette_protocol::once`]): sent in pieces, played
//! when the last piece arrives, never written to the device's flash.

use marionette_protocol::once::{OnceKeyframe, PlayOnce};
use marionette_protocol::{Request, Response};

use crate::{Client, LinkError, Transport};

impl<T: Transport> Client<T> {
    /// Plays `keyframes` (each with the milliseconds to the next one; the last one's is its hold) once from
    /// the device's RAM: the device writes nothing to flash. The program is checked first, as the device
    /// checks it ([`marionette_protocol::once::check_program`]); a malformed one is
    /// [`LinkError::BadProgram`] and nothing is sent. `before_start` runs just before the piece that
    /// starts the program goes out (the time a caller aligns its recording with). Returns once the device
    /// has started it.
    pub fn play_once(
        &mut self,
        keyframes: &[OnceKeyframe],
        before_start: impl FnOnce(),
    ) -> Result<(), LinkError> {
        let mut before_start = Some(before_start);
        let pieces = PlayOnce::pieces(keyframes).map_err(|source| LinkError::BadProgram {
            link: self.describe(),
            source,
        })?;
        for piece in pieces {
            let last = piece.first as usize + piece.keyframes.len() == keyframes.len();
            if last {
                if let Some(f) = before_start.take() {
                    f();
                }
            }
            match self.request(&Request::PlayOnce(piece))? {
                Response::Ok if last => {}
                Response::Received { .. } if !last => {}
                other => return Err(self.unexpected("PlayOnce", &other)),
            }
        }
        Ok(())
    }
}
