//! CAN on bxCAN (CAN2, pins in `pins.rs`) at 500 kbit/s, carrying the protocol's ISO-TP messages on its
//! identifiers (requests on 0x6A0, replies on 0x6A8, 11-bit) through the firmware's `CanPort`.
//!
//! The bus needs a 3.3 V transceiver (e.g. SN65HVD230) between the pins and CAN_H/CAN_L. Received frames
//! move from the FIFO-0 interrupt into a queue (the hardware FIFO holds three, which a frame of scoring
//! could overrun); frames to send wait in a queue for a free mailbox. CAN2 is bxCAN's slave half: its
//! filters live in CAN1's registers, so CAN1 is clocked and configured too, and left asleep.
//!
//! QEMU models no CAN controller: when CAN1/CAN2 do not answer at boot (their status register reads
//! sleeping out of reset on the chip, 0 under QEMU) there is no CAN port and `info` says so. The port and
//! its queues live in CCM, which only a chip with CAN uses.

use core::cell::RefCell;
use core::mem::MaybeUninit;

use bxcan::filter::Mask32;
use bxcan::{Data, ExtendedId, Fifo, Frame, Id, StandardId};
use critical_section::Mutex;
use heapless::Deque;
use marionette_firmware::protocol::can::{CanFrame, CanIds};
use marionette_firmware::scratch::ScratchSpace;
use marionette_firmware::{CanPort, Clock, Device, Flash, Pwm};
use stm32f4::stm32f405::{interrupt, Interrupt, NVIC};

use crate::clocks::Clocks;

/// The bit rate.
pub const BITRATE: u32 = 500_000;
const CAN1_BASE: usize = 0x4000_6400;
const CAN2_BASE: usize = 0x4000_6800;
/// Filter banks 0..14 belong to CAN1, 14..28 to CAN2.
const SPLIT: u8 = 14;

/// CAN1: owner of the filter banks.
pub struct Can1;
// Safety: CAN1's register block is at this address on every STM32F405, and only this module uses it.
unsafe impl bxcan::Instance for Can1 {
    const REGISTERS: *mut bxcan::RegisterBlock = CAN1_BASE as *mut _;
}
// Safety: the STM32F405 has 28 filter banks, shared with CAN2.
unsafe impl bxcan::FilterOwner for Can1 {
    const NUM_FILTER_BANKS: u8 = 28;
}
// Safety: CAN1 is the master of CAN2 on the STM32F405.
unsafe impl bxcan::MasterInstance for Can1 {}

/// CAN2: the controller on the pins.
pub struct Can2;
// Safety: CAN2's register block is at this address, and only this module uses it.
unsafe impl bxcan::Instance for Can2 {
    const REGISTERS: *mut bxcan::RegisterBlock = CAN2_BASE as *mut _;
}

/// CAN2 and the frames its interrupt received, not yet handled. The main loop reaches the controller
/// only inside a critical section too, so the interrupt and the loop never use it at once.
struct Bus {
    can: bxcan::Can<Can2>,
    rx: Deque<CanFrame, 64>,
}

static BUS: Mutex<RefCell<Option<Bus>>> = Mutex::new(RefCell::new(None));

#[interrupt]
fn CAN2_RX0() {
    critical_section::with(|cs| {
        if let Some(bus) = BUS.borrow_ref_mut(cs).as_mut() {
            // Empty the FIFO; an overrun or a full queue loses frames, which ISO-TP reports to the host.
            loop {
                match bus.can.receive() {
                    Ok(frame) => {
                        if let Some(f) = from_bxcan(&frame) {
                            let _ = bus.rx.push_back(f);
                        }
                    }
                    Err(nb::Error::Other(_overrun)) => continue,
                    Err(nb::Error::WouldBlock) => break,
                }
            }
        }
    });
}

fn from_bxcan(f: &Frame) -> Option<CanFrame> {
    let (id, extended) = match f.id() {
        Id::Standard(id) => (id.as_raw() as u32, false),
        Id::Extended(id) => (id.as_raw(), true),
    };
    let mut frame = CanFrame::new(id, extended, f.data().map_or(&[][..], |d| &d[..]))?;
    if f.is_remote_frame() {
        frame.rtr = true;
        frame.len = f.dlc();
    }
    Some(frame)
}

fn to_bxcan(f: &CanFrame) -> Option<Frame> {
    let id: Id = if f.extended {
        ExtendedId::new(f.id)?.into()
    } else {
        StandardId::new(u16::try_from(f.id).ok()?)?.into()
    };
    Some(Frame::new_data(id, Data::new(f.payload())?))
}

