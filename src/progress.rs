//! Progress bars on stderr (indicatif), hidden with `--quiet` or when stderr is no terminal;
//! notes unless `--quiet`; each stage's decisions with `--verbose`.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// How much the run tells the person at the terminal.
#[derive(Debug, Clone, Copy, Default)]
pub struct Ui {
    pub quiet: bool,
    /// Also log what each stage decided (`--verbose`).
    pub verbose: bool,
}

impl Ui {
    /// A bar of `len` steps labelled `stage`.
    pub fn bar(&self, len: u64, stage: &str) -> ProgressBar {
        let target = if self.quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        };
        let bar = ProgressBar::with_draw_target(Some(len), target);
        bar.set_style(
            ProgressStyle::with_template("{prefix:>16} [{bar:30}] {pos}/{len} {msg}")
                .expect("static template")
                .progress_chars("=> "),
        );
        bar.set_prefix(stage.to_string());
        bar
    }

    /// A line about a stage's decision, with `--verbose` only.
    pub fn detail(&self, line: &str) {
        if self.verbose && !self.quiet {
            eprintln!("  {line}");
        }
    }

    /// A command's answer on stdout (a comparison's figures), unless quiet: the files it
    /// wrote hold it too.
    pub fn say(&self, line: &str) {
        if !self.quiet {
            println!("{line}");
        }
    }

    /// A line for the person, unless quiet.
    pub fn note(&self, line: &str) {
        if !self.quiet {
            eprintln!("{line}");
        }
    }
}
