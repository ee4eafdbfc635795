//! Video input and output: YUV4MPEG2 (`.y4m`, what ffmpeg writes) and folders of numbered PNG frames.
//!
//! Frames keep the file's own layout (planar Y'CbCr with its chroma subsampling, or RGB) so that reading
//! costs one copy; [`Frame::downsample_rgb`] turns a frame straight into the small RGB image the saliency
//! model works on, without a full-resolution RGB intermediate.

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};

use super::frame::check_frame_size;
pub use super::frame::{rgb_to_yuv, Frame, Pixels, VideoInfo, VideoSource, MAX_FRAME_PIXELS};
pub use super::png_folder::{decode_png, encode_png, read_png, write_png, PngFolder};
use super::VideoError;

/// Opens a `.y4m` file or a folder of PNG frames (at `png_fps` frames a second).
pub fn open(path: &Path, png_fps: f64) -> Result<Box<dyn VideoSource>, VideoError> {
    if path.is_dir() {
        Ok(Box::new(PngFolder::open(path, png_fps)?))
    } else {
        let f = File::open(path).map_err(|e| VideoError::caused(path, None, "opening", e))?;
        Ok(Box::new(Y4mReader::new(path, BufReader::new(f))?))
    }
}

/// Chroma layout named by a Y4M `C` tag: (sx, sy, monochrome, full range by default).
fn colour_space(tag: &str) -> Option<(u32, u32, bool, bool)> {
    Some(match tag {
        "420jpeg" => (1, 1, false, true),
        "420" | "420mpeg2" | "420paldv" => (1, 1, false, false),
        "422" => (1, 0, false, false),
        "444" => (0, 0, false, false),
        "mono" => (0, 0, true, false),
        _ => return None,
    })
}

/// Reads YUV4MPEG2 streams: 8-bit 4:2:0 (jpeg, mpeg2, paldv siting), 4:2:2, 4:4:4 and mono.
pub struct Y4mReader<R> {
    path: PathBuf,
    input: R,
    info: VideoInfo,
    sx: u32,
    sy: u32,
    mono: bool,
    full_range: bool,
    frame: usize,
    line: Vec<u8>,
}

impl<R: BufRead> Y4mReader<R> {
    /// Parses the stream header; `path` names the input in errors.
    pub fn new(path: &Path, mut input: R) -> Result<Self, VideoError> {
        let err = |what: String| VideoError::new(path, None, what);
        let mut line = Vec::new();
        input
            .read_until(b'\n', &mut line)
            .map_err(|e| VideoError::caused(path, None, "reading the header", e))?;
        if line.last() != Some(&b'\n') {
            return Err(err("not a YUV4MPEG2 file: no complete header line".into()));
        }
        // ASCII, not merely UTF-8: the tags below are split after their first byte.
        let text = std::str::from_utf8(&line[..line.len() - 1])
            .ok()
            .filter(|t| t.is_ascii())
            .ok_or_else(|| err("header is not ASCII".into()))?;
        let mut fields = text.split(' ');
        if fields.next() != Some("YUV4MPEG2") {
            return Err(err(
                "not a YUV4MPEG2 file: header does not start with \"YUV4MPEG2 \"".into(),
            ));
        }
        let (mut w, mut h, mut fps) = (None, None, None);
        let mut cs = colour_space("420jpeg").expect("known tag");
        let mut range = None;
        for f in fields.filter(|f| !f.is_empty()) {
            let (tag, val) = f.split_at(1);
            match tag {
                "W" => w = val.parse::<usize>().ok().filter(|&v| v > 0),
                "H" => h = val.parse::<usize>().ok().filter(|&v| v > 0),
                "F" => {
                    let (n, d) = val.split_once(':').ok_or_else(|| err(format!("bad frame rate {f:?}")))?;
                    let (n, d) = (n.parse::<f64>(), d.parse::<f64>());
                    match (n, d) {
                        (Ok(n), Ok(d)) if n > 0.0 && d > 0.0 => fps = Some(n / d),
                        _ => return Err(err(format!("bad frame rate {f:?}"))),
                    }
                }
                "C" => {
                    cs = colour_space(val).ok_or_else(|| {
                        err(format!("unsupported colour space {val:?} (8-bit 420jpeg, 420, 420mpeg2, 420paldv, 422, 444, mono are read)"))
                    })?
                }
                "I" if val != "p" && val != "?" => {
                    return Err(err(format!("interlaced video ({f}) is not supported")));
                }
                "X" => match val {
                    "COLORRANGE=FULL" => range = Some(true),
                    "COLORRANGE=LIMITED" => range = Some(false),
                    _ => {}
                },
                _ => {}
            }
        }
        let width = w.ok_or_else(|| err("header has no valid width (W)".into()))?;
        let height = h.ok_or_else(|| err("header has no valid height (H)".into()))?;
        let fps = fps.ok_or_else(|| err("header has no frame rate (F)".into()))?;
        check_frame_size(width, height).map_err(err)?;
        let (sx, sy, mono, full) = cs;
        Ok(Y4mReader {
            path: path.to_path_buf(),
            input,
            info: VideoInfo { width, height, fps },
            sx,
            sy,
            mono,
            full_range: range.unwrap_or(full),
            frame: 0,
            line,
        })
    }

