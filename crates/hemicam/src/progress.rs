//! Progress bars on a terminal (nothing when stderr is not one).

use hemicam_live::{Cancel, Pipeline, PipelineReport};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// The process's cancellation token, with the Ctrl-C handler installed (once): the
/// first press stops the pipelines cleanly, a second one exits at once.
pub fn ctrl_c() -> Cancel {
    static TOKEN: std::sync::OnceLock<Cancel> = std::sync::OnceLock::new();
    TOKEN
        .get_or_init(|| {
            let token = Cancel::new();
            let handler = token.clone();
            let _ = ctrlc::set_handler(move || {
                if handler.cancel() {
                    std::process::exit(130);
                }
                eprintln!(
                    "\nhemicam: stopping after the frames in flight (Ctrl-C again to quit now)"
                );
            });
            token
        })
        .clone()
}

/// Runs `pipeline` until Ctrl-C (or its end), with a frame counter on the terminal when
/// `bar`.
pub fn run_pipeline(pipeline: Pipeline<'_>, bar: bool) -> anyhow::Result<PipelineReport> {
    let progress = bar.then(|| FrameProgress::new(pipeline.expected_frames()));
    let tick = |_: u64| {
        if let Some(p) = &progress {
            p.inc();
        }
    };
    let report = pipeline.cancel(&ctrl_c()).on_frame(&tick).run();
    if let Some(p) = &progress {
        p.clear();
    }
    report
}

pub struct Progress {
    bar: ProgressBar,
}

impl Progress {
    pub fn new(total: u64, message: &'static str) -> Self {
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
        bar.set_style(
            ProgressStyle::with_template(
                "{msg:>22} [{bar:40}] {percent:>3}% {elapsed_precise} eta {eta}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_message(message);
        Progress { bar }
    }

    pub fn inc(&self, n: u64) {
        self.bar.inc(n);
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// Frames done and frames per second, with a bar when the total is known.
pub struct FrameProgress {
    bar: ProgressBar,
}

impl FrameProgress {
    pub fn new(total: Option<u64>) -> Self {
        let bar = ProgressBar::with_draw_target(total, ProgressDrawTarget::stderr());
        let template = if total.is_some() {
            "{msg:>10} [{bar:40}] {pos}/{len} frames {per_sec:.1} {elapsed_precise} eta {eta}"
        } else {
            "{msg:>10} {pos} frames {per_sec:.1} {elapsed_precise} (Ctrl-C stops)"
        };
        bar.set_style(
            ProgressStyle::with_template(template)
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_message("stitching");
        FrameProgress { bar }
    }

    pub fn inc(&self) {
        self.bar.inc(1);
    }

    pub fn clear(&self) {
        self.bar.finish_and_clear();
    }
}

/// The demo's stages as progress bars.
pub struct Bars;

impl hemicam_demo::Bars for Bars {
    fn start(&self, label: &'static str, total: u64) -> Box<dyn hemicam_demo::Bar + '_> {
        Box::new(Progress::new(total, label))
    }
}

impl hemicam_demo::Bar for Progress {
    fn inc(&self, n: u64) {
        Progress::inc(self, n);
    }

    fn finish(&self) {
        Progress::finish(self);
    }
}
