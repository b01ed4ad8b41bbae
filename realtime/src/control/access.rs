//! Who may reach the control socket, and whom the client may believe.
//!
//! ## Overview
//! Three checks, each a small pure function under a thin `libc` wrapper:
//! - **Where the socket lives by default** ([`default_socket_dir`]): a private folder,
//!   `$XDG_RUNTIME_DIR/imagineuav/` when that is set (an absolute path), else
//!   `/run/imagineuav/` for root, else `/tmp/imagineuav-<uid>/` (tmux's rule for its own
//!   sockets) for a user without a runtime folder (e.g. `su`, `sudo -u`, cron).
//! - **The folder** ([`check_folder_owner_mode`]): a real folder (not a link), owned by our
//!   effective uid, with no group or other permission bits. [`prepare_socket_folder`] creates it
//!   with mode 0700 when it is missing and refuses an existing one that fails the check.
//! - **The peer** ([`peer_uid_allowed`]): the process at the other end of a connection runs as our
//!   effective uid or as root. The client checks the server ([`check_server_uid`]) before it sends
//!   a byte; the server checks each client as well.
//!
//! ## Why
//! The socket file's own mode (0600) protects nothing when the folder is shared: in `/tmp` any user
//! can bind the path first (or after the stack stopped) and answer `{"ok":true}` to `control land`.
//! A private folder means only we (and root) can create the path; the peer check means that even a
//! client pointed at a wrong path (`--socket /tmp/...`) never talks to another user's server. A
//! squatter who pre-creates `/tmp/imagineuav-<uid>/` can only make `fly` refuse to start, with an
//! error naming the folder, its owner and its mode; it cannot take the socket.

use super::ControlError;
use std::ffi::OsStr;
use std::io;
use std::os::unix::fs::{DirBuilderExt, MetadataExt};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};

/// Name of the private folder under the runtime folder.
pub const FOLDER_NAME: &str = "imagineuav";
/// File name of the default socket inside the private folder.
pub const SOCKET_FILE_NAME: &str = "control.sock";
/// The uid that may always talk to us and serve us.
pub const ROOT_UID: u32 = 0;

/// Our effective uid (the one the kernel checks files and reports in `SO_PEERCRED` against).
pub fn our_uid() -> u32 {
    // SAFETY: geteuid has no preconditions, touches no memory of ours and cannot fail.
    unsafe { libc::geteuid() }
}

/// The default socket folder for a process whose environment has `xdg_runtime_dir` and whose
/// effective uid is `euid` (pure; see the module docs for the rule).
///
/// A relative or empty `XDG_RUNTIME_DIR` is ignored, as the XDG base-directory spec requires.
pub fn default_socket_dir(xdg_runtime_dir: Option<&OsStr>, euid: u32) -> PathBuf {
    if let Some(x) = xdg_runtime_dir {
        let p = Path::new(x);
        if p.is_absolute() {
            return p.join(FOLDER_NAME);
        }
    }
    if euid == ROOT_UID {
        PathBuf::from("/run").join(FOLDER_NAME)
    } else {
        PathBuf::from(format!("/tmp/{FOLDER_NAME}-{euid}"))
    }
}

/// The default control socket of this process: [`SOCKET_FILE_NAME`] in [`default_socket_dir`]
/// of this environment. `[control].socket_path` falls back to it, for `fly` and the client alike.
pub fn default_socket_path() -> PathBuf {
    default_socket_dir(std::env::var_os("XDG_RUNTIME_DIR").as_deref(), our_uid())
        .join(SOCKET_FILE_NAME)
}

/// Whether a peer running as `peer_uid` may talk to a process running as `our_uid`: the same uid,
/// or root.
pub fn peer_uid_allowed(peer_uid: u32, our_uid: u32) -> bool {
    peer_uid == our_uid || peer_uid == ROOT_UID
}

/// The client's check of the server at `path` (pure).
///
/// # Errors
/// [`ControlError::ForeignServer`] when `server_uid` is neither `our_uid` nor root.
pub fn check_server_uid(path: &Path, server_uid: u32, our_uid: u32) -> Result<(), ControlError> {
    if peer_uid_allowed(server_uid, our_uid) {
        Ok(())
    } else {
        Err(ControlError::ForeignServer {
            path: path.to_path_buf(),
            server_uid,
            our_uid,
        })
    }
}