    fn read_plane(&mut self, buf: &mut Vec<u8>, len: usize, plane: &str) -> Result<(), VideoError> {
        // Grows with the bytes actually there (a reused buffer keeps its capacity), so a header that
        // claims more than the file holds costs no more memory than the file.
        buf.clear();
        let got = (&mut self.input)
            .take(len as u64)
            .read_to_end(buf)
            .map_err(|e| VideoError::caused(&self.path, Some(self.frame), "reading", e))?;
        if got < len {
            return Err(VideoError::new(
                &self.path,
                Some(self.frame),
                format!("truncated: the {plane} plane has {got} of {len} bytes"),
            ));
        }
        Ok(())
    }
}

impl<R: BufRead> VideoSource for Y4mReader<R> {
    fn info(&self) -> &VideoInfo {
        &self.info
    }

    fn read_frame(&mut self, frame: &mut Frame) -> Result<bool, VideoError> {
        self.line.clear();
        let n = self
            .input
            .read_until(b'\n', &mut self.line)
            .map_err(|e| VideoError::caused(&self.path, Some(self.frame), "reading", e))?;
        if n == 0 {
            return Ok(false);
        }
        if !self.line.starts_with(b"FRAME") || self.line.last() != Some(&b'\n') {
            let shown = String::from_utf8_lossy(&self.line[..self.line.len().min(16)]).into_owned();
            let what = if self.line.last() != Some(&b'\n') {
                format!("truncated: incomplete frame header {shown:?}")
            } else {
                format!("bad frame header {shown:?}, expected \"FRAME\"")
            };
            return Err(VideoError::new(&self.path, Some(self.frame), what));
        }
        let (w, h) = (self.info.width, self.info.height);
        let (cw, ch) = (
            (w + (1 << self.sx) - 1) >> self.sx,
            (h + (1 << self.sy) - 1) >> self.sy,
        );
        let mut planes = match std::mem::replace(&mut frame.pixels, Pixels::Rgb(Vec::new())) {
            Pixels::Yuv { y, u, v, .. } => (y, u, v),
            Pixels::Rgb(_) => Default::default(),
        };
        self.read_plane(&mut planes.0, w * h, "Y")?;
        if self.mono {
            planes.1.clear();
            planes.2.clear();
        } else {
            self.read_plane(&mut planes.1, cw * ch, "Cb")?;
            self.read_plane(&mut planes.2, cw * ch, "Cr")?;
        }
        *frame = Frame {
            width: w,
            height: h,
            pixels: Pixels::Yuv {
                y: planes.0,
                u: planes.1,
                v: planes.2,
                sx: self.sx,
                sy: self.sy,
                full_range: self.full_range,
            },
        };
        self.frame += 1;
        Ok(true)
    }
}

/// Writes 8-bit 4:2:0 full-range (`C420jpeg`) YUV4MPEG2, as ffmpeg does for `yuvj420p`.
pub struct Y4mWriter<W> {
    out: W,
    width: usize,
    height: usize,
    planes: [Vec<u8>; 3],
}

