//! Folders of numbered PNG frames (any bit depth and colour type, decoded to 8-bit RGB by the `png` crate).

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use super::frame::{Frame, Pixels, VideoInfo, VideoSource};
use super::VideoError;

/// A folder of PNG frames, taken in the order of the number in their names (`frame_0001.png`, `12.png`).
pub struct PngFolder {
    files: Vec<PathBuf>,
    next: usize,
    info: VideoInfo,
}

impl PngFolder {
    /// Lists the folder's `*.png` files; the first frame fixes the size.
    pub fn open(dir: &Path, fps: f64) -> Result<Self, VideoError> {
        if !(fps > 0.0 && fps.is_finite()) {
            return Err(VideoError::new(
                dir,
                None,
                format!("frame rate must be positive, got {fps}"),
            ));
        }
        let entries =
            std::fs::read_dir(dir).map_err(|e| VideoError::caused(dir, None, "listing", e))?;
        let mut files = Vec::new();
        for e in entries {
            let p = e
                .map_err(|e| VideoError::caused(dir, None, "listing", e))?
                .path();
            if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")) {
                let stem = p
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let digits: String = stem.chars().filter(|c| c.is_ascii_digit()).collect();
                let num = digits.parse::<u64>().map_err(|_| {
                    VideoError::new(
                        &p,
                        None,
                        "a frame's file name needs a number (e.g. frame_0001.png)",
                    )
                })?;
                files.push((num, p));
            }
        }
        files.sort();
        if let Some(w) = files.windows(2).find(|w| w[0].0 == w[1].0) {
            return Err(VideoError::new(
                &w[1].1,
                None,
                format!("frame number {} is used twice", w[0].0),
            ));
        }
        let files: Vec<PathBuf> = files.into_iter().map(|(_, p)| p).collect();
        let first = files
            .first()
            .ok_or_else(|| VideoError::new(dir, None, "no PNG frames in the folder"))?;
        let f = read_png(first, 0)?;
        Ok(PngFolder {
            info: VideoInfo {
                width: f.width,
                height: f.height,
                fps,
            },
            files,
            next: 0,
        })
    }
}

impl VideoSource for PngFolder {
    fn info(&self) -> &VideoInfo {
        &self.info
    }

    fn read_frame(&mut self, frame: &mut Frame) -> Result<bool, VideoError> {
        let Some(path) = self.files.get(self.next) else {
            return Ok(false);
        };
        let f = read_png(path, self.next)?;
        if (f.width, f.height) != (self.info.width, self.info.height) {
            return Err(VideoError::new(
                path,
                Some(self.next),
                format!(
                    "frame is {}x{}, the first frame is {}x{}",
                    f.width, f.height, self.info.width, self.info.height
                ),
            ));
        }
        *frame = f;
        self.next += 1;
        Ok(true)
    }
}

/// Decodes one PNG file (any bit depth and colour type) to 8-bit RGB.
pub fn read_png(path: &Path, index: usize) -> Result<Frame, VideoError> {
    let file = File::open(path).map_err(|e| VideoError::caused(path, Some(index), "opening", e))?;
    decode_png(path, index, BufReader::new(file))
}

/// Decodes PNG bytes from `input` to 8-bit RGB; `path` and `index` name the frame in errors.
pub fn decode_png(
    path: &Path,
    index: usize,
    input: impl std::io::BufRead + std::io::Seek,
) -> Result<Frame, VideoError> {
    let err = |what: String| VideoError::new(path, Some(index), what);
    let mut dec = png::Decoder::new(input);
    dec.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = dec
        .read_info()
        .map_err(|e| VideoError::caused(path, Some(index), "not a PNG frame", e))?;
    let (w, h) = (reader.info().width as usize, reader.info().height as usize);
    super::frame::check_frame_size(w, h).map_err(err)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| err("image too large".into()))?;
    let mut buf = vec![0; size];
    let out = reader
        .next_frame(&mut buf)
        .map_err(|e| VideoError::caused(path, Some(index), "decoding the PNG frame", e))?;
    let (w, h) = (out.width as usize, out.height as usize);
    let ch = match out.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => return Err(err("palette was not expanded".into())),
    };
    let mut rgb = Vec::with_capacity(w * h * 3);
    for row in buf.chunks_exact(out.line_size).take(h) {
        for p in row[..w * ch].chunks_exact(ch) {
            match ch {
                1 | 2 => rgb.extend_from_slice(&[p[0]; 3]),
                _ => rgb.extend_from_slice(&p[..3]),
            }
        }
    }
    Ok(Frame {
        width: w,
        height: h,
        pixels: Pixels::Rgb(rgb),
    })
}

/// Writes an interleaved RGB image as an 8-bit PNG (used by tests and for inspecting renders).
pub fn write_png(path: &Path, width: usize, height: usize, rgb: &[u8]) -> Result<(), VideoError> {
    let bytes = encode_png(path, width, height, rgb)?;
    std::fs::write(path, bytes).map_err(|e| VideoError::caused(path, None, "writing", e))
}

/// Encodes an interleaved RGB image as an 8-bit PNG's bytes (`path` names it in errors), for a caller
/// that writes the file its own way (atomically).
pub fn encode_png(
    path: &Path,
    width: usize,
    height: usize,
    rgb: &[u8],
) -> Result<Vec<u8>, VideoError> {
    let err = |e: png::EncodingError| VideoError::caused(path, None, "encoding a PNG", e);
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, width as u32, height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(err)?;
    w.write_image_data(rgb).map_err(err)?;
    w.finish().map_err(err)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    /// The IHDR of a 100-byte PNG claims 100000 × 100000: refused by name before the 30 GB buffer.
    #[test]
    fn a_png_header_larger_than_the_frame_limit_is_refused_naming_the_limit() {
        let p =
            std::env::temp_dir().join(format!("marionette-png-limit-{}.png", std::process::id()));
        write_png(&p, 2, 2, &[0; 12]).unwrap();
        let mut bytes = std::fs::read(&p).unwrap();
        std::fs::remove_file(&p).unwrap();
        // IHDR data starts at 16: width, height (big-endian), then its CRC after 13 bytes.
        bytes[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        bytes[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        let crc = crc32(&bytes[12..29]);
        bytes[29..33].copy_from_slice(&crc.to_be_bytes());
        let e = decode_png(&p, 3, Cursor::new(&bytes))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("frame 3") && e.contains("100000x100000") && e.contains("MAX_FRAME_PIXELS"),
            "{e}"
        );
    }

    /// CRC-32 of a PNG chunk (type and data), bit by bit: enough for one header in a test.
    fn crc32(bytes: &[u8]) -> u32 {
        let mut c = !0u32;
        for &b in bytes {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    (c >> 1) ^ 0xEDB8_8320
                } else {
                    c >> 1
                };
            }
        }
        !c
    }
}
