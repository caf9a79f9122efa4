//! The file primitives every layer uses, at the bottom of the module graph: size-limited reads
//! ([`input`]), the one output primitive [`AtomicOutput`] (or [`write_file`] for bytes already
//! in memory) and the provenance hash [`sha256_hex`]. Certificates, policies, models, rollout
//! logs, videos, run-directory files and plots are all written through [`AtomicOutput`]; the
//! writers of each format live with what they write (`rollout::hdf5_log`, `video`). How a
//! target is replaced depends on what is at the path now; see [`AtomicOutput`].

pub mod input;

use std::ffi::OsString;
use std::fs::{File, Metadata, OpenOptions};
use std::os::unix::fs::{FileTypeExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Errors from writing or reading marvel's files.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    #[error("cannot write {}: {message}", path.display())]
    Write { path: PathBuf, message: String },
    #[error("cannot read {}: {message}", path.display())]
    Read { path: PathBuf, message: String },
}

impl IoError {
    /// The message without the path (for errors that name the path themselves).
    pub fn message(&self) -> &str {
        match self {
            IoError::Write { message, .. } | IoError::Read { message, .. } => message,
        }
    }
}

/// How a finished output reaches its target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// The target is a regular file with one link, or does not exist: the temporary file
    /// (beside it, same directory) is renamed over it, so a reader sees the old file or the
    /// whole new one, never a part. An existing file's permission bits (and, when marvel may,
    /// its owner) are given to the new one.
    Rename,
    /// The target is a regular file with more than one hard link: its content is overwritten
    /// in place once the whole output is ready, so every link sees the new content (a rename
    /// would split the link). Not atomic: a crash during that final copy can leave a partial
    /// file.
    InPlaceLinked,
    /// The target is a character or block device or a FIFO (`--out /dev/null` as a sink; a
    /// socket is refused, as it cannot be opened): the finished output is written into it, and the node itself is never replaced.
    /// The temporary file lives in the system temporary directory.
    InPlaceSpecial,
}

/// A file being written under a temporary name and put in place by [`AtomicOutput::commit`].
/// Dropped without `commit` it removes the temporary file.
///
/// The target is resolved first: a symbolic link (a chain of them) is followed to the file it
/// names, and that file is written; the link stays. A directory is refused. Then the
/// [`Placement`] is chosen from what the resolved path is.
///
/// Temporary files are named `.NAME.tmpPID.N` (PID of the writing process, N a counter within
/// it). A run that was killed leaves one behind; the next [`AtomicOutput::new`] for the same
/// target removes every such file whose process no longer exists (also the older
/// `.NAME.tmpPID` and `NAME.tmpPID` forms).
#[derive(Debug)]
pub struct AtomicOutput {
    /// The path as given (what messages name).
    target: PathBuf,
    /// The file actually written: `target` with symbolic links followed.
    resolved: PathBuf,
    temp: PathBuf,
    placement: Placement,
    /// Metadata of the existing regular file to carry over (mode, owner).
    existing: Option<Metadata>,
    committed: bool,
}

/// Symbolic links followed before giving up (the kernel's own limit is 40).
const MAX_LINKS: usize = 40;

/// Follows `path` through symbolic links to the path of a non-link (which may not exist: a
/// dangling link names the file to create, as a shell redirection does).
fn resolve_links(path: &Path) -> Result<PathBuf, String> {
    let mut p = path.to_path_buf();
    for _ in 0..MAX_LINKS {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                let next = std::fs::read_link(&p).map_err(|e| e.to_string())?;
                p = match p.parent() {
                    Some(dir) if next.is_relative() => dir.join(next),
                    _ => next,
                };
            }
            _ => return Ok(p),
        }
    }
    Err(format!("more than {MAX_LINKS} symbolic links"))
}

/// Whether a process with this id exists (signal 0 checks without sending anything).
fn process_alive(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    // SAFETY: kill with signal 0 sends nothing; it only reports whether the process exists.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// The PID in a temporary file name of `name` (`.NAME.tmpPID.N`, `.NAME.tmpPID`, `NAME.tmpPID`),
/// or None for any other file.
fn temp_owner(entry: &str, name: &str) -> Option<u32> {
    let rest = entry
        .strip_prefix('.')
        .and_then(|e| e.strip_prefix(name))
        .or_else(|| entry.strip_prefix(name))?
        .strip_prefix(".tmp")?;
    let pid = match rest.split_once('.') {
        Some((pid, n)) if !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()) => pid,
        Some(_) => return None,
        None => rest,
    };
    if pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    pid.parse().ok()
}