impl<W: Write> Y4mWriter<W> {
    /// Writes the stream header (even width and height; integer frame rate).
    pub fn new(mut out: W, width: usize, height: usize, fps: u32) -> std::io::Result<Self> {
        if !(width.is_multiple_of(2) && height.is_multiple_of(2)) || width == 0 || height == 0 {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("4:2:0 needs even, non-zero sizes, got {width}x{height}"),
            ));
        }
        writeln!(
            out,
            "YUV4MPEG2 W{width} H{height} F{fps}:1 Ip A1:1 C420jpeg XYSCSS=420JPEG"
        )?;
        Ok(Y4mWriter {
            out,
            width,
            height,
            planes: Default::default(),
        })
    }

    /// Writes one interleaved RGB frame, averaging chroma over 2x2 blocks.
    pub fn write_rgb(&mut self, rgb: &[u8]) -> std::io::Result<()> {
        let (w, h) = (self.width, self.height);
        if rgb.len() != 3 * w * h {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "a {w}x{h} RGB frame has {} bytes, got {}",
                    3 * w * h,
                    rgb.len()
                ),
            ));
        }
        let [yp, up, vp] = &mut self.planes;
        yp.resize(w * h, 0);
        up.resize(w * h / 4, 0);
        vp.resize(w * h / 4, 0);
        for (i, p) in rgb.chunks_exact(3).enumerate() {
            yp[i] = (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32 + 0.5) as u8;
        }
        // Chroma is linear in RGB: convert each 2x2 block's mean colour.
        for cy in 0..h / 2 {
            for cx in 0..w / 2 {
                let mut m = [0u32; 3];
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let i = 3 * ((2 * cy + dy) * w + 2 * cx + dx);
                    (0..3).for_each(|k| m[k] += rgb[i + k] as u32);
                }
                let [_, u, v] = rgb_to_yuv(m[0] as f32 / 4.0, m[1] as f32 / 4.0, m[2] as f32 / 4.0);
                up[cy * (w / 2) + cx] = (u + 0.5) as u8;
                vp[cy * (w / 2) + cx] = (v + 0.5) as u8;
            }
        }
        self.out.write_all(b"FRAME\n")?;
        for p in &self.planes {
            self.out.write_all(p)?;
        }
        Ok(())
    }

    /// Flushes and hands back the output.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    fn open(bytes: &[u8]) -> Result<Y4mReader<Cursor<&[u8]>>, VideoError> {
        Y4mReader::new(Path::new("v.y4m"), Cursor::new(bytes))
    }

    /// A header may not drive the allocation: too large is refused by name, before anything is read.
    #[test]
    fn a_y4m_header_larger_than_the_frame_limit_is_refused_naming_the_limit() {
        for header in [
            &b"YUV4MPEG2 W99999 H99999 F30:1\nFRAME\n"[..],
            b"YUV4MPEG2 W4000000000 H4000000000 F30:1\nFRAME\n",
            b"YUV4MPEG2 W18446744073709551615 H2 F30:1\n",
        ] {
            let e = open(header).err().expect("refused").to_string();
            assert!(
                e.starts_with("v.y4m: ")
                    && e.contains("MAX_FRAME_PIXELS")
                    && e.contains("67108864"),
                "{e}"
            );
        }
    }

    /// A header that is UTF-8 but not ASCII is refused, not split inside a character.
    #[test]
    fn a_y4m_header_with_a_non_ascii_tag_is_refused_as_not_ascii() {
        let e = open("YUV4MPEG2 \u{e9}x W2 H2 F1:1\n".as_bytes())
            .err()
            .expect("refused")
            .to_string();
        assert!(e.starts_with("v.y4m: ") && e.contains("not ASCII"), "{e}");
    }

    /// A frame the header allows but the file does not hold fails as truncated, naming frame and plane.
    #[test]
    fn a_frame_cut_short_is_truncated_whatever_the_header_claims() {
        let mut v = open(b"YUV4MPEG2 W8192 H8192 F30:1\nFRAME\n0123456789").unwrap();
        let mut f = Frame::empty();
        let e = v.read_frame(&mut f).unwrap_err().to_string();
        assert!(
            e.contains("frame 0") && e.contains("the Y plane has 10 of 67108864 bytes"),
            "{e}"
        );
    }
}
