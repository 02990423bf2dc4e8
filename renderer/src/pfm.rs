//! Portable float maps (PFM): the image format of the out-of-process plugin protocol and of
//! disparity maps (Middlebury). `Pf` holds one channel, `PF` three; the header is
//! `magic\nwidth height\nscale\n`, a negative scale meaning little-endian, and rows are stored
//! **bottom to top**. Here data is always row-major, top row first.

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::write_atomic;

/// A float image of 1 or 3 channels, row-major, top row first, channels interleaved.
#[derive(Clone, Debug, PartialEq)]
pub struct Pfm {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// 1 (`Pf`) or 3 (`PF`).
    pub channels: u32,
    /// `width * height * channels` samples.
    pub data: Vec<f32>,
}

/// Writes a little-endian PFM atomically.
pub fn write(path: &Path, img: &Pfm) -> Result<()> {
    assert!(
        img.channels == 1 || img.channels == 3,
        "PFM holds 1 or 3 channels"
    );
    assert_eq!(
        img.data.len(),
        (img.width * img.height * img.channels) as usize
    );
    let magic = if img.channels == 1 { "Pf" } else { "PF" };
    let mut bytes = format!("{magic}\n{} {}\n-1.0\n", img.width, img.height).into_bytes();
    bytes.reserve(img.data.len() * 4);
    let row = (img.width * img.channels) as usize;
    for r in img.data.chunks(row.max(1)).rev() {
        for v in r {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    write_atomic(path, &bytes)
}

/// Reads a PFM of either byte order. Errors say what is wrong with the file.
pub fn read(path: &Path) -> Result<Pfm> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let bad = |m: String| Error::parse(path, format!("not a valid PFM: {m}"));
    let mut tokens = Vec::new();
    let mut pos = 0;
    while tokens.len() < 4 {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err(bad("truncated header".into()));
        }
        tokens.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
    }
    // One whitespace byte (or a CRLF, from a Windows writer) after the scale, then exactly the
    // samples: a file of any other length is refused rather than misread.
    let header_end = pos;
    let channels = match tokens[0].as_str() {
        "Pf" => 1,
        "PF" => 3,
        m => return Err(bad(format!("magic {m:?}, expected Pf or PF"))),
    };
    let width: u32 = tokens[1]
        .parse()
        .map_err(|_| bad(format!("width {:?}", tokens[1])))?;
    let height: u32 = tokens[2]
        .parse()
        .map_err(|_| bad(format!("height {:?}", tokens[2])))?;
    let scale: f32 = tokens[3]
        .parse()
        .map_err(|_| bad(format!("scale {:?}", tokens[3])))?;
    if !(scale.is_finite() && scale != 0.0) {
        return Err(bad(format!(
            "scale {scale}: expected a finite non-zero number (its sign gives the byte order)"
        )));
    }
    let pixels = width as u64 * height as u64;
    if pixels > crate::io::MAX_IMAGE_PIXELS {
        return Err(bad(format!(
            "a {width}x{height} image; expected at most {} pixels",
            crate::io::MAX_IMAGE_PIXELS
        )));
    }
    let n = (pixels * channels as u64) as usize;
    let crlf = bytes.get(header_end..header_end + 2) == Some(b"\r\n");
    let pos = if bytes.len() == header_end + 1 + 4 * n {
        header_end + 1
    } else if crlf && bytes.len() == header_end + 2 + 4 * n {
        header_end + 2
    } else {
        return Err(bad(format!(
            "{width}x{height}x{channels} needs {} bytes of samples after the header's line end, found {}",
            4 * n,
            bytes
                .len()
                .saturating_sub(header_end + if crlf { 2 } else { 1 })
        )));
    };
    let sample = |k: usize| {
        let b: [u8; 4] = bytes[pos + 4 * k..pos + 4 * k + 4]
            .try_into()
            .expect("4 bytes");
        if scale < 0.0 {
            f32::from_le_bytes(b)
        } else {
            f32::from_be_bytes(b)
        }
    };
    let row = (width * channels) as usize;
    let mut data = vec![0.0; n];
    for j in 0..height as usize {
        let src = height as usize - 1 - j;
        for i in 0..row {
            data[j * row + i] = sample(src * row + i);
        }
    }
    Ok(Pfm {
        width,
        height,
        channels,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Headers that would overflow the sample count or give no byte order are refused by
    /// name, before any sample is read.
    #[test]
    fn oversized_and_scale_zero_headers_are_refused() {
        let dir = crate::scratch::ScratchDir::new("pfm");
        for (name, header, needle) in [
            (
                "huge.pfm",
                "Pf\n4000000000 4000000000\n-1.0\n",
                "at most 268435456 pixels",
            ),
            ("zero.pfm", "Pf\n2 2\n0.0\n", "scale 0"),
        ] {
            let path = dir.join(name);
            let mut bytes = header.as_bytes().to_vec();
            bytes.extend([0u8; 16]);
            std::fs::write(&path, bytes).unwrap();
            let e = read(&path).unwrap_err().to_string();
            assert!(e.contains(name) && e.contains(needle), "{e}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A header whose lines end in CRLF reads the same samples; a file with samples missing
    /// or left over is refused (both were misread).
    #[test]
    fn crlf_headers_read_and_wrong_lengths_are_refused() {
        let dir = crate::scratch::ScratchDir::new("pfm-crlf");
        let samples: Vec<u8> = [1.5f32, -2.0, 0.25, 7.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let file = |name: &str, header: &str, extra: &[u8]| {
            let path = dir.join(name);
            let mut bytes = header.as_bytes().to_vec();
            bytes.extend(&samples);
            bytes.extend(extra);
            std::fs::write(&path, bytes).unwrap();
            path
        };
        let lf = read(&file("lf.pfm", "Pf\n2 2\n-1.0\n", &[])).unwrap();
        let crlf = read(&file("crlf.pfm", "Pf\r\n2 2\r\n-1.0\r\n", &[])).unwrap();
        assert_eq!(lf.data, crlf.data);
        // Rows bottom to top on disk: the first row read is the image's last.
        assert_eq!(lf.data, vec![0.25, 7.0, 1.5, -2.0]);
        for (name, extra) in [("long.pfm", &[0u8; 4][..]), ("short.pfm", &[][..])] {
            let header = if name == "short.pfm" {
                "Pf\n2 3\n-1.0\n"
            } else {
                "Pf\n2 2\n-1.0\n"
            };
            let e = read(&file(name, header, extra)).unwrap_err().to_string();
            assert!(e.contains(name) && e.contains("bytes of samples"), "{e}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