/// Removes the temporary files of `name` in `dir` that processes no longer running left.
fn remove_stale_temps(dir: &Path, name: &str) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let file_name = entry.file_name();
        let Some(entry_name) = file_name.to_str() else {
            continue;
        };
        if let Some(pid) = temp_owner(entry_name, name) {
            let is_file = entry.file_type().map(|t| t.is_file()).unwrap_or(false);
            if is_file && pid != std::process::id() && !process_alive(pid) {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
}

fn is_special(m: &Metadata) -> bool {
    let t = m.file_type();
    t.is_char_device() || t.is_block_device() || t.is_fifo()
}

/// Whether this process may write `path` (an existing file).
fn writable(path: &Path) -> Result<(), String> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes())
        .map_err(|_| "the path contains a NUL byte".to_string())?;
    // SAFETY: `c` is a valid NUL-terminated string for the duration of the call.
    if unsafe { libc::access(c.as_ptr(), libc::W_OK) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

impl AtomicOutput {
    /// Prepares to write `target`: resolves symbolic links, chooses the [`Placement`], removes
    /// stale temporary files of the same target, and creates the (empty) temporary file now, so
    /// an unwritable directory is reported before any long computation.
    pub fn new(target: &Path) -> Result<AtomicOutput, IoError> {
        let write_err = |message: String| IoError::Write {
            path: target.to_path_buf(),
            message,
        };
        if target.file_name().is_none() {
            return Err(write_err("the path has no file name".into()));
        }
        let resolved = resolve_links(target).map_err(write_err)?;
        let name = resolved
            .file_name()
            .ok_or_else(|| write_err("the path has no file name".into()))?
            .to_os_string();
        let (placement, existing) = match std::fs::metadata(&resolved) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => (Placement::Rename, None),
            Err(e) => return Err(write_err(e.to_string())),
            Ok(m) if m.is_dir() => return Err(write_err("it is a directory".into())),
            Ok(m) if m.file_type().is_socket() => {
                return Err(write_err(
                    "it is a socket (marvel writes files, devices and FIFOs)".into(),
                ))
            }
            Ok(m) if is_special(&m) => {
                writable(&resolved).map_err(write_err)?;
                (Placement::InPlaceSpecial, None)
            }
            Ok(m) if m.nlink() > 1 => {
                writable(&resolved).map_err(write_err)?;
                (Placement::InPlaceLinked, Some(m))
            }
            Ok(m) => (Placement::Rename, Some(m)),
        };
        let dir = match placement {
            Placement::InPlaceSpecial => std::env::temp_dir(),
            _ => match resolved.parent() {
                Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
                _ => PathBuf::from("."),
            },
        };
        let name_text = name.to_string_lossy().into_owned();
        remove_stale_temps(&dir, &name_text);
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let mut temp_name = OsString::from(".");
        temp_name.push(&name);
        temp_name.push(format!(
            ".tmp{}.{}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        let temp = dir.join(temp_name);
        File::create(&temp).map_err(|e| write_err(e.to_string()))?;
        Ok(AtomicOutput {
            target: target.to_path_buf(),
            resolved,
            temp,
            placement,
            existing,
            committed: false,
        })
    }

    /// Where to write the content (a regular file, whatever the target is).
    pub fn temp_path(&self) -> &Path {
        &self.temp
    }

    /// The final path, as given.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// How [`AtomicOutput::commit`] will put the output in place.
    pub fn placement(&self) -> Placement {
        self.placement
    }

    /// Puts the finished temporary file in place (see [`Placement`]).
    pub fn commit(mut self) -> Result<(), IoError> {
        let write_err = |message: String| IoError::Write {
            path: self.target.clone(),
            message,
        };
        match self.placement {
            Placement::Rename => {
                let file = OpenOptions::new()
                    .write(true)
                    .open(&self.temp)
                    .map_err(|e| write_err(e.to_string()))?;
                if let Some(m) = &self.existing {
                    let mode = m.permissions().mode() & 0o7777;
                    file.set_permissions(std::fs::Permissions::from_mode(mode))
                        .map_err(|e| write_err(format!("cannot keep the file's mode: {e}")))?;
                    // Only a privileged process may give a file away; otherwise the new file
                    // belongs to the writer, as any new file does.
                    let _ = std::os::unix::fs::fchown(&file, Some(m.uid()), Some(m.gid()));
                }
                file.sync_all().map_err(|e| write_err(e.to_string()))?;
                drop(file);
                std::fs::rename(&self.temp, &self.resolved)
                    .map_err(|e| write_err(e.to_string()))?;
            }
            Placement::InPlaceLinked | Placement::InPlaceSpecial => {
                let mut src = File::open(&self.temp).map_err(|e| write_err(e.to_string()))?;
                let mut dst = OpenOptions::new()
                    .write(true)
                    .truncate(self.placement == Placement::InPlaceLinked)
                    .open(&self.resolved)
                    .map_err(|e| write_err(e.to_string()))?;
                std::io::copy(&mut src, &mut dst).map_err(|e| write_err(e.to_string()))?;
                if self.placement == Placement::InPlaceLinked {
                    dst.sync_all().map_err(|e| write_err(e.to_string()))?;
                }
                let _ = std::fs::remove_file(&self.temp);
            }
        }
        self.committed = true;
        Ok(())
    }
}

impl Drop for AtomicOutput {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(&self.temp);
        }
    }
}

