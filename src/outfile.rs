//! Output files that appear under their final name only when complete.
//!
//! Data is written to a temporary file in the destination's directory and renamed into place
//! on [`OutputFile::commit`]; a failed or interrupted write leaves the temporary file to be
//! removed on drop, never a half file under the final name. An existing file is kept unless
//! the caller forces its replacement.

use std::fs::File;
use std::io;
use std::path::{Path, PathBuf};

/// Why an output file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The destination exists and replacing it was not asked for.
    #[error("{0}: already exists (use --force to overwrite it)")]
    Exists(PathBuf),
    /// The OS refused.
    #[error("{path}: {error}")]
    Io {
        /// The destination.
        path: PathBuf,
        /// The OS error.
        error: io::Error,
    },
}

/// A file being written; see the module documentation.
#[derive(Debug)]
pub struct OutputFile {
    tmp: tempfile::NamedTempFile,
    path: PathBuf,
    force: bool,
}

impl OutputFile {
    /// Starts writing `path`.
    ///
    /// # Errors
    /// [`OutputError::Exists`] if `path` exists and `force` is false; I/O errors creating the
    /// temporary file (for example, a missing directory).
    pub fn create(path: impl AsRef<Path>, force: bool) -> Result<Self, OutputError> {
        let path = path.as_ref().to_path_buf();
        if !force && path.exists() {
            return Err(OutputError::Exists(path));
        }
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tmp = tempfile::Builder::new()
            .prefix(&format!(".{name}."))
            .suffix(".partial")
            // The final file gets the usual 0644 (less the umask), not the 0600 of a temporary.
            .permissions(std::os::unix::fs::PermissionsExt::from_mode(0o644))
            .tempfile_in(&dir)
            .map_err(|error| OutputError::Io {
                path: path.clone(),
                error: without_temporary_name(error, &dir),
            })?;
        Ok(Self { tmp, path, force })
    }

    /// The file to write into.
    pub fn file(&mut self) -> &mut File {
        self.tmp.as_file_mut()
    }

    /// The final name.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes the data to disk and moves the file to its final name.
    ///
    /// # Errors
    /// I/O errors; [`OutputError::Exists`] if the destination appeared meanwhile and `force`
    /// is false.
    pub fn commit(self) -> Result<(), OutputError> {
        let io = |source| OutputError::Io {
            path: self.path.clone(),
            error: source,
        };
        self.tmp.as_file().sync_all().map_err(io)?;
        let result = if self.force {
            self.tmp.persist(&self.path)
        } else {
            self.tmp.persist_noclobber(&self.path)
        };
        match result {
            Ok(_) => Ok(()),
            Err(e) if e.error.kind() == io::ErrorKind::AlreadyExists => {
                Err(OutputError::Exists(self.path))
            }
            Err(e) => Err(OutputError::Io {
                path: self.path.clone(),
                error: e.error,
            }),
        }
    }
}

/// The OS error of creating the temporary in `dir`, without the temporary's own name that
/// `tempfile` adds (a user asked for the final name, and never saw the other): a missing
/// directory is said to be one.
fn without_temporary_name(error: io::Error, dir: &Path) -> io::Error {
    // tempfile keeps the OS error private in a wrapper that says "<reason> at path <name>".
    let said = error.to_string();
    let reason = said
        .split_once(" at path ")
        .map_or(said.as_str(), |(head, _)| head);
    let message = match error.kind() {
        io::ErrorKind::NotFound => {
            format!("directory {} does not exist ({reason})", dir.display())
        }
        _ => reason.to_string(),
    };
    io::Error::new(error.kind(), message)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn nothing_appears_until_commit_and_existing_files_are_kept() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.bin");
        let mut f = OutputFile::create(&path, false).unwrap();
        f.file().write_all(b"hello").unwrap();
        assert!(!path.exists());
        f.commit().unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"hello");
        assert!(matches!(
            OutputFile::create(&path, false),
            Err(OutputError::Exists(_))
        ));
        // An abandoned write leaves the old file and no temporary behind.
        let mut g = OutputFile::create(&path, true).unwrap();
        g.file().write_all(b"half").unwrap();
        drop(g);
        assert_eq!(std::fs::read(&path).unwrap(), b"hello");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn missing_directory_is_an_error_naming_the_file() {
        let e = OutputFile::create("/nonexistent-dir-inflink/x.mcap", false).unwrap_err();
        let said = e.to_string();
        assert!(
            said.starts_with("/nonexistent-dir-inflink/x.mcap:"),
            "{said}"
        );
        assert!(
            said.contains("directory /nonexistent-dir-inflink does not exist"),
            "{said}"
        );
        // The temporary's name is tempfile's business, not the user's.
        assert!(!said.contains(".partial"), "{said}");
        assert_eq!(said.matches("os error").count(), 1, "{said}");
    }
}
