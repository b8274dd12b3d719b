//! The progress bar style shared by long-running commands (synthesis,
//! evaluation); the trainer has its own bar with loss terms.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `len` items named `unit`, with elapsed time, rate and ETA,
/// drawn on stderr.
pub fn bar(len: u64, prefix: &str, unit: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} {prefix} [{{elapsed_precise}}] {{bar:40}} {{pos}}/{{len}} {unit} \
             ({{per_sec}}, ETA {{eta}}) {{msg}}"
        ))
        .expect("a valid progress template"),
    );
    bar
}
