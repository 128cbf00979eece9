//! `opac render` draws a run's policy as an animated GIF or PNG frames; `opac rollout
//! --render` draws a rollout's states ([`RenderFlags`] are the flags the two share).

use std::path::PathBuf;

use anyhow::anyhow;
use clap::Args;

use crate::render::encode::Output;
use crate::render::policy::{render_run, PolicyVideo};
use crate::render::{CameraMode, FrameSize, DEFAULT_SIDE};

/// The picture's flags, shared by `opac render` and `opac rollout --render`.
#[derive(Debug, Args)]
pub struct RenderFlags {
    /// Write one PNG a frame into the folder given as the output, instead of a GIF.
    #[arg(long)]
    pub frames: bool,
    /// Width in pixels (Gymnasium's default).
    #[arg(long, default_value_t = DEFAULT_SIDE)]
    pub width: u32,
    /// Height in pixels (Gymnasium's default).
    #[arg(long, default_value_t = DEFAULT_SIDE)]
    pub height: u32,
    /// Frames a second of the GIF [default: the task's render_fps, one frame a step].
    #[arg(long)]
    pub fps: Option<f64>,
    /// `track` follows the task's body; `gymnasium` is Gymnasium 1.4.0's picture, a
    /// camera that stays where it started.
    #[arg(long, default_value = "track", value_parser = parse_camera)]
    pub camera: CameraMode,
    /// Replace an existing output.
    #[arg(long)]
    pub force: bool,
}

fn parse_camera(name: &str) -> Result<CameraMode, String> {
    CameraMode::from_name(name)
        .ok_or_else(|| format!("'{name}' is not a camera: gymnasium or track"))
}

impl RenderFlags {
    /// The checked frame size.
    pub fn size(&self) -> anyhow::Result<FrameSize> {
        FrameSize::new(self.width, self.height)
            .map_err(|e| anyhow!("--{}", e.to_string().replacen("a ", "", 1)))
    }

    /// The output at `path`: a folder of frames with `--frames`, else a GIF.
    pub fn output(&self, path: PathBuf) -> Output {
        if self.frames {
            Output::Frames(path)
        } else {
            Output::Gif(path)
        }
    }
}

/// Flags of `opac render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// A run folder written by `opac train`.
    #[arg(long)]
    pub run: PathBuf,
    /// Episodes, one after another.
    #[arg(long, default_value_t = 1)]
    pub episodes: usize,
    /// Seed of the episodes [default: the run's seed, so the first is `opac eval`'s first].
    #[arg(long)]
    pub seed: Option<u64>,
    /// The checkpoint's step; a run keeps only its latest, which is the default.
    #[arg(long)]
    pub step: Option<usize>,
    /// The GIF (or, with --frames, the folder) [default: RUN/policy.gif, or RUN/frames].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// The picture.
    #[command(flatten)]
    pub picture: RenderFlags,
}

/// Runs `opac render`.
pub fn run(args: RenderArgs) -> anyhow::Result<()> {
    let size = args.picture.size()?;
    let default_name = if args.picture.frames {
        "frames"
    } else {
        "policy.gif"
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.run.join(default_name));
    let video = PolicyVideo {
        episodes: args.episodes,
        seed: args.seed,
        step: args.step,
        size,
        mode: args.picture.camera,
        fps: args.picture.fps,
        output: args.picture.output(out.clone()),
        replace: args.picture.force,
    };
    let bar = (!args.quiet).then(|| crate::cli::progress::Bar::stderr("frames"));
    let silent = crate::progress::Silent;
    let progress: &dyn crate::progress::Progress = match &bar {
        Some(b) => b,
        None => &silent,
    };
    let report = render_run(&args.run, &video, progress)?;
    if let Some(b) = &bar {
        b.clear();
    }
    let returns: Vec<String> = report.returns.iter().map(|r| format!("{r:.1}")).collect();
    let episodes = match report.returns.len() {
        1 => format!(
            "1 episode of {} steps, return {}",
            report.lengths[0], returns[0]
        ),
        n => format!(
            "{n} episodes of {} steps, returns {}",
            join(&report.lengths),
            returns.join(", ")
        ),
    };
    println!(
        "{}: {} at step {}, {episodes}; {} frames at {} a second, {}x{}",
        out.display(),
        report.task,
        report.step,
        report.frames_written,
        report.fps,
        size.width(),
        size.height()
    );
    Ok(())
}

fn join(values: &[usize]) -> String {
    let parts: Vec<String> = values.iter().map(|v| v.to_string()).collect();
    parts.join(", ")
}
