//! The CAN side of a device: ISO-TP messages on two identifiers, one packet each (no COBS).
//!
//! The board (or `hil-sim`'s emulated SLCAN adapter) hands every received frame to [`CanPort::on_frame`]
//! and calls [`CanPort::poll`] from its main loop; both pass the frames to transmit to `send`.

use marionette_protocol::can::{CanFrame, CanIds};
use marionette_protocol::isotp::{IsoTpConfig, IsoTpCursor, IsoTpReceiver, RxEvent};
use marionette_protocol::MAX_PACKET;

use crate::device::Device;
use crate::hal::{Clock, Flash, Pwm};
use crate::scratch::ScratchSpace;

/// ISO-TP reassembly of requests and segmentation of replies.
pub struct CanPort {
    ids: CanIds,
    config: IsoTpConfig,
    rx: IsoTpReceiver<MAX_PACKET>,
    reply: [u8; MAX_PACKET],
    tx: Option<IsoTpCursor>,
    reply_len: usize,
    next_tx_us: u64,
}

impl CanPort {
    /// A port on `ids` (requests on `host_to_device`, replies on `device_to_host`); `padding` pads every
    /// frame to 8 bytes with that byte.
    pub fn new(ids: CanIds, padding: Option<u8>) -> Self {
        let config = IsoTpConfig {
            padding,
            ..IsoTpConfig::new(ids.device_to_host, ids.extended)
        };
        Self {
            ids,
            config,
            rx: IsoTpReceiver::new(config),
            reply: [0; MAX_PACKET],
            tx: None,
            reply_len: 0,
            next_tx_us: 0,
        }
    }

    /// The identifiers.
    pub fn ids(&self) -> CanIds {
        self.ids
    }

    /// True while a reply is still being sent.
    pub fn is_sending(&self) -> bool {
        self.tx.is_some_and(|t| !t.is_done())
    }

    /// Handles a frame from the bus (frames on other identifiers, and remote frames, are ignored).
    pub fn on_frame<F: Flash, P: Pwm, C: Clock, S: ScratchSpace>(
        &mut self,
        device: &mut Device<F, P, C, S>,
        frame: &CanFrame,
        send: &mut impl FnMut(CanFrame),
    ) {
        if frame.id != self.ids.host_to_device || frame.extended != self.ids.extended || frame.rtr {
            return;
        }
        let data = frame.payload();
        if data.first().is_some_and(|b| b >> 4 == 3) {
            // Flow control for the reply being sent; an overflow abandons it.
            if let Some(tx) = self.tx.as_mut() {
                if tx.on_flow_control(data).is_err() {
                    self.tx = None;
                }
            }
            self.poll(device.clock().now_us(), send);
            return;
        }
        match self.rx.on_frame(data) {
            RxEvent::Pending => {}
            RxEvent::FlowControl(fc) => send(fc),
            RxEvent::Failed(_, fc) => {
                if let Some(fc) = fc {
                    send(fc);
                }
            }
            RxEvent::Complete(packet) => {
                if let Some(n) = device.handle_packet(packet, &mut self.reply) {
                    // A new request supersedes a reply still in flight.
                    self.tx = IsoTpCursor::new(self.config, n).ok();
                    self.reply_len = n;
                    self.next_tx_us = 0;
                    self.poll(device.clock().now_us(), send);
                }
            }
        }
    }

    /// Sends the reply frames that flow control and STmin allow at `now_us`.
    pub fn poll(&mut self, now_us: u64, send: &mut impl FnMut(CanFrame)) {
        let Some(tx) = self.tx.as_mut() else { return };
        while now_us >= self.next_tx_us {
            let Some(frame) = tx.next_frame(&self.reply[..self.reply_len]) else {
                break;
            };
            send(frame);
            if tx.st_min_us() > 0 {
                self.next_tx_us = now_us + tx.st_min_us() as u64;
            }
        }
        if tx.is_done() {
            self.tx = None;
        }
    }
}
