//! Errors of this crate: small, `Copy`-free where a path or message must be named.

use std::path::PathBuf;

/// Everything that can go wrong opening or running a link.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LinkError {
    /// The connection string is malformed.
    #[error("link url {url:?}: {reason}")]
    BadUrl {
        /// The url as given.
        url: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A configuration value is out of range.
    #[error("link config {key}: {reason}")]
    BadConfig {
        /// The config key.
        key: &'static str,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The signing key file could not be read or has the wrong format.
    #[error("signing key {path}: {reason}")]
    BadKey {
        /// The key file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// Socket or device error.
    #[error("link io on {what}: {source}")]
    Io {
        /// The socket or device.
        what: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Serial port could not be opened or configured.
    #[error("serial {device}: {source}")]
    Serial {
        /// The device path.
        device: String,
        /// The serialport error.
        #[source]
        source: serialport::Error,
    },
    /// A setpoint field is not finite (nothing was sent).
    #[error("setpoint field {field} is not finite")]
    BadSetpoint {
        /// The field, e.g. `v_enu_mps`.
        field: &'static str,
    },
    /// A tlog file could not be read.
    #[error("tlog {path}: {reason}")]
    Tlog {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
}
