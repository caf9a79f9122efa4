//! Reading the files a user points marvel at, each kind with a size limit checked before the
//! file is read whole, so that a wrong path (a log, a disk image, `/dev/zero`) fails at once
//! with a clear error instead of exhausting memory. The limits are generous: each is hundreds
//! of times the largest file of its kind that marvel writes or ships (`docs/limits.md`).

use std::io::Read;
use std::path::Path;

/// A kind of input file and its size limit in bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputKind {
    /// What the file is, as error messages name it ("benchmark file").
    pub what: &'static str,
    pub limit: u64,
}

const MIB: u64 = 1 << 20;

/// Benchmark TOML (known dynamics or MuJoCo tasks): the shipped ones are under 10 KB.
pub const BENCHMARK_FILE: InputKind = InputKind {
    what: "benchmark file",
    limit: MIB,
};
/// Policy JSON: a 4-layer MLP of 1024 units per layer is about 60 MB as JSON.
pub const POLICY_FILE: InputKind = InputKind {
    what: "policy file",
    limit: 128 * MIB,
};
/// Verification certificate JSON: the policy plus the parts of S0 and the per-step facts.
pub const CERTIFICATE_FILE: InputKind = InputKind {
    what: "certificate file",
    limit: 256 * MIB,
};
/// TVLG model JSON: per step an `n × (n + m)` gain and an `n × n` covariance.
pub const MODEL_FILE: InputKind = InputKind {
    what: "model file",
    limit: 256 * MIB,
};
/// MJCF XML: the shipped models are under 10 KB (MuJoCo reads included files itself).
pub const MJCF_FILE: InputKind = InputKind {
    what: "MJCF model file",
    limit: 16 * MIB,
};
/// Sweep files (TOML): a grid of names and numbers; the shipped ones are under 1 KB.
pub const SWEEP_FILE: InputKind = InputKind {
    what: "sweep file",
    limit: MIB,
};
/// A run directory's JSON files (configuration, state with its per-iteration history).
pub const RUN_FILE: InputKind = InputKind {
    what: "run file",
    limit: 256 * MIB,
};

/// The error for a file over its kind's limit (`size` may be a lower bound for a stream).
fn too_large(kind: InputKind, size: u64, exact: bool) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::InvalidData,
        format!(
            "the file is {}{size} bytes, larger than the limit of {} bytes for a {}",
            if exact { "" } else { "more than " },
            kind.limit,
            kind.what
        ),
    )
}

/// Checks a file's size against `kind`'s limit without reading it (for files another library
/// reads, such as MJCF). Only a regular file can be checked this way.
pub fn check_size(path: &Path, kind: InputKind) -> std::io::Result<()> {
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("expected a regular file for a {}", kind.what),
        ));
    }
    if meta.len() > kind.limit {
        return Err(too_large(kind, meta.len(), true));
    }
    Ok(())
}

/// Reads a user's file whole, refusing one over `kind`'s limit: a regular file by its size
/// before reading, anything else (a pipe, a device) by reading at most one byte past the limit.
pub fn read_bytes(path: &Path, kind: InputKind) -> std::io::Result<Vec<u8>> {
    let file = std::fs::File::open(path)?;
    let meta = file.metadata()?;
    if meta.is_file() && meta.len() > kind.limit {
        return Err(too_large(kind, meta.len(), true));
    }
    let mut bytes = Vec::new();
    file.take(kind.limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > kind.limit {
        return Err(too_large(kind, kind.limit, false));
    }
    Ok(bytes)
}

/// [`read_bytes`] as UTF-8 text.
pub fn read_text(path: &Path, kind: InputKind) -> std::io::Result<String> {
    String::from_utf8(read_bytes(path, kind)?).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "the {} is not UTF-8 text (invalid byte at offset {})",
                kind.what,
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TINY: InputKind = InputKind {
        what: "test file",
        limit: 10,
    };

    #[test]
    fn a_file_over_the_limit_is_refused_with_its_size_and_the_limit() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("big");
        std::fs::write(&p, [b'x'; 11]).unwrap();
        let e = read_text(&p, TINY).unwrap_err().to_string();
        assert_eq!(
            e,
            "the file is 11 bytes, larger than the limit of 10 bytes for a test file"
        );
        assert!(check_size(&p, TINY).is_err());
        std::fs::write(&p, [b'x'; 10]).unwrap();
        assert_eq!(read_text(&p, TINY).unwrap(), "xxxxxxxxxx");
        check_size(&p, TINY).unwrap();
    }

    #[test]
    fn a_stream_is_read_only_up_to_the_limit() {
        let e = read_bytes(Path::new("/dev/zero"), TINY)
            .unwrap_err()
            .to_string();
        assert!(e.contains("more than 10 bytes"), "{e}");
        let e = check_size(Path::new("/dev/zero"), TINY)
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected a regular file"), "{e}");
    }

    #[test]
    fn invalid_utf8_is_an_error_with_its_offset() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("bin");
        std::fs::write(&p, [b'a', 0xff]).unwrap();
        let e = read_text(&p, TINY).unwrap_err().to_string();
        assert!(e.contains("offset 1"), "{e}");
    }
}
