//! The marionette controller on an STM32F405: the image a user flashes onto the reference board (pyboard
//! v1.1) and the one CI boots under QEMU `netduinoplus2` (`qemu.sh`). `main` brings the chip up in a safe
//! order and wires its peripherals into the firmware's HAL traits; everything else is the firmware
//! library, as `hil-sim` runs it.
//!
//! Boot order: peripheral clocks; servo pins to their safe state (inputs pulled down: no pulses); the
//! watchdog; the provisioning input; the clock tree (bounded waits, HSI fallback); the microsecond timer;
//! the servo timers (no pulse yet); the table and key store (chip flash, or RAM when the flash controller
//! does not answer); the `Device`, whose player puts the rest pulses into the compare registers, in its
//! provisioning state when the input was held; only then the servo pins to the timers; USART3; CAN2 when it
//! answers. Then the loop: feed the watchdog, hand a few
//! received bytes to the serial port, run the player, serve CAN, send queued bytes, run a flash erase
//! that a `Busy` reply promised once that reply is out, and, when nothing is left to do, sleep (`WFI`)
//! until an interrupt: a received byte (USART3), a CAN frame (FIFO 0), or SysTick, which fires every
//! millisecond so that the player's 20 ms servo frames and the watchdog's feed keep their schedule.
#![no_std]
#![no_main]

mod can;
mod clocks;
mod gpio;
// Shared with build.rs, which reads the constants the image does not.
#[allow(dead_code)]
mod layout;
#[allow(dead_code)]
mod pins;
mod ring;
mod servo;
mod store;
mod time;
mod uart;
mod watchdog;

use core::mem::MaybeUninit;

use cortex_m_rt::{entry, exception, ExceptionFrame};
use marionette_firmware::scratch::Scratch;
use marionette_firmware::{Device, Link, PlayerConfig, SerialPort};
use marionette_protocol::{DeviceInfo, StorageKind, MAX_BOARD_NAME};
use stm32f4::stm32f405 as pac;

const _: () = assert!(pins::BOARD_NAME.len() <= MAX_BOARD_NAME);

/// Serial bytes handled per pass of the main loop. The smallest frame on the wire is 11 bytes (a 9-byte
/// packet, COBS, delimiter), so 16 bytes complete at most two frames: two worst-case feature frames of the
/// largest table (about 0.58 M instructions each, 3.5 ms at 168 MHz: `bench.sh`) fit well inside a 20 ms
/// servo frame.
const READ_PER_PASS: usize = 16;

/// The controller as the board runs it; the program played once lives in CCM.
type Controller = Device<store::Store, servo::Servos, time::Micros, Option<&'static mut Scratch>>;

/// The buffer of programs played once (4.5 KiB), in CCM: SRAM has no room left beside the stack. Only a
/// chip whose flash answers gets it — QEMU has no CCM (and no flash controller), and where the tables live
/// in RAM anyway an upload wears no flash, so the host is told `NoRoom` and uploads.
#[link_section = ".ccmram.scratch"]
static mut SCRATCH: MaybeUninit<Scratch> = MaybeUninit::uninit();

/// The serial port's frame buffers (3 KiB), in `.bss`.
static mut SERIAL_PORT: SerialPort = SerialPort::new();
/// The `Device` (about 7 KiB), outside the stack: built by [`boot`], whose frame is gone before the main
/// loop runs, so the loop's stack holds only what a request needs.
#[link_section = ".uninit.device"]
static mut DEVICE: MaybeUninit<Controller> = MaybeUninit::uninit();
/// The serial link with its transmit queue (2 KiB), outside the stack for the same reason.
#[link_section = ".uninit.serial"]
static mut SERIAL: MaybeUninit<uart::Serial> = MaybeUninit::uninit();

#[entry]
fn main() -> ! {
    let (device, serial, can, watchdog) = boot();
    serve(device, serial, can, watchdog)
}

/// The main loop. Not inlined, and `boot` not either: `main`'s own frame holds neither's temporaries, so
/// the deepest the stack goes is `boot`'s frame or the loop's, not both (`stack.sh` measures it).
#[inline(never)]
fn serve(
    device: &'static mut Controller,
    serial: &'static mut uart::Serial,
    mut can: Option<&'static mut can::CanLink>,
    watchdog: watchdog::Watchdog,
) -> ! {
    // Safety: the only reference to SERIAL_PORT; nothing else (no interrupt) uses it.
    let serial_port = unsafe { &mut *core::ptr::addr_of_mut!(SERIAL_PORT) };
    let mut bytes = [0u8; READ_PER_PASS];
    loop {
        watchdog.feed();
        // A few bytes per pass, then the player: at most two feature frames are scored between servo
        // frames (READ_PER_PASS), so `tick` keeps its 20 ms schedule even on the largest table.
        let n = serial.read(&mut bytes);
        serial_port.feed(device, &bytes[..n], serial);
        device.tick();
        if let Some(can) = can.as_mut() {
            can.poll(device);
        }
        serial.pump();
        // A `Busy` reply promised an erase: run it once that reply has left, on either link.
        if device.erase_due() && !can.as_ref().is_some_and(|c| c.is_sending()) {
            serial.flush();
            device.erase_step();
        }
        // Nothing to do: sleep until an interrupt. A byte that arrives between the check and the WFI waits
        // at most one SysTick (1 ms). The transmitter has no interrupt: the loop never sleeps while it sends.
        if serial.idle() && !device.erase_due() && !can.as_ref().is_some_and(|c| c.is_sending()) {
            cortex_m::asm::wfi();
        }
    }
}

