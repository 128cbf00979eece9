//! Frames to files: an animated GIF, or one PNG a frame in a folder.
//!
//! Both are written beside their final name and renamed into place only when complete,
//! so a failure or a kill leaves any earlier file as it was; an existing output is
//! replaced only when asked ([`Output::check`]; the GIF through [`crate::atomic_file`]).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use super::{FrameSize, RenderError};
use crate::atomic_file::write_atomic_with;

/// NeuQuant's sampling factor for a GIF's per-frame palette (1 best, 30 fastest); 10 is
/// the gif crate's own suggestion.
pub const GIF_QUANTISER_SPEED: i32 = 10;

/// Players show GIF delays below 2/100 s as 10/100 s, so no frame is shorter.
const GIF_MIN_DELAY_CS: f64 = 2.0;

/// The largest frame rate taken: above it a GIF keeps so few frames that the animation
/// would mislead, and PNG frames carry no rate at all.
pub const MAX_FPS: f64 = 1000.0;

/// How frames at `fps` a second go into a GIF, whose delays are whole hundredths of a
/// second of at least 2 (`GIF_MIN_DELAY_CS`): every `keep_every`-th frame is kept, shown
/// for `delay_cs` hundredths. The smallest `keep_every` whose delay is at least 2/100 s
/// is taken, or a slightly larger one (up to 4 more) whose delay is exact, so that the
/// animation runs at the rate asked for: Hopper-v5 at 125 a second keeps every 5th frame
/// for 4/100 s each, exactly real time.
pub fn gif_timing(fps: f64) -> (usize, u16) {
    let delay = |k: usize| k as f64 * 100.0 / fps;
    let first = (1..)
        .find(|&k| delay(k) >= GIF_MIN_DELAY_CS - 1e-9)
        .unwrap();
    let exact = (first..first + 5).find(|&k| (delay(k) - delay(k).round()).abs() < 1e-6);
    let keep = exact.unwrap_or(first);
    (keep, delay(keep).round() as u16)
}

/// Where the frames go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Output {
    /// An animated GIF at this path.
    Gif(PathBuf),
    /// A folder of `frame-000000.png`, `frame-000001.png`, ... at this path.
    Frames(PathBuf),
}

impl Output {
    /// The final path.
    pub fn path(&self) -> &Path {
        match self {
            Output::Gif(p) | Output::Frames(p) => p,
        }
    }

    /// Refuses an existing output unless `replace`; call before any work is spent.
    pub fn check(&self, replace: bool) -> Result<(), RenderError> {
        let path = self.path();
        let parent = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        if !parent.is_dir() {
            return Err(RenderError::Input(format!(
                "cannot write {}: {} is not a folder",
                path.display(),
                parent.display()
            )));
        }
        if path.exists() && !replace {
            return Err(RenderError::Input(format!(
                "{} exists; pass --force to replace it",
                path.display()
            )));
        }
        if path.is_dir() != matches!(self, Output::Frames(_)) && path.exists() {
            let (is, want) = match self {
                Output::Gif(_) => ("a folder", "a GIF file"),
                Output::Frames(_) => ("a file", "a folder of PNG frames"),
            };
            return Err(RenderError::Input(format!(
                "{} is {is}, and would be replaced by {want}; remove it first",
                path.display()
            )));
        }
        Ok(())
    }

    /// Writes the frames that `produce` hands to its sink, at `fps` a second (for a GIF),
    /// then moves them into place (replacing an existing output only if `replace`).
    /// Returns what `produce` returns and the number of frames written.
    pub fn write<T>(
        &self,
        size: FrameSize,
        fps: f64,
        replace: bool,
        produce: impl FnOnce(&mut dyn FnMut(&[u8]) -> Result<(), RenderError>) -> Result<T, RenderError>,
    ) -> Result<(T, usize), RenderError> {
        self.check(replace)?;
        match self {
            Output::Gif(path) => write_gif(path, size, fps, produce),
            Output::Frames(path) => {
                let temporary = temporary_beside(path);
                let moved = write_frames(&temporary, size, produce)
                    .and_then(|done| {
                        move_into_place(&temporary, path, replace)?;
                        Ok(done)
                    })
                    .map_err(|e| match e {
                        // The temporary name means nothing to the user: name the output.
                        RenderError::Io { source, .. } => RenderError::Io {
                            path: format!("writing {}", path.display()),
                            source,
                        },
                        other => other,
                    });
                if moved.is_err() {
                    let _ = std::fs::remove_dir_all(&temporary);
                }
                moved
            }
        }
    }
}