/// True when a bxCAN controller answers: asleep out of reset (SLAK), and entering initialisation
/// (INAK) within a bound when asked.
fn answers(base: usize) -> bool {
    let mcr = base as *mut u32;
    let msr = (base + 4) as *const u32;
    const INRQ: u32 = 1;
    const SLEEP: u32 = 1 << 1;
    const INAK: u32 = 1;
    const SLAK: u32 = 1 << 1;
    // Safety: CAN1/CAN2's MCR and MSR, clocked by clocks::enable_peripherals; requesting initialisation
    // mode is what bxcan's builder does next anyway.
    unsafe {
        if core::ptr::read_volatile(msr) & SLAK == 0 {
            return false;
        }
        let v = core::ptr::read_volatile(mcr);
        core::ptr::write_volatile(mcr, (v & !SLEEP) | INRQ);
        (0..100_000).any(|_| core::ptr::read_volatile(msr) & (INAK | SLAK) == INAK)
    }
}

/// Bit timing for [`BITRATE`] from the APB1 clock: 16 or 14 time quanta, sampled at 87.5 % or 85.7 %.
fn bit_timing(apb1_hz: u32) -> Option<u32> {
    [16u32, 14].into_iter().find_map(|tq| {
        let brp = apb1_hz / (BITRATE * tq);
        ((1..=1024).contains(&brp) && brp * BITRATE * tq == apb1_hz).then(|| {
            let (ts2, ts1) = (2, tq - 3);
            ((ts2 - 1) << 20) | ((ts1 - 1) << 16) | (brp - 1)
        })
    })
}

/// The CAN side of the device.
pub struct CanLink {
    port: CanPort,
    tx: Deque<CanFrame, 32>,
}

#[link_section = ".ccmram.can_link"]
static mut CAN_LINK: MaybeUninit<CanLink> = MaybeUninit::uninit();

fn with_bus<R>(f: impl FnOnce(&mut Bus) -> R) -> Option<R> {
    critical_section::with(|cs| BUS.borrow_ref_mut(cs).as_mut().map(f))
}

impl CanLink {
    /// CAN2 on the protocol's default identifiers, if CAN1 and CAN2 answer; lives in CCM.
    pub fn start(clocks: &Clocks) -> Option<&'static mut CanLink> {
        if !(answers(CAN1_BASE) && answers(CAN2_BASE)) {
            return None;
        }
        let btr = bit_timing(clocks.apb1_hz)?;
        let ids = CanIds::default();
        let rx_id = StandardId::new(u16::try_from(ids.host_to_device).ok()?)?;
        let mut can1 = bxcan::Can::builder(Can1).leave_disabled();
        can1.modify_filters()
            .set_split(SPLIT)
            .slave_filters()
            .enable_bank(
                SPLIT,
                Fifo::Fifo0,
                Mask32::frames_with_std_id(rx_id, StandardId::MAX),
            );
        let mut can = bxcan::Can::builder(Can2)
            .set_bit_timing(btr)
            .set_automatic_retransmit(true)
            .leave_disabled();
        can.enable_interrupt(bxcan::Interrupt::Fifo0MessagePending);
        // Joins the bus in the background once it has seen 11 recessive bits; `poll` keeps asking.
        let _ = can.enable_non_blocking();
        critical_section::with(|cs| {
            BUS.borrow(cs).replace(Some(Bus {
                can,
                rx: Deque::new(),
            }))
        });
        // Safety: the handler only touches BUS, ready now.
        unsafe { NVIC::unmask(Interrupt::CAN2_RX0) };
        // Safety: reached once at boot (afterwards the controllers are out of their reset state and
        // `answers` fails above), so this is the only reference to CAN_LINK.
        let link = unsafe { &mut *core::ptr::addr_of_mut!(CAN_LINK) };
        Some(link.write(CanLink {
            port: CanPort::new(ids, None),
            tx: Deque::new(),
        }))
    }

    /// Hands up to two received frames to the device (each may complete a request, as a feature frame
    /// does in one CAN frame: so the player's tick between passes stays on schedule), sends what its port
    /// has queued.
    pub fn poll<F: Flash, P: Pwm, C: Clock, S: ScratchSpace>(
        &mut self,
        device: &mut Device<F, P, C, S>,
    ) {
        for _ in 0..2 {
            let Some(frame) = with_bus(|b| {
                let _ = b.can.enable_non_blocking();
                b.rx.pop_front()
            })
            .flatten() else {
                break;
            };
            let tx = &mut self.tx;
            self.port.on_frame(device, &frame, &mut |f| {
                let _ = tx.push_back(f);
            });
        }
        let tx = &mut self.tx;
        self.port.poll(device.clock().now_us(), &mut |f| {
            let _ = tx.push_back(f);
        });
        while let Some(f) = self.tx.front() {
            let sent = match to_bxcan(f) {
                Some(frame) => with_bus(|b| b.can.transmit(&frame).is_ok()).unwrap_or(true),
                // Not representable (cannot happen for frames CanPort makes): drop it.
                None => true,
            };
            if !sent {
                break;
            }
            self.tx.pop_front();
        }
    }

    /// True while a reply is still going out.
    pub fn is_sending(&self) -> bool {
        self.port.is_sending() || !self.tx.is_empty()
    }
}
