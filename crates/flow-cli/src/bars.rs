//! Progress bars for flow-net's long calls ([`flow_net::progress::Progress`]): one bar
//! per task on standard error, its status beside it; notes printed above it.

use flow_net::progress::Progress;
use std::sync::Mutex;

/// Draws each task as an indicatif bar.
#[derive(Debug, Default)]
pub struct Bars {
    bar: Mutex<Option<indicatif::ProgressBar>>,
}

impl Bars {
    fn with(&self, f: impl FnOnce(&mut Option<indicatif::ProgressBar>)) {
        let mut bar = self
            .bar
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        f(&mut bar);
    }
}

impl Progress for Bars {
    fn begin(&self, what: &str, len: u64) {
        let bar = indicatif::ProgressBar::new(len);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} {msg} ({eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar.set_prefix(what.to_string());
        self.with(|b| *b = Some(bar));
    }
    fn at(&self, pos: u64, status: &str) {
        self.with(|b| {
            if let Some(b) = b {
                b.set_position(pos);
                b.set_message(status.to_string());
            }
        });
    }
    fn end(&self) {
        self.with(|b| {
            if let Some(b) = b.take() {
                b.finish_and_clear();
            }
        });
    }
    fn note(&self, line: &str) {
        // A hidden bar (standard error not a terminal) prints no lines of its own.
        self.with(|b| match b {
            Some(b) if !b.is_hidden() => b.println(line),
            _ => eprintln!("{line}"),
        });
    }
}