/// The effective uid of the process at the other end of `stream` (`SO_PEERCRED`: for a client,
/// the server's uid when it called `listen`; for the server, the client's uid when it connected).
///
/// # Errors
/// The `getsockopt` error.
#[cfg(any(target_os = "linux", target_os = "android"))]
pub fn peer_uid(stream: &UnixStream) -> io::Result<u32> {
    use std::os::fd::AsRawFd;
    let mut cred = libc::ucred {
        pid: 0,
        uid: 0,
        gid: 0,
    };
    let size = std::mem::size_of::<libc::ucred>();
    let mut len = size as libc::socklen_t;
    // SAFETY: the descriptor is an open socket borrowed from `stream` for the whole call; `cred`
    // is a live, writable `ucred` and `len` holds its size, so the kernel writes at most `len`
    // bytes into it and updates `len`, which is also live and writable.
    let rc = unsafe {
        libc::getsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_PEERCRED,
            (&mut cred as *mut libc::ucred).cast::<libc::c_void>(),
            &mut len,
        )
    };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    if len as usize != size {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("SO_PEERCRED returned {len} bytes, expected {size}"),
        ));
    }
    Ok(cred.uid)
}

/// The effective uid of the process at the other end of `stream` (`getpeereid`).
///
/// # Errors
/// The `getpeereid` error.
#[cfg(not(any(target_os = "linux", target_os = "android")))]
pub fn peer_uid(stream: &UnixStream) -> io::Result<u32> {
    use std::os::fd::AsRawFd;
    let mut uid: libc::uid_t = 0;
    let mut gid: libc::gid_t = 0;
    // SAFETY: the descriptor is an open socket borrowed from `stream` for the whole call; `uid`
    // and `gid` are live, writable locals of the types getpeereid writes.
    let rc = unsafe { libc::getpeereid(stream.as_raw_fd(), &mut uid, &mut gid) };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(uid)
}

/// Whether a folder owned by `owner_uid` with permission bits `mode` may hold the socket of a
/// process running as `our_uid` (pure): ours, and no group or other bits (0700 or stricter).
///
/// # Errors
/// [`ControlError::UnsafeFolder`] naming `path`, the owner and the mode.
pub fn check_folder_owner_mode(
    path: &Path,
    owner_uid: u32,
    mode: u32,
    our_uid: u32,
) -> Result<(), ControlError> {
    let mode = mode & 0o7777;
    let why = if owner_uid != our_uid {
        format!(
            "is owned by uid {owner_uid} (mode {mode:04o}), not by us (uid {our_uid}); another \
             user may have created it: remove it, or set [control].socket_path to a folder of ours"
        )
    } else if mode & 0o077 != 0 {
        format!(
            "has mode {mode:04o}, which lets group or others in; it must be 0700: \
             `chmod 700 {}`, or remove it and let `fly` create it",
            path.display()
        )
    } else {
        return Ok(());
    };
    Err(ControlError::UnsafeFolder {
        path: path.to_path_buf(),
        why,
    })
}

/// Check the existing folder `dir` for the socket: a real folder (not a symbolic link), ours, mode
/// 0700 or stricter.
///
/// # Errors
/// [`ControlError::UnsafeFolder`] or [`ControlError::Io`] (missing, unreadable), naming `dir`.
pub fn check_socket_folder(dir: &Path) -> Result<(), ControlError> {
    let meta = std::fs::symlink_metadata(dir).map_err(|source| ControlError::Io {
        path: dir.to_path_buf(),
        what: "stat the socket folder",
        source,
    })?;
    if !meta.file_type().is_dir() {
        let kind = if meta.file_type().is_symlink() {
            "a symbolic link"
        } else {
            "not a folder"
        };
        return Err(ControlError::UnsafeFolder {
            path: dir.to_path_buf(),
            why: format!("is {kind}; the socket folder must be a real folder of ours, mode 0700"),
        });
    }
    check_folder_owner_mode(dir, meta.uid(), meta.mode(), our_uid())
}

