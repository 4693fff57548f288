//! Creating the listening socket file: permissions, group, and a stale file from a crash.

use std::io::ErrorKind;
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};

/// Why the socket could not be created.
#[derive(Debug, thiserror::Error)]
pub enum SocketError {
    /// Another process answers on the path.
    #[error(
        "{0}: another inflink is already serving on this socket (stop it, or choose another socket path)"
    )]
    InUse(PathBuf),
    /// The path is taken by something that is not a socket.
    #[error("{0}: exists and is not a socket; refusing to replace it")]
    NotASocket(PathBuf),
    /// The group is not known.
    #[error(
        "socket group \"{0}\": no such group in /etc/group (give a group name or a numeric id)"
    )]
    NoGroup(String),
    /// An OS call failed.
    #[error("{path}: {what}: {error}")]
    Io {
        /// The socket path.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The OS error.
        error: std::io::Error,
    },
}

/// Looks a group up by name (in `/etc/group`) or takes a numeric id.
///
/// # Errors
/// [`SocketError::NoGroup`] if it is neither.
pub fn group_id(group: &str) -> Result<u32, SocketError> {
    if let Ok(n) = group.parse::<u32>() {
        return Ok(n);
    }
    let text = std::fs::read_to_string("/etc/group").unwrap_or_default();
    text.lines()
        .filter_map(|l| {
            let mut f = l.split(':');
            let name = f.next()?;
            let _password = f.next()?;
            let gid = f.next()?.parse::<u32>().ok()?;
            (name == group).then_some(gid)
        })
        .next()
        .ok_or_else(|| SocketError::NoGroup(group.to_string()))
}

/// Binds a listening socket at `path` with file mode `mode` and, if given, group `gid`.
///
/// A socket file left by a crashed daemon (nobody accepts on it) is replaced; a live one is
/// refused. The socket is bound under a temporary name, given its mode and group, and only
/// then renamed into place, so no client ever sees it with looser permissions.
///
/// # Errors
/// [`SocketError`] saying what stands in the way.
pub fn bind(path: &Path, mode: u32, gid: Option<u32>) -> Result<UnixListener, SocketError> {
    let io = |what: &'static str| {
        move |source| SocketError::Io {
            path: path.to_path_buf(),
            what,
            error: source,
        }
    };
    match std::fs::symlink_metadata(path) {
        Ok(m) if !m.file_type().is_socket() => {
            return Err(SocketError::NotASocket(path.to_path_buf()));
        }
        Ok(_) => match UnixStream::connect(path) {
            Ok(_) => return Err(SocketError::InUse(path.to_path_buf())),
            Err(e)
                if e.kind() == ErrorKind::ConnectionRefused || e.kind() == ErrorKind::NotFound =>
            {
                tracing::info!("{}: replacing a stale socket", path.display());
            }
            Err(e) => return Err(io("checking the existing socket")(e)),
        },
        Err(e) if e.kind() == ErrorKind::NotFound => {}
        Err(e) => return Err(io("checking the socket path")(e)),
    }
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    let listener = UnixListener::bind(&tmp).map_err(io("binding"))?;
    let finish = || -> Result<(), SocketError> {
        std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(mode))
            .map_err(io("setting the socket's mode"))?;
        if let Some(g) = gid {
            std::os::unix::fs::chown(&tmp, None, Some(g))
                .map_err(io("setting the socket's group"))?;
        }
        std::fs::rename(&tmp, path).map_err(io("moving the socket into place"))
    };
    if let Err(e) = finish() {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    Ok(listener)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::MetadataExt;

    #[test]
    fn a_stale_socket_is_replaced_and_a_live_one_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.sock");
        let first = bind(&path, 0o660, None).unwrap();
        assert_eq!(std::fs::metadata(&path).unwrap().mode() & 0o777, 0o660);
        match bind(&path, 0o660, None) {
            Err(SocketError::InUse(p)) => assert_eq!(p, path),
            other => panic!("a live socket must be refused, got {other:?}"),
        }
        drop(first); // the file stays behind, as after a crash
        assert!(path.exists());
        let _second = bind(&path, 0o600, None).expect("a stale socket is replaced");
        assert_eq!(std::fs::metadata(&path).unwrap().mode() & 0o777, 0o600);
    }

    #[test]
    fn a_regular_file_is_never_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("not-a-socket");
        std::fs::write(&path, b"keep me").unwrap();
        assert!(matches!(
            bind(&path, 0o660, None),
            Err(SocketError::NotASocket(_))
        ));
        assert_eq!(std::fs::read(&path).unwrap(), b"keep me");
    }

    #[test]
    fn groups_resolve_by_name_or_number() {
        assert_eq!(group_id("0").unwrap(), 0);
        assert_eq!(group_id("root").unwrap(), 0);
        assert!(matches!(
            group_id("no-such-group-xyz"),
            Err(SocketError::NoGroup(_))
        ));
    }
}