/// Hex SHA-256 of some bytes: the provenance hash of a policy, benchmark or certificate text.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The SHA-256 of a file's contents, read in 1 MiB blocks (so hashing a large log costs no more
/// memory than one block).
pub fn sha256_file(path: &Path) -> std::io::Result<String> {
    use sha2::{Digest, Sha256};
    use std::io::Read;
    let mut file = std::fs::File::open(path)?;
    let mut hasher = Sha256::new();
    let mut block = vec![0u8; 1 << 20];
    loop {
        let n = file.read(&mut block)?;
        if n == 0 {
            break;
        }
        hasher.update(&block[..n]);
    }
    Ok(hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// Writes `bytes` to `path` through [`AtomicOutput`].
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let out = AtomicOutput::new(path)?;
    std::fs::write(out.temp_path(), bytes).map_err(|e| IoError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    out.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_matches_a_known_vector() {
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn a_file_hashed_in_blocks_has_the_hash_of_its_whole_contents() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log.h5");
        // Longer than one block, not a multiple of it.
        let bytes: Vec<u8> = (0..(3 << 20) + 17).map(|i| (i * 31 % 251) as u8).collect();
        std::fs::write(&path, &bytes).unwrap();
        assert_eq!(sha256_file(&path).unwrap(), sha256_hex(&bytes));
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn uncommitted_output_leaves_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.bin");
        {
            let out = AtomicOutput::new(&target).unwrap();
            std::fs::write(out.temp_path(), b"half").unwrap();
        }
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn committed_output_replaces_the_target_whole() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.bin");
        std::fs::write(&target, b"old").unwrap();
        let out = AtomicOutput::new(&target).unwrap();
        assert_eq!(out.placement(), Placement::Rename);
        std::fs::write(out.temp_path(), b"new content").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"old");
        out.commit().unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"new content");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn missing_directory_is_reported_with_the_path() {
        let err = AtomicOutput::new(Path::new("/nonexistent-marvel-dir/x.h5")).unwrap_err();
        assert!(
            err.to_string().contains("/nonexistent-marvel-dir/x.h5"),
            "{err}"
        );
    }

    #[test]
    fn a_directory_target_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let err = AtomicOutput::new(dir.path()).unwrap_err().to_string();
        assert!(err.contains("it is a directory"), "{err}");
    }

    #[test]
    fn a_socket_is_refused_and_kept() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sock");
        let _listener = std::os::unix::net::UnixListener::bind(&path).unwrap();
        let err = AtomicOutput::new(&path).unwrap_err().to_string();
        assert!(err.contains("it is a socket"), "{err}");
        assert!(std::fs::symlink_metadata(&path)
            .unwrap()
            .file_type()
            .is_socket());
    }

    #[test]
    fn a_symlink_keeps_the_link_and_its_target_gets_the_content() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("real.json");
        std::fs::write(&real, b"old").unwrap();
        let link = dir.path().join("link.json");
        std::os::unix::fs::symlink("real.json", &link).unwrap();
        write_file(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read_link(&link).unwrap(), Path::new("real.json"));
        assert_eq!(std::fs::read(&real).unwrap(), b"new");
        assert_eq!(names(dir.path()), vec!["link.json", "real.json"]);
    }

    #[test]
    fn a_dangling_symlink_creates_the_file_it_names() {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("link");
        std::os::unix::fs::symlink(dir.path().join("made"), &link).unwrap();
        write_file(&link, b"x").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read(dir.path().join("made")).unwrap(), b"x");
    }

    #[test]
    fn dev_null_is_written_in_place_and_stays_a_device() {
        let out = AtomicOutput::new(Path::new("/dev/null")).unwrap();
        assert_eq!(out.placement(), Placement::InPlaceSpecial);
        std::fs::write(out.temp_path(), b"discarded").unwrap();
        let temp = out.temp_path().to_path_buf();
        out.commit().unwrap();
        let m = std::fs::symlink_metadata("/dev/null").unwrap();
        assert!(m.file_type().is_char_device());
        assert!(!temp.exists());
    }

    #[test]
    fn a_fifo_is_written_in_place_and_not_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("pipe");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid path string.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read(fifo).unwrap())
        };
        write_file(&fifo, b"through the pipe").unwrap();
        assert_eq!(reader.join().unwrap(), b"through the pipe");
        assert!(std::fs::symlink_metadata(&fifo)
            .unwrap()
            .file_type()
            .is_fifo());
        assert_eq!(names(dir.path()), vec!["pipe"]);
    }

    #[test]
    fn an_existing_file_keeps_its_mode() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("secret.json");
        std::fs::write(&target, b"old").unwrap();
        std::fs::set_permissions(&target, std::fs::Permissions::from_mode(0o600)).unwrap();
        write_file(&target, b"new").unwrap();
        let m = std::fs::metadata(&target).unwrap();
        assert_eq!(m.permissions().mode() & 0o777, 0o600);
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
    }

    #[test]
    fn a_hard_linked_file_is_written_in_place_and_stays_linked() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.h5");
        let b = dir.path().join("b.h5");
        std::fs::write(&a, b"old content, longer than the new").unwrap();
        std::fs::hard_link(&a, &b).unwrap();
        let out = AtomicOutput::new(&a).unwrap();
        assert_eq!(out.placement(), Placement::InPlaceLinked);
        std::fs::write(out.temp_path(), b"new").unwrap();
        out.commit().unwrap();
        assert_eq!(std::fs::read(&b).unwrap(), b"new");
        let (ma, mb) = (
            std::fs::metadata(&a).unwrap(),
            std::fs::metadata(&b).unwrap(),
        );
        assert_eq!(ma.ino(), mb.ino());
        assert_eq!(ma.nlink(), 2);
        assert_eq!(names(dir.path()), vec!["a.h5", "b.h5"]);
    }

    #[test]
    fn stale_temporary_files_of_dead_processes_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.h5");
        // A process id above the kernel's pid_max (at most 2^22) never exists.
        let dead = 4_999_999;
        for stale in [
            format!(".out.h5.tmp{dead}.0"),
            format!(".out.h5.tmp{dead}"),
            format!("out.h5.tmp{dead}"),
        ] {
            std::fs::write(dir.path().join(stale), b"half").unwrap();
        }
        // A live process's temporary file and unrelated files stay.
        let live = format!(".out.h5.tmp{}.7", std::process::id());
        std::fs::write(dir.path().join(&live), b"mine").unwrap();
        std::fs::write(dir.path().join(".other.h5.tmp4999999"), b"x").unwrap();
        std::fs::write(dir.path().join(".out.h5.tmpnotes"), b"x").unwrap();
        write_file(&target, b"done").unwrap();
        let mut expected = vec![
            live,
            ".other.h5.tmp4999999".to_string(),
            ".out.h5.tmpnotes".to_string(),
            "out.h5".to_string(),
        ];
        expected.sort();
        assert_eq!(names(dir.path()), expected);
    }

    #[test]
    fn temp_owner_reads_every_temporary_name_form() {
        assert_eq!(temp_owner(".a.h5.tmp12.3", "a.h5"), Some(12));
        assert_eq!(temp_owner(".a.h5.tmp12", "a.h5"), Some(12));
        assert_eq!(temp_owner("a.h5.tmp12", "a.h5"), Some(12));
        assert_eq!(temp_owner("a.h5", "a.h5"), None);
        assert_eq!(temp_owner(".a.h5.tmp", "a.h5"), None);
        assert_eq!(temp_owner(".a.h5.tmp1x", "a.h5"), None);
        assert_eq!(temp_owner(".a.h5.tmp1.", "a.h5"), None);
        assert_eq!(temp_owner(".b.h5.tmp1", "a.h5"), None);
    }

    #[test]
    fn two_outputs_for_one_target_in_one_process_use_different_temporaries() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("x");
        let a = AtomicOutput::new(&target).unwrap();
        let b = AtomicOutput::new(&target).unwrap();
        assert_ne!(a.temp_path(), b.temp_path());
    }
}
