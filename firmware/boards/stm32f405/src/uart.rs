//! The firmware's `Link`: USART3 at 115200 8N1 (pins in `pins.rs`). Received bytes go from the USART3
//! interrupt into a ring the main loop reads, so that scoring a frame never loses a byte; bytes to send
//! wait in a queue the main loop moves to the transmitter.

use heapless::Deque;
use marionette_firmware::Link;
use stm32f4::stm32f405::{interrupt, Interrupt, NVIC, USART3};

use crate::clocks::Clocks;
use crate::ring::Ring;

/// The line rate.
pub const BAUD: u32 = 115_200;
/// Received bytes not yet read by the main loop (a whole frame, 1,030 bytes, fits four times).
pub const RX_LEN: usize = 4096;
/// Bytes waiting to be sent (a whole reply frame fits twice).
const TX_LEN: usize = 2048;

/// Filled by the USART3 interrupt (and by the flash erase loop while interrupts are masked).
pub static RX: Ring<RX_LEN> = Ring::new();

const SR: *const u32 = 0x4000_4800 as *const u32;
const DR: *mut u32 = 0x4000_4804 as *mut u32;
const SR_RXNE: u32 = 1 << 5;
const SR_ORE: u32 = 1 << 3;

/// Moves a received byte, if any, from USART3 into [`RX`]. Reading SR then DR also clears an overrun.
/// Always inlined: the flash erase loop (in RAM) calls it too.
#[inline(always)]
pub fn drain_receiver() {
    // Safety: reading USART3's status and data registers; the data read is what clears RXNE/ORE, and
    // only this function (in the interrupt, or with interrupts masked) reads DR.
    unsafe {
        let sr = core::ptr::read_volatile(SR);
        if sr & (SR_RXNE | SR_ORE) != 0 {
            let byte = core::ptr::read_volatile(DR) as u8;
            // A full ring drops the byte: the host sees a damaged frame and sends it again.
            let _ = RX.push(byte);
        }
    }
}

#[interrupt]
fn USART3() {
    drain_receiver();
}

/// USART3 as the device's serial link.
pub struct Serial {
    usart: USART3,
    tx: Deque<u8, TX_LEN>,
}

impl Serial {
    /// Enables USART3 at [`BAUD`] with its receive interrupt.
    pub fn start(usart: USART3, clocks: &Clocks) -> Self {
        let brr = ((clocks.apb1_hz + BAUD / 2) / BAUD) as u16;
        // Safety: BRR takes any 16-bit divider; at 16 or 42 MHz it is 139 or 365.
        usart.brr().write(|w| unsafe { w.bits(brr) });
        usart.cr1().write(|w| {
            w.ue()
                .set_bit()
                .te()
                .set_bit()
                .re()
                .set_bit()
                .rxneie()
                .set_bit()
        });
        // Safety: the handler only touches RX and USART3's registers, both ready now.
        unsafe { NVIC::unmask(Interrupt::USART3) };
        Self {
            usart,
            tx: Deque::new(),
        }
    }

    /// Moves queued bytes to the transmitter while it takes them.
    pub fn pump(&mut self) {
        while self.usart.sr().read().txe().bit_is_set() {
            let Some(b) = self.tx.pop_front() else { break };
            // Safety: writing a byte to DR transmits it.
            self.usart.dr().write(|w| unsafe { w.bits(b as u16) });
        }
    }

    /// True when nothing was received that the loop has not read, and nothing waits to be sent.
    pub fn idle(&self) -> bool {
        RX.is_empty() && self.tx.is_empty()
    }

    /// Sends everything queued and waits until the last bit has left (before the chip stalls erasing
    /// flash). Bounded: about 100 µs per byte at 115200 baud.
    pub fn flush(&mut self) {
        let bytes = self.tx.len() as u32 + 2;
        for _ in 0..bytes * 20_000 {
            self.pump();
            if self.tx.is_empty() && self.usart.sr().read().tc().bit_is_set() {
                return;
            }
        }
    }
}

impl Link for Serial {
    fn read(&mut self, buf: &mut [u8]) -> usize {
        RX.pop_into(buf)
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            // A full queue drops the rest: the host times out and sends the request again.
            if self.tx.push_back(b).is_err() {
                break;
            }
        }
        self.pump();
    }
}