fn io_error(path: &Path) -> impl Fn(std::io::Error) -> RenderError + '_ {
    move |source| RenderError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// `DIR/.NAME.tmp-PID`, the folder of frames before it is complete: beside the output, so
/// that the rename stays on one file system.
fn temporary_beside(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "frames".into());
    let parent = path.parent().unwrap_or(Path::new(""));
    parent.join(format!(".{name}.tmp-{}", std::process::id()))
}

fn move_into_place(temporary: &Path, path: &Path, replace: bool) -> Result<(), RenderError> {
    if replace && path.is_dir() {
        // A folder cannot be renamed over a non-empty one: set the old one aside first.
        let old = temporary.with_extension("old");
        std::fs::rename(path, &old).map_err(io_error(path))?;
        std::fs::rename(temporary, path).map_err(io_error(path))?;
        std::fs::remove_dir_all(&old).map_err(io_error(&old))?;
        return Ok(());
    }
    std::fs::rename(temporary, path).map_err(io_error(path))
}

/// Streams the GIF through [`write_atomic_with`]. Every error raised inside is a
/// [`RenderError`] carried through the writer's `io::Error` and taken out again; the
/// others are the atomic write's own (creating, syncing, renaming the file).
fn write_gif<T>(
    path: &Path,
    size: FrameSize,
    fps: f64,
    produce: impl FnOnce(&mut dyn FnMut(&[u8]) -> Result<(), RenderError>) -> Result<T, RenderError>,
) -> Result<(T, usize), RenderError> {
    let io_failure = |source| RenderError::Io {
        path: format!("writing {}", path.display()),
        source,
    };
    let gif_error = |e: gif::EncodingError| match e {
        gif::EncodingError::Io(source) => io_failure(source),
        other => RenderError::Draw(format!("encoding the GIF: {other}")),
    };
    let (w, h) = (size.width() as u16, size.height() as u16);
    let (keep_every, delay) = gif_timing(fps);
    let mut outcome = None;
    let written = write_atomic_with(path, |out| {
        let carried = std::io::Error::other;
        let mut encoder = gif::Encoder::new(out, w, h, &[]).map_err(|e| carried(gif_error(e)))?;
        encoder
            .set_repeat(gif::Repeat::Infinite)
            .map_err(|e| carried(gif_error(e)))?;
        let (mut seen, mut kept) = (0usize, 0usize);
        let done = produce(&mut |rgb: &[u8]| {
            check_frame(size, rgb);
            if seen.is_multiple_of(keep_every) {
                let mut frame = gif::Frame::from_rgb_speed(w, h, rgb, GIF_QUANTISER_SPEED);
                frame.delay = delay;
                encoder.write_frame(&frame).map_err(gif_error)?;
                kept += 1;
            }
            seen += 1;
            Ok(())
        })
        .map_err(carried)?;
        // The trailer.
        encoder.into_inner().map_err(|e| carried(io_failure(e)))?;
        outcome = Some((done, kept));
        Ok(())
    });
    match written {
        Ok(()) => Ok(outcome.expect("set when the write succeeds")),
        Err(e)
            if e.source
                .get_ref()
                .is_some_and(|inner| inner.is::<RenderError>()) =>
        {
            Err(*e
                .source
                .into_inner()
                .and_then(|inner| inner.downcast::<RenderError>().ok())
                .expect("checked by the guard"))
        }
        Err(e) => Err(io_failure(e.source)),
    }
}

fn write_frames<T>(
    temporary: &Path,
    size: FrameSize,
    produce: impl FnOnce(&mut dyn FnMut(&[u8]) -> Result<(), RenderError>) -> Result<T, RenderError>,
) -> Result<(T, usize), RenderError> {
    std::fs::create_dir(temporary).map_err(io_error(temporary))?;
    let mut written = 0usize;
    let done = produce(&mut |rgb: &[u8]| {
        check_frame(size, rgb);
        let path = temporary.join(frame_name(written));
        let file = File::create(&path).map_err(io_error(&path))?;
        let mut out = BufWriter::new(file);
        write_png(&mut out, size, rgb).map_err(io_error(&path))?;
        out.flush().map_err(io_error(&path))?;
        written += 1;
        Ok(())
    })?;
    Ok((done, written))
}

