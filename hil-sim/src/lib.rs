//! The emulated controller and marionette (filled by the device-side and marionette issues).
