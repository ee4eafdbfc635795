//! The library's progress reports drawn as an indicatif bar on stderr.

use indicatif::{ProgressBar, ProgressStyle};
use marionette_host::progress::Progress;

/// A bar of demos; cleared when dropped, or left on the screen (its message emptied) when `kept`.
pub struct Bar(ProgressBar, bool);

impl Bar {
    /// A bar drawn with `template` (indicatif's syntax; `{msg}` is the demo at hand or `message`).
    pub fn new(template: &str, message: &str) -> Self {
        let bar = ProgressBar::new(0);
        bar.set_style(
            ProgressStyle::with_template(template)
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.set_message(message.to_string());
        Bar(bar, false)
    }

    /// A bar drawn with `template` that stays on the screen when dropped.
    pub fn kept(template: &str) -> Self {
        let mut bar = Bar::new(template, "");
        bar.1 = true;
        bar
    }

    /// A bar of demos with the one at hand after it.
    pub fn demos() -> Self {
        Bar::new("{spinner} [{bar:40}] {pos}/{len} demos {msg}", "")
    }
}

impl Progress for Bar {
    fn start(&self, total: u64, done: u64) {
        self.0.set_length(total);
        self.0.set_position(done);
    }

    fn describe(&self, what: &str) {
        self.0.set_message(what.to_string());
    }

    fn advance(&self, steps: u64) {
        self.0.inc(steps);
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        if self.1 {
            self.0.set_message("");
            self.0.finish();
        } else {
            self.0.finish_and_clear();
        }
    }
}