/// The name of frame `index` in a folder of frames: `frame-000042.png`.
pub fn frame_name(index: usize) -> String {
    format!("frame-{index:06}.png")
}

fn check_frame(size: FrameSize, rgb: &[u8]) {
    assert_eq!(rgb.len(), size.rgb_len(), "a frame of {size:?} in RGB");
}

/// Writes one 8-bit RGB frame as a PNG.
pub fn write_png(out: &mut impl Write, size: FrameSize, rgb: &[u8]) -> std::io::Result<()> {
    let mut encoder = png::Encoder::new(out, size.width(), size.height());
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let to_io = |e: png::EncodingError| match e {
        png::EncodingError::IoError(e) => e,
        other => std::io::Error::other(other.to_string()),
    };
    let mut writer = encoder.write_header().map_err(to_io)?;
    writer.write_image_data(rgb).map_err(to_io)?;
    writer.finish().map_err(to_io)
}

/// Reads an 8-bit RGB PNG: its size and pixels (rows top to bottom).
pub fn read_png(path: &Path) -> Result<(FrameSize, Vec<u8>), RenderError> {
    let file = File::open(path).map_err(io_error(path))?;
    let bad = |why: String| RenderError::Input(format!("{}: {why}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .map_err(|e| bad(e.to_string()))?;
    let mut pixels = vec![0; reader.output_buffer_size()];
    let info = reader
        .next_frame(&mut pixels)
        .map_err(|e| bad(e.to_string()))?;
    if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
        return Err(bad(format!(
            "{:?} at {:?} bits, not 8-bit RGB",
            info.color_type, info.bit_depth
        )));
    }
    pixels.truncate(info.buffer_size());
    Ok((FrameSize::new(info.width, info.height)?, pixels))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gif_timing_keeps_real_time_where_whole_hundredths_allow() {
        // InvertedPendulum, HalfCheetah: every frame, 4 and 5 hundredths.
        assert_eq!(gif_timing(25.0), (1, 4));
        assert_eq!(gif_timing(20.0), (1, 5));
        // Hopper, Walker2d at 125 a second: 2.4 hundredths for every 3rd frame would round
        // to 2 (20% fast); every 5th for exactly 4.
        assert_eq!(gif_timing(125.0), (5, 4));
        // Humanoid's 67 a second has no exact delay near 2 hundredths: every 2nd, 3.
        assert_eq!(gif_timing(67.0), (2, 3));
        // 50 a second: every frame, the shortest delay players honour.
        assert_eq!(gif_timing(50.0), (1, 2));
    }

    #[test]
    fn png_round_trips() {
        let size = FrameSize::new(3, 2).unwrap();
        let rgb: Vec<u8> = (0..18).collect();
        let dir = std::env::temp_dir().join(format!("opac-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("x.png");
        let mut file = File::create(&path).unwrap();
        write_png(&mut file, size, &rgb).unwrap();
        drop(file);
        let (read_size, read) = read_png(&path).unwrap();
        assert_eq!((read_size, read), (size, rgb));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A failure while drawing leaves the earlier output as it was and nothing beside it;
    /// a success replaces it (with `replace`).
    #[test]
    fn a_failed_write_keeps_the_old_output_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("opac-encode-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let size = FrameSize::new(4, 2).unwrap();
        let frame = vec![200u8; size.rgb_len()];
        let listing = || {
            let mut names: Vec<String> = std::fs::read_dir(&dir)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            names.sort();
            names
        };
        for output in [
            Output::Gif(dir.join("a.gif")),
            Output::Frames(dir.join("frames")),
        ] {
            let (_, n) = output
                .write(size, 25.0, false, |sink| {
                    sink(&frame)?;
                    sink(&frame)
                })
                .unwrap();
            assert_eq!(n, 2);
            let before = listing();
            let old = std::fs::read(output.path()).ok();
            let failed = output.write(size, 25.0, true, |sink| {
                sink(&frame)?;
                Err::<(), _>(RenderError::Draw("the third frame".into()))
            });
            match failed {
                Err(RenderError::Draw(why)) => assert_eq!(why, "the third frame"),
                other => panic!("{output:?}: {other:?}"),
            }
            assert_eq!(listing(), before, "{output:?}");
            assert_eq!(std::fs::read(output.path()).ok(), old);
            let (_, n) = output.write(size, 25.0, true, |sink| sink(&frame)).unwrap();
            assert_eq!(n, 1);
            assert_eq!(listing(), before, "{output:?}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
