//! A structural check of a finished MP4 file: an encoder can exit with status 0 and still leave
//! a truncated file (ffmpeg does on a full disk), which no player opens. The check reads the
//! box (atom) structure of ISO/IEC 14496-12: the top-level boxes must tile the file exactly,
//! `ftyp`, `moov` and `mdat` must be there, and the sample tables (`stsz`) must hold the
//! number of frames that were sent to the encoder.

use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// The largest `moov` box read into memory (a few bytes per frame: far below this).
const MAX_MOOV: u64 = 64 << 20;

/// One box header: its type and where its content lies.
struct BoxHeader {
    kind: [u8; 4],
    /// Offset of the content (after the header) and its length.
    start: u64,
    len: u64,
}

/// Reads the box header at `at` of a stream of `total` bytes.
fn header(r: &mut impl Read, at: u64, total: u64) -> Result<BoxHeader, String> {
    let mut h = [0u8; 8];
    r.read_exact(&mut h)
        .map_err(|_| format!("truncated box header at byte {at}"))?;
    let size32 = u32::from_be_bytes([h[0], h[1], h[2], h[3]]) as u64;
    let kind = [h[4], h[5], h[6], h[7]];
    let (size, head) = match size32 {
        0 => (total - at, 8),
        1 => {
            let mut l = [0u8; 8];
            r.read_exact(&mut l)
                .map_err(|_| format!("truncated box header at byte {at}"))?;
            (u64::from_be_bytes(l), 16)
        }
        s => (s, 8),
    };
    if size < head || at + size > total {
        return Err(format!(
            "box `{}` at byte {at} claims {size} bytes, beyond the end of the file ({total} bytes)",
            String::from_utf8_lossy(&kind)
        ));
    }
    Ok(BoxHeader {
        kind,
        start: at + head,
        len: size - head,
    })
}

/// Sums the `stsz` sample counts under a box's content (descending into the containers on the
/// path moov/trak/mdia/minf/stbl).
fn sample_count(content: &[u8]) -> Result<u64, String> {
    let mut total = 0;
    let mut at = 0u64;
    let len = content.len() as u64;
    while at < len {
        let mut r = &content[at as usize..];
        let h = header(&mut r, at, len)?;
        let body = &content[h.start as usize..(h.start + h.len) as usize];
        match &h.kind {
            b"trak" | b"mdia" | b"minf" | b"stbl" => total += sample_count(body)?,
            b"stsz" => {
                // version+flags (4), sample_size (4), sample_count (4).
                if body.len() < 12 {
                    return Err("truncated `stsz` box".into());
                }
                total += u32::from_be_bytes([body[8], body[9], body[10], body[11]]) as u64;
            }
            _ => {}
        }
        at = h.start + h.len;
    }
    Ok(total)
}

/// Checks that `path` is a complete MP4 file with `frames` video samples.
pub fn check(path: &Path, frames: usize) -> Result<(), String> {
    let mut f = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let total = f.metadata().map_err(|e| e.to_string())?.len();
    if total == 0 {
        return Err("the file is empty".into());
    }
    let (mut ftyp, mut mdat, mut moov) = (false, false, None);
    let mut at = 0u64;
    while at < total {
        f.seek(SeekFrom::Start(at)).map_err(|e| e.to_string())?;
        let h = header(&mut f, at, total)?;
        match &h.kind {
            b"ftyp" => ftyp = true,
            b"mdat" => mdat = true,
            b"moov" => {
                if h.len > MAX_MOOV {
                    return Err(format!("`moov` box of {} bytes", h.len));
                }
                let mut body = vec![0u8; h.len as usize];
                f.seek(SeekFrom::Start(h.start))
                    .and_then(|_| f.read_exact(&mut body))
                    .map_err(|e| e.to_string())?;
                moov = Some(body);
            }
            _ => {}
        }
        at = h.start + h.len;
    }
    if !ftyp {
        return Err("no `ftyp` box: not an MP4 file".into());
    }
    let moov = moov.ok_or("no `moov` box (the index a player needs)")?;
    if !mdat {
        return Err("no `mdat` box (no media data)".into());
    }
    let samples = sample_count(&moov)?;
    if samples != frames as u64 {
        return Err(format!("it holds {samples} frames, {frames} were encoded"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(kind: &[u8; 4], body: &[u8]) -> Vec<u8> {
        let mut v = ((body.len() + 8) as u32).to_be_bytes().to_vec();
        v.extend_from_slice(kind);
        v.extend_from_slice(body);
        v
    }

    /// A minimal MP4 with one track of `n` samples.
    fn mp4(n: u32) -> Vec<u8> {
        let mut stsz = vec![0u8; 8];
        stsz.extend_from_slice(&n.to_be_bytes());
        let stbl = boxed(b"stbl", &boxed(b"stsz", &stsz));
        let trak = boxed(b"trak", &boxed(b"mdia", &boxed(b"minf", &stbl)));
        let mut file = boxed(b"ftyp", b"isom\0\0\x02\0");
        file.extend(boxed(b"moov", &trak));
        file.extend(boxed(b"mdat", &[7u8; 40]));
        file
    }

    #[test]
    fn a_complete_file_with_the_frames_passes() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("v.mp4");
        std::fs::write(&p, mp4(5)).unwrap();
        check(&p, 5).unwrap();
    }

    #[test]
    fn a_truncated_file_an_empty_one_and_a_wrong_frame_count_fail() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("v.mp4");
        let whole = mp4(5);
        std::fs::write(&p, &whole[..whole.len() - 10]).unwrap();
        let e = check(&p, 5).unwrap_err();
        assert!(e.contains("beyond the end of the file"), "{e}");
        std::fs::write(&p, b"").unwrap();
        assert_eq!(check(&p, 5).unwrap_err(), "the file is empty");
        std::fs::write(&p, mp4(4)).unwrap();
        let e = check(&p, 5).unwrap_err();
        assert!(e.contains("holds 4 frames, 5 were encoded"), "{e}");
        // The index cut off: ftyp and mdat only.
        let mut no_moov = boxed(b"ftyp", b"isom\0\0\x02\0");
        no_moov.extend(boxed(b"mdat", &[1u8; 8]));
        std::fs::write(&p, no_moov).unwrap();
        assert!(check(&p, 5).unwrap_err().contains("no `moov` box"));
    }
}
