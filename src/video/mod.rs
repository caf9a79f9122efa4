//! Videos of trajectories from RGB frames: MP4 through the system `ffmpeg` (raw RGB piped to its
//! stdin) when it is installed, else an animated GIF encoded in Rust (`gif` crate); and single
//! PNG frames. Every file goes through [`AtomicOutput`]. [`frame_clock`] says which simulated
//! state each frame shows.
//!
//! ffmpeg's failures are caught three ways: a write error on its input pipe (it stopped
//! reading), a non-zero exit status, and a check of the finished file ([`mp4::check`]:
//! complete box structure and the number of frames sent), since ffmpeg exits 0 on a full disk
//! with a truncated file. On any of them the target is left as it was.

use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use crate::io::{AtomicOutput, IoError};

pub mod frame_clock;
pub mod mp4;

/// Whether an `ffmpeg` executable can be started.
pub fn ffmpeg_available() -> bool {
    Command::new("ffmpeg")
        .arg("-version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// While ffmpeg reads frames from a pipe, SIGPIPE is ignored, so an encoder that dies makes the
/// next write fail with an error marvel reports instead of ending marvel silently (`main`
/// restores the default action for stdout's sake). The previous action comes back on drop.
struct SigpipeIgnored {
    previous: libc::sighandler_t,
}

impl SigpipeIgnored {
    fn new() -> SigpipeIgnored {
        // SAFETY: changes the disposition of SIGPIPE only; restored in Drop.
        let previous = unsafe { libc::signal(libc::SIGPIPE, libc::SIG_IGN) };
        SigpipeIgnored { previous }
    }
}

impl Drop for SigpipeIgnored {
    fn drop(&mut self) {
        if self.previous != libc::SIG_ERR {
            // SAFETY: puts back the disposition read in `new`.
            unsafe {
                libc::signal(libc::SIGPIPE, self.previous);
            }
        }
    }
}

/// The first line ffmpeg wrote to its standard error, after it has exited.
fn first_stderr_line(child: &mut Child) -> String {
    let mut text = String::new();
    if let Some(mut err) = child.stderr.take() {
        let _ = err.read_to_string(&mut text);
    }
    text.lines()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("no message")
        .to_string()
}

enum Encoder {
    Ffmpeg {
        child: Child,
        stdin: Option<ChildStdin>,
        _sigpipe: SigpipeIgnored,
    },
    Gif(Box<gif::Encoder<BufWriter<std::fs::File>>>),
}

/// A video being written, one RGB frame (top row first) at a time.
pub struct VideoWriter {
    encoder: Encoder,
    out: AtomicOutput,
    width: usize,
    height: usize,
    fps: f64,
    frames: usize,
}

fn werr(path: &Path, message: impl Into<String>) -> IoError {
    IoError::Write {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

impl VideoWriter {
    /// Starts a video at `path`: MP4 (H.264) when the name ends in `.mp4` and ffmpeg is
    /// installed, else an animated GIF. Returns the writer and the path that will be written
    /// (an `.mp4` request without ffmpeg becomes the same name with `.gif`).
    pub fn create(
        path: &Path,
        width: usize,
        height: usize,
        fps: f64,
    ) -> Result<(VideoWriter, PathBuf), IoError> {
        if !(fps.is_finite() && fps > 0.0) {
            return Err(werr(path, format!("frame rate {fps} must be positive")));
        }
        let want_mp4 = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("mp4"));
        let use_ffmpeg = want_mp4 && ffmpeg_available();
        let target = if want_mp4 && !use_ffmpeg {
            path.with_extension("gif")
        } else {
            path.to_path_buf()
        };
        let out = AtomicOutput::new(&target)?;
        let encoder = if use_ffmpeg {
            let sigpipe = SigpipeIgnored::new();
            let mut child = Command::new("ffmpeg")
                .args([
                    "-hide_banner",
                    "-loglevel",
                    "error",
                    "-y",
                    "-f",
                    "rawvideo",
                    "-pix_fmt",
                    "rgb24",
                ])
                .args([
                    "-s",
                    &format!("{width}x{height}"),
                    "-r",
                    &format!("{fps}"),
                    "-i",
                    "-",
                ])
                .args([
                    "-vf",
                    "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                    "-c:v",
                    "libx264",
                    "-pix_fmt",
                    "yuv420p",
                ])
                .args(["-movflags", "+faststart", "-f", "mp4"])
                .arg(out.temp_path())
                .stdin(Stdio::piped())
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .map_err(|e| werr(&target, format!("cannot start ffmpeg: {e}")))?;
            let stdin = child.stdin.take();
            Encoder::Ffmpeg {
                child,
                stdin,
                _sigpipe: sigpipe,
            }
        } else {
            if width > u16::MAX as usize || height > u16::MAX as usize {
                return Err(werr(
                    &target,
                    "GIF frames are at most 65535 pixels per side",
                ));
            }
            let file =
                std::fs::File::create(out.temp_path()).map_err(|e| werr(&target, e.to_string()))?;
            let mut enc = gif::Encoder::new(BufWriter::new(file), width as u16, height as u16, &[])
                .map_err(|e| werr(&target, e.to_string()))?;
            enc.set_repeat(gif::Repeat::Infinite)
                .map_err(|e| werr(&target, e.to_string()))?;
            Encoder::Gif(Box::new(enc))
        };
        Ok((
            VideoWriter {
                encoder,
                out,
                width,
                height,
                fps,
                frames: 0,
            },
            target,
        ))
    }

    /// Appends one frame: `width * height * 3` bytes of RGB, top row first.
    pub fn push(&mut self, rgb: &[u8]) -> Result<(), IoError> {
        let target = self.out.target().to_path_buf();
        if rgb.len() != self.width * self.height * 3 {
            return Err(werr(
                &target,
                format!(
                    "frame has {} bytes, expected {}",
                    rgb.len(),
                    self.width * self.height * 3
                ),
            ));
        }
        match &mut self.encoder {
            Encoder::Ffmpeg { child, stdin, .. } => {
                let pipe = stdin
                    .as_mut()
                    .ok_or_else(|| werr(&target, "ffmpeg's input is closed"))?;
                if let Err(e) = pipe.write_all(rgb) {
                    *stdin = None;
                    let status = child
                        .wait()
                        .map(|s| s.to_string())
                        .unwrap_or_else(|w| w.to_string());
                    let text = first_stderr_line(child);
                    return Err(werr(
                        &target,
                        format!(
                            "ffmpeg stopped reading frames after {} ({e}; {status}): {text}; the file was not changed",
                            self.frames
                        ),
                    ));
                }
            }
            Encoder::Gif(enc) => {
                let mut frame =
                    gif::Frame::from_rgb_speed(self.width as u16, self.height as u16, rgb, 10);
                frame.delay = (100.0 / self.fps).round().max(1.0) as u16;
                enc.write_frame(&frame)
                    .map_err(|e| werr(&target, e.to_string()))?;
            }
        }
        self.frames += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Finishes encoding and renames the video into place.
    pub fn finish(self) -> Result<(), IoError> {
        let target = self.out.target().to_path_buf();
        match self.encoder {
            Encoder::Ffmpeg {
                mut child, stdin, ..
            } => {
                drop(stdin);
                let status = child.wait().map_err(|e| werr(&target, e.to_string()))?;
                if !status.success() {
                    let text = first_stderr_line(&mut child);
                    return Err(werr(
                        &target,
                        format!("ffmpeg failed ({status}): {text}; the file was not changed"),
                    ));
                }
                mp4::check(self.out.temp_path(), self.frames).map_err(|e| {
                    werr(
                        &target,
                        format!(
                            "ffmpeg exited successfully but its video is incomplete: {e}; the file was not changed"
                        ),
                    )
                })?;
            }
            Encoder::Gif(enc) => {
                let writer = enc.into_inner().map_err(|e| werr(&target, e.to_string()))?;
                let file = writer
                    .into_inner()
                    .map_err(|e| werr(&target, e.to_string()))?;
                file.sync_all().map_err(|e| werr(&target, e.to_string()))?;
            }
        }
        self.out.commit()
    }
}

/// Writes one RGB frame (top row first) as a PNG file.
pub fn write_png(path: &Path, width: usize, height: usize, rgb: &[u8]) -> Result<(), IoError> {
    let out = AtomicOutput::new(path)?;
    {
        let file = std::fs::File::create(out.temp_path()).map_err(|e| werr(path, e.to_string()))?;
        let mut enc = png::Encoder::new(BufWriter::new(file), width as u32, height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(|e| werr(path, e.to_string()))?;
        w.write_image_data(rgb)
            .map_err(|e| werr(path, e.to_string()))?;
        w.finish().map_err(|e| werr(path, e.to_string()))?;
    }
    out.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(w: usize, h: usize, k: u8) -> Vec<u8> {
        (0..w * h * 3).map(|i| (i as u8).wrapping_mul(k)).collect()
    }

    #[test]
    fn gif_with_frames_is_written_and_decodes_to_the_same_size() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("v.gif");
        let (mut v, target) = VideoWriter::create(&p, 16, 8, 25.0).unwrap();
        assert_eq!(target, p);
        for k in 0..3 {
            v.push(&frame(16, 8, k + 1)).unwrap();
        }
        v.finish().unwrap();
        let mut dec = gif::DecodeOptions::new()
            .read_info(std::fs::File::open(&p).unwrap())
            .unwrap();
        assert_eq!((dec.width(), dec.height()), (16, 8));
        let mut n = 0;
        while dec.read_next_frame().unwrap().is_some() {
            n += 1;
        }
        assert_eq!(n, 3);
    }

    #[test]
    fn wrong_frame_size_is_refused_and_nothing_is_left() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("v.gif");
        let (mut v, _) = VideoWriter::create(&p, 4, 4, 10.0).unwrap();
        assert!(v.push(&[0u8; 5]).is_err());
        drop(v);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn mp4_through_ffmpeg_when_installed() {
        if !ffmpeg_available() {
            eprintln!("ffmpeg not installed; the GIF fallback is tested above");
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("v.mp4");
        let (mut v, target) = VideoWriter::create(&p, 15, 9, 30.0).unwrap();
        assert_eq!(target, p);
        for k in 0..5 {
            v.push(&frame(15, 9, k + 1)).unwrap();
        }
        v.finish().unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert!(
            bytes.len() > 100 && &bytes[4..8] == b"ftyp",
            "an MP4 container"
        );
    }
}
