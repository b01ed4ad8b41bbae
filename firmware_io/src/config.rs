//! Link configuration ([`LinkConfig`]) and the signing key loader ([`load_signing_key`]).

use std::path::Path;

use crate::error::LinkError;

/// MAVLink 2 signing setup of a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SigningSetup {
    /// The 32-byte secret key shared with the autopilot.
    pub key: [u8; 32],
    /// Our link id written into every signature.
    pub link_id: u8,
    /// Reject every frame that is not correctly signed (unsigned and wrongly signed alike).
    /// When false, unsigned frames are accepted but wrongly signed ones are still rejected.
    pub require_signed: bool,
}

/// Everything a [`crate::Link`] needs to open and run.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkConfig {
    /// Connection string: `udpin:HOST:PORT`, `udpout:HOST:PORT` or `serial:DEVICE:BAUD`.
    pub url: String,
    /// Our MAVLink system id.
    pub system_id: u8,
    /// Our MAVLink component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER).
    pub component_id: u8,
    /// The autopilot's system id; frames from other systems are ignored and counted.
    pub autopilot_system_id: u8,
    /// The autopilot's component id; frames from other components are ignored and counted.
    pub autopilot_component_id: u8,
    /// Rate of our own heartbeat [Hz].
    pub heartbeat_rate_hz: f64,
    /// No autopilot heartbeat for this long means the link is lost [s].
    pub link_loss_timeout_s: f64,
    /// Time to wait for a COMMAND_ACK before resending [s].
    pub command_ack_timeout_s: f64,
    /// How many times a command is resent before giving up.
    pub command_retries: u32,
    /// MAVLink 2 signing; `None` sends unsigned and accepts unsigned frames.
    pub signing: Option<SigningSetup>,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            url: "udpin:0.0.0.0:14540".to_string(),
            system_id: 1,
            component_id: 191,
            autopilot_system_id: 1,
            autopilot_component_id: 1,
            heartbeat_rate_hz: 1.0,
            link_loss_timeout_s: 3.0,
            command_ack_timeout_s: 0.5,
            command_retries: 3,
            signing: None,
        }
    }
}

impl LinkConfig {
    /// Checks the numeric values.
    ///
    /// # Errors
    /// [`LinkError::BadConfig`] naming the key.
    pub fn validate(&self) -> Result<(), LinkError> {
        let bad = |key, reason| Err(LinkError::BadConfig { key, reason });
        if !(self.heartbeat_rate_hz.is_finite()
            && self.heartbeat_rate_hz > 0.0
            && self.heartbeat_rate_hz <= 50.0)
        {
            return bad("heartbeat_rate_hz", "must be in (0, 50] Hz");
        }
        if !(self.link_loss_timeout_s.is_finite() && self.link_loss_timeout_s > 0.0) {
            return bad("link_loss_timeout_s", "must be > 0 s");
        }
        if !(self.command_ack_timeout_s.is_finite() && self.command_ack_timeout_s > 0.0) {
            return bad("command_ack_timeout_s", "must be > 0 s");
        }
        if self.command_retries > 100 {
            return bad("command_retries", "must be <= 100");
        }
        if self.system_id == 0 {
            return bad("system_id", "0 is the broadcast id");
        }
        Ok(())
    }
}

/// Reads a 32-byte signing key: either exactly 32 raw bytes, or 64 hex digits (whitespace around
/// them is ignored). The file must be private: one that group or others may read (any of the
/// mode bits 0o077) is refused, as ssh refuses a private key others can read.
///
/// # Errors
/// [`LinkError::BadKey`] naming the file: unreadable, not private, or not a key.
pub fn load_signing_key(path: &Path) -> Result<[u8; 32], LinkError> {
    let bad = |reason: String| LinkError::BadKey {
        path: path.to_path_buf(),
        reason,
    };
    let bytes = std::fs::read(path).map_err(|e| bad(e.to_string()))?;
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path)
            .map_err(|e| bad(e.to_string()))?
            .permissions()
            .mode();
        if mode & 0o077 != 0 {
            return Err(bad(format!(
                "mode {:04o} lets group or others read it: the key must be private (chmod 600 {})",
                mode & 0o7777,
                path.display()
            )));
        }
    }
    if bytes.len() == 32 {
        let mut key = [0u8; 32];
        key.copy_from_slice(&bytes);
        return Ok(key);
    }
    let text =
        std::str::from_utf8(&bytes).map_err(|_| bad("neither 32 raw bytes nor hex text".into()))?;
    let hex = text.trim();
    if hex.len() != 64 {
        return Err(bad(format!(
            "expected 64 hex digits or 32 raw bytes, found {} bytes",
            bytes.len()
        )));
    }
    let mut key = [0u8; 32];
    for (i, k) in key.iter_mut().enumerate() {
        let pair = hex
            .get(2 * i..2 * i + 2)
            .ok_or_else(|| bad("not ASCII hex".into()))?;
        *k = u8::from_str_radix(pair, 16)
            .map_err(|_| bad(format!("bad hex digit at offset {}", 2 * i)))?;
    }
    Ok(key)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn private(path: &Path, contents: &[u8]) {
        use std::os::unix::fs::PermissionsExt;
        std::fs::write(path, contents).unwrap();
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).unwrap();
    }

    #[test]
    fn key_hex_and_raw() {
        let dir = tempfile::tempdir().unwrap();
        let hex = dir.path().join("k.hex");
        private(&hex, format!("{}\n", "0a".repeat(32)).as_bytes());
        assert_eq!(load_signing_key(&hex).unwrap(), [10u8; 32]);
        let raw = dir.path().join("k.bin");
        private(&raw, &[7u8; 32]);
        assert_eq!(load_signing_key(&raw).unwrap(), [7u8; 32]);
        for (name, contents) in [
            ("k.bad", &b"zz"[..]),
            ("k.short", &b"0a0a0a"[..]),
            ("k.empty", &b""[..]),
        ] {
            let bad = dir.path().join(name);
            private(&bad, contents);
            let e = load_signing_key(&bad).unwrap_err().to_string();
            assert!(e.contains(name), "{e}");
        }
    }

    #[test]
    fn a_key_others_can_read_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let k = dir.path().join("k.hex");
        private(&k, "0a".repeat(32).as_bytes());
        for mode in [0o644, 0o640, 0o604, 0o660] {
            std::fs::set_permissions(&k, std::fs::Permissions::from_mode(mode)).unwrap();
            let e = load_signing_key(&k).unwrap_err().to_string();
            assert!(e.contains("k.hex") && e.contains("chmod 600"), "{e}");
            assert!(e.contains(&format!("{mode:04o}")), "{e}");
        }
        std::fs::set_permissions(&k, std::fs::Permissions::from_mode(0o400)).unwrap();
        assert!(load_signing_key(&k).is_ok());
    }

    #[test]
    fn validate_names_key() {
        let cfg = LinkConfig {
            heartbeat_rate_hz: 0.0,
            ..LinkConfig::default()
        };
        assert!(cfg
            .validate()
            .unwrap_err()
            .to_string()
            .contains("heartbeat_rate_hz"));
        assert!(LinkConfig::default().validate().is_ok());
    }
}
