//! Typed errors of the core. Library code returns these, never panics on input.
//!
//! The Python binding maps each variant to an exception class that subclasses the matching
//! builtin (`ParseError`/`InvalidInputError`/`LimitError` → `ValueError`, `Io` → `OSError`).

/// Every error the core returns.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A malformed input file: names the file, the (1-based) line and what is wrong.
    #[error("{file}:{line}: {msg}")]
    Parse {
        /// The file (or source name) being read.
        file: String,
        /// 1-based line number; 0 when the problem is not tied to one line.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// An argument or value out of its domain: names it and says what is wrong.
    #[error("invalid {what}: {msg}")]
    Invalid {
        /// The input that is wrong (a parameter name, an LED id, ...).
        what: String,
        /// What is wrong with it.
        msg: String,
    },
    /// A request refused because it would break an LED's pulse limits (paper §4.2).
    #[error("LED limit: {0}")]
    Limit(String),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The path involved.
        path: String,
        /// The operating-system error.
        #[source]
        source: std::io::Error,
    },
}

/// `Result` with the crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(what: impl Into<String>, msg: impl Into<String>) -> Self {
        Error::Invalid { what: what.into(), msg: msg.into() }
    }
    /// Shorthand for [`Error::Parse`].
    pub fn parse(file: impl Into<String>, line: usize, msg: impl Into<String>) -> Self {
        Error::Parse { file: file.into(), line, msg: msg.into() }
    }
    /// Shorthand for [`Error::Io`].
    pub fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        Error::Io { path: path.as_ref().display().to_string(), source }
    }
}

/// Write `contents` to `path` atomically, so that a reader (or a process restarted after a crash
/// at any moment) sees either the old file or the new one, never a half-written one:
///
/// 1. create a temporary file in the same directory under an unpredictable name
///    (`.NAME.tmp-<16 random hex digits>`) with `O_CREAT | O_EXCL` (`create_new`), so that an
///    existing file or symlink there is never followed or overwritten;
/// 2. write, `fsync` the file;
/// 3. rename it over `path` (atomic on one file system; a symlink at `path` is replaced, not
///    followed);
/// 4. `fsync` the directory, so that the rename itself survives a power cut.
///
/// On any error the temporary file is removed and the error names `path`.
pub fn write_atomic(path: impl AsRef<std::path::Path>, contents: &[u8]) -> Result<()> {
    use std::io::Write;
    let path = path.as_ref();
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| Error::invalid("path", format!("{} has no file name", path.display())))?;
    // A fresh random name per attempt; a clash (or a planted file) just means another try.
    let mut attempt = 0;
    let (tmp, mut f) = loop {
        let tmp = dir.join(format!(".{}.tmp-{:016x}", name.to_string_lossy(), rand::random::<u64>()));
        match std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp) {
            Ok(f) => break (tmp, f),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && attempt < 8 => attempt += 1,
            Err(e) => return Err(Error::io(path, e)),
        }
    };
    let result = (|| {
        f.write_all(contents)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        sync_dir(&dir)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

/// `fsync` a directory (its entries: a rename or a new file in it). A no-op where directories
/// cannot be opened as files (not Unix).
fn sync_dir(dir: &std::path::Path) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        std::fs::File::open(dir)?.sync_all()
    }
    #[cfg(not(unix))]
    {
        let _ = dir;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("hiball-atomic-{tag}-{}-{:x}", std::process::id(), rand::random::<u32>()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn replaces_and_leaves_no_temporary() {
        let d = scratch("replace");
        let p = d.join("x.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1, "{names:?}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn never_writes_through_a_planted_symlink() {
        // The old writer used a predictable `.NAME.tmpPID` name opened with File::create, which
        // follows a symlink planted there. The new one picks a random name with O_EXCL.
        let d = scratch("symlink");
        let victim = d.join("victim");
        std::fs::write(&victim, b"keep").unwrap();
        let p = d.join("x.json");
        std::os::unix::fs::symlink(&victim, d.join(format!(".x.json.tmp{}", std::process::id()))).unwrap();
        write_atomic(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&victim).unwrap(), b"keep");
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_missing_directory_names_the_target() {
        let err = write_atomic("/nonexistent-hiball-dir/x.json", b"x").unwrap_err().to_string();
        assert!(err.contains("/nonexistent-hiball-dir/x.json"), "{err}");
    }
}