/// Brings the chip up in the order the crate docs give and puts the `Device` in its static. Not inlined,
/// so that its temporaries leave the stack before the main loop runs.
#[inline(never)]
fn boot() -> (
    &'static mut Controller,
    &'static mut uart::Serial,
    Option<&'static mut can::CanLink>,
    watchdog::Watchdog,
) {
    let Some(dp) = pac::Peripherals::take() else {
        safe_reset()
    };
    clocks::enable_peripherals(&dp.RCC);
    gpio::servo_outputs_off();
    let watchdog = watchdog::Watchdog::start(dp.IWDG);
    let provisioning = gpio::provisioning_asserted();
    let clocks = clocks::start(&dp.RCC, &dp.FLASH);
    let micros = time::Micros::start(dp.TIM2, &clocks);
    let servos = servo::Servos::start(dp.TIM3, dp.TIM4, &clocks);
    let store = store::Store::detect(dp.FLASH);
    let storage = store.kind();
    let layout = store.layout();
    // Safety: `boot` runs once, so this is the only reference to SCRATCH; all zeros is a valid empty
    // buffer, written in place so that no 4.5 KiB temporary sits on the stack.
    let scratch = (storage == StorageKind::Flash).then(|| unsafe {
        let slot = &mut *core::ptr::addr_of_mut!(SCRATCH);
        core::ptr::write_bytes(slot.as_mut_ptr(), 0, 1);
        slot.assume_init_mut()
    });
    // Safety: `boot` runs once (Peripherals::take above succeeds only once), so this is the only
    // reference to DEVICE.
    let slot = unsafe { &mut *core::ptr::addr_of_mut!(DEVICE) };
    // Both layouts fit their stores by construction (layout.rs); a failure is a build mistake. Written
    // straight into the static, so that one `Device`-sized temporary at most sits on the stack.
    let device = slot.write(
        Device::with_scratch(
            store,
            servos,
            micros,
            layout,
            PlayerConfig::DEFAULT,
            scratch,
        )
        .unwrap_or_else(|_| safe_reset()),
    );
    // A person held the provisioning input (or QEMU, whose GPIO reads 0): the device takes a key, and
    // unsigned changes until it has one. Otherwise only changes signed with the stored key.
    device.set_provisioning(provisioning);
    // The player has put its rest pulses into the compare registers: the servos may see pulses now.
    gpio::servo_outputs_on();
    gpio::serial_pins();
    gpio::can_pins();
    // Safety: as DEVICE above: `boot` runs once, so this is the only reference to SERIAL.
    let serial_slot = unsafe { &mut *core::ptr::addr_of_mut!(SERIAL) };
    let serial = serial_slot.write(uart::Serial::start(dp.USART3, &clocks));
    start_systick(clocks.core_hz);
    let can = can::CanLink::start(&clocks);
    device.set_info(DeviceInfo {
        board: heapless::String::try_from(pins::BOARD_NAME).unwrap_or_default(),
        core_hz: clocks.core_hz,
        clock: clocks.source,
        storage,
        can: can.is_some(),
        provisioning,
    });
    (device, serial, can, watchdog)
}

/// Wakes the main loop every millisecond (see [`serve`]); the interrupt itself has nothing to do.
fn start_systick(core_hz: u32) {
    // Safety: only `boot` calls this, once; nothing else uses SysTick.
    let mut syst = unsafe { cortex_m::Peripherals::steal() }.SYST;
    syst.set_clock_source(cortex_m::peripheral::syst::SystClkSource::Core);
    syst.set_reload((core_hz / 1000).clamp(2, 0x00FF_FFFF) - 1);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
}

#[exception]
fn SysTick() {}

/// Servo pins back to their safe state, then a reset.
fn safe_reset() -> ! {
    gpio::servo_outputs_off();
    cortex_m::peripheral::SCB::sys_reset()
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    safe_reset()
}

#[exception]
unsafe fn HardFault(_: &ExceptionFrame) -> ! {
    safe_reset()
}