/// The folder that holds `socket_path` (`.` for a bare file name).
pub fn socket_folder(socket_path: &Path) -> &Path {
    match socket_path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Create the folder of `socket_path` with mode 0700 if it is missing (only the last level: its
/// parent must exist), then check it with [`check_socket_folder`].
///
/// # Errors
/// [`ControlError::UnsafeFolder`] for an existing folder that is not ours or is open to group or
/// others (or is a link), [`ControlError::Io`] when it cannot be created; both name the folder.
pub fn prepare_socket_folder(socket_path: &Path) -> Result<(), ControlError> {
    let dir = socket_folder(socket_path);
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
        Err(source) => {
            return Err(ControlError::Io {
                path: dir.to_path_buf(),
                what: "create the socket folder (mode 0700; its parent must exist)",
                source,
            })
        }
    }
    check_socket_folder(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_folder_rule() {
        let x = OsStr::new("/run/user/1000");
        assert_eq!(
            default_socket_dir(Some(x), 1000),
            Path::new("/run/user/1000/imagineuav")
        );
        assert_eq!(
            default_socket_dir(Some(x), 0),
            Path::new("/run/user/1000/imagineuav")
        );
        for unusable in [None, Some(OsStr::new("")), Some(OsStr::new("rel/dir"))] {
            assert_eq!(
                default_socket_dir(unusable, 0),
                Path::new("/run/imagineuav")
            );
            assert_eq!(
                default_socket_dir(unusable, 1000),
                Path::new("/tmp/imagineuav-1000")
            );
        }
        assert_eq!(
            default_socket_path().file_name(),
            Some(OsStr::new(SOCKET_FILE_NAME))
        );
    }

    #[test]
    fn peer_rule_same_uid_or_root() {
        assert!(peer_uid_allowed(1000, 1000));
        assert!(peer_uid_allowed(0, 1000));
        assert!(peer_uid_allowed(0, 0));
        assert!(!peer_uid_allowed(1001, 1000));
        assert!(
            !peer_uid_allowed(1000, 0),
            "root does not trust a user's server"
        );
        assert!(!peer_uid_allowed(u32::MAX, 1000));
    }

    #[test]
    fn a_foreign_server_is_refused_with_a_clear_error() {
        let p = Path::new("/tmp/imagineuav-sitl.sock");
        assert!(check_server_uid(p, 1000, 1000).is_ok());
        assert!(check_server_uid(p, 0, 1000).is_ok());
        let e = check_server_uid(p, 1001, 0).unwrap_err();
        assert!(matches!(
            e,
            ControlError::ForeignServer {
                server_uid: 1001,
                our_uid: 0,
                ..
            }
        ));
        let s = e.to_string();
        for part in ["/tmp/imagineuav-sitl.sock", "uid 1001", "uid 0", "refusing"] {
            assert!(s.contains(part), "{s:?} lacks {part:?}");
        }
    }

    #[test]
    fn folder_rule_owner_and_mode() {
        let p = Path::new("/run/imagineuav");
        assert!(check_folder_owner_mode(p, 0, 0o40700, 0).is_ok());
        assert!(check_folder_owner_mode(p, 1000, 0o500, 1000).is_ok());
        let s = check_folder_owner_mode(p, 1000, 0o700, 0)
            .unwrap_err()
            .to_string();
        assert!(s.contains("/run/imagineuav") && s.contains("uid 1000") && s.contains("0700"));
        for open in [0o750, 0o705, 0o755, 0o777, 0o1777] {
            let s = check_folder_owner_mode(p, 0, open, 0)
                .unwrap_err()
                .to_string();
            assert!(
                s.contains("/run/imagineuav") && s.contains(&format!("{open:04o}")),
                "{s}"
            );
        }
    }

    #[test]
    fn folder_of_a_bare_file_name_is_the_current_folder() {
        assert_eq!(socket_folder(Path::new("ctl.sock")), Path::new("."));
        assert_eq!(socket_folder(Path::new("/a/b.sock")), Path::new("/a"));
    }
}
