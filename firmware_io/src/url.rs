//! Connection strings and the transports behind them (UDP socket or serial device), owned here so
//! receive never blocks, sending works before anything was received where the transport allows,
//! a vanished serial device is reopened, and steady-state I/O allocates nothing.

use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::os::fd::{FromRawFd, IntoRawFd};
use std::time::Duration;

use crate::error::LinkError;
use crate::peer::{Offer, PeerLock};

/// A parsed connection string.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkUrl {
    /// `udpin:HOST:PORT`: listen; the peer is learned from the first datagram.
    UdpIn(SocketAddr),
    /// `udpout:HOST:PORT`: send to a fixed peer from an ephemeral port.
    UdpOut(SocketAddr),
    /// `serial:DEVICE:BAUD`.
    Serial {
        /// Device path, e.g. `/dev/ttyTHS1`.
        device: String,
        /// Baud rate.
        baud: u32,
    },
}

impl LinkUrl {
    /// Parses `udpin:HOST:PORT`, `udpout:HOST:PORT` or `serial:DEVICE:BAUD`.
    ///
    /// # Errors
    /// [`LinkError::BadUrl`] naming the url.
    pub fn parse(url: &str) -> Result<Self, LinkError> {
        let bad = |reason| LinkError::BadUrl {
            url: url.to_string(),
            reason,
        };
        let (scheme, rest) = url
            .split_once(':')
            .ok_or_else(|| bad("expected SCHEME:..."))?;
        match scheme {
            "udpin" | "udpout" => {
                let addr = rest
                    .to_socket_addrs()
                    .map_err(|_| bad("expected HOST:PORT"))?
                    .next()
                    .ok_or_else(|| bad("host did not resolve"))?;
                Ok(if scheme == "udpin" {
                    Self::UdpIn(addr)
                } else {
                    Self::UdpOut(addr)
                })
            }
            "serial" => {
                let (device, baud) = rest
                    .rsplit_once(':')
                    .ok_or_else(|| bad("expected serial:DEVICE:BAUD"))?;
                let baud: u32 = baud.parse().map_err(|_| bad("baud is not a number"))?;
                if device.is_empty() || baud == 0 {
                    return Err(bad("empty device or zero baud"));
                }
                Ok(Self::Serial {
                    device: device.to_string(),
                    baud,
                })
            }
            _ => Err(bad("scheme must be udpin, udpout or serial")),
        }
    }
}

/// Result of one non-blocking receive.
pub(crate) enum Recv {
    /// Serial: `n` more bytes of the stream.
    Data(usize),
    /// UDP: one whole datagram of `n` bytes from this sender.
    Datagram(usize, SocketAddr),
    Empty,
    Disconnected,
}

const SERIAL_RETRY_NS: u64 = 200_000_000;

pub(crate) enum Transport {
    Udp {
        sock: UdpSocket,
        lock: PeerLock,
    },
    Serial {
        device: String,
        baud: u32,
        file: Option<File>,
        next_retry_ns: u64,
    },
}

fn open_serial(device: &str, baud: u32) -> Result<File, LinkError> {
    let port = serialport::new(device, baud)
        .timeout(Duration::ZERO)
        .open_native()
        .map_err(|source| LinkError::Serial {
            device: device.to_string(),
            source,
        })?;
    let fd = port.into_raw_fd();
    // SAFETY: `fd` was just released by `into_raw_fd`, so we own it and nothing else closes it.
    let file = unsafe { File::from_raw_fd(fd) };
    // SAFETY: fcntl on a valid, owned descriptor with plain integer flags.
    let ok = unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFL);
        flags >= 0 && libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK) == 0
    };
    if !ok {
        return Err(LinkError::Io {
            what: device.to_string(),
            source: std::io::Error::last_os_error(),
        });
    }
    Ok(file)
}

impl Transport {
    pub(crate) fn open(url: &LinkUrl) -> Result<Self, LinkError> {
        let io = |what: String| move |source| LinkError::Io { what, source };
        match url {
            LinkUrl::UdpIn(addr) => {
                let sock = UdpSocket::bind(addr).map_err(io(addr.to_string()))?;
                sock.set_nonblocking(true).map_err(io(addr.to_string()))?;
                Ok(Self::Udp {
                    sock,
                    lock: PeerLock::learning(),
                })
            }
            LinkUrl::UdpOut(addr) => {
                let local: SocketAddr = if addr.is_ipv4() {
                    ([0, 0, 0, 0], 0).into()
                } else {
                    (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
                };
                let sock = UdpSocket::bind(local).map_err(io(addr.to_string()))?;
                sock.set_nonblocking(true).map_err(io(addr.to_string()))?;
                Ok(Self::Udp {
                    sock,
                    lock: PeerLock::fixed(*addr),
                })
            }
            LinkUrl::Serial { device, baud } => {
                let file = open_serial(device, *baud)?;
                Ok(Self::Serial {
                    device: device.clone(),
                    baud: *baud,
                    file: Some(file),
                    next_retry_ns: 0,
                })
            }
        }
    }

    pub(crate) fn local_addr(&self) -> Option<SocketAddr> {
        match self {
            Self::Udp { sock, .. } => sock.local_addr().ok(),
            Self::Serial { .. } => None,
        }
    }

    pub(crate) fn connected(&self) -> bool {
        match self {
            Self::Udp { .. } => true,
            Self::Serial { file, .. } => file.is_some(),
        }
    }

    /// UDP: `from` sent a frame that passed every check; the peer lock decides whether it is
    /// (or becomes) the peer. Serial has one peer: always [`Offer::Peer`].
    pub(crate) fn offer_peer(&mut self, from: SocketAddr, signed: bool, now_ns: u64) -> Offer {
        match self {
            Self::Udp { lock, .. } => lock.offer(from, signed, now_ns),
            Self::Serial { .. } => Offer::Peer,
        }
    }

    /// UDP: where our frames go now.
    pub(crate) fn peer(&self) -> Option<SocketAddr> {
        match self {
            Self::Udp { lock, .. } => lock.peer(),
            Self::Serial { .. } => None,
        }
    }

    /// Tries to reopen a vanished serial device; returns true when it did.
    pub(crate) fn maintain(&mut self, now_ns: u64) -> bool {
        if let Self::Serial {
            device,
            baud,
            file,
            next_retry_ns,
        } = self
        {
            if file.is_none() && now_ns >= *next_retry_ns {
                *next_retry_ns = now_ns + SERIAL_RETRY_NS;
                if let Ok(f) = open_serial(device, *baud) {
                    *file = Some(f);
                    return true;
                }
            }
        }
        false
    }

    pub(crate) fn recv(&mut self, buf: &mut [u8], now_ns: u64) -> Recv {
        match self {
            Self::Udp { sock, .. } => match sock.recv_from(buf) {
                Ok((n, from)) => Recv::Datagram(n, from),
                Err(_) => Recv::Empty,
            },
            Self::Serial {
                file,
                next_retry_ns,
                ..
            } => {
                let Some(f) = file.as_mut() else {
                    return Recv::Empty;
                };
                match f.read(buf) {
                    Ok(0) => {
                        *file = None;
                        *next_retry_ns = now_ns + SERIAL_RETRY_NS;
                        Recv::Disconnected
                    }
                    Ok(n) => Recv::Data(n),
                    Err(e)
                        if e.kind() == ErrorKind::WouldBlock
                            || e.kind() == ErrorKind::Interrupted =>
                    {
                        Recv::Empty
                    }
                    Err(_) => {
                        *file = None;
                        *next_retry_ns = now_ns + SERIAL_RETRY_NS;
                        Recv::Disconnected
                    }
                }
            }
        }
    }

    /// Sends one frame; Ok(false) when there is nowhere to send it yet (no peer, device gone) or
    /// the device would block.
    pub(crate) fn send(&mut self, bytes: &[u8], now_ns: u64) -> Result<bool, std::io::Error> {
        match self {
            Self::Udp { sock, lock } => match lock.peer() {
                None => Ok(false),
                Some(p) => match sock.send_to(bytes, p) {
                    Ok(_) => Ok(true),
                    Err(e)
                        if e.kind() == ErrorKind::WouldBlock
                            || e.kind() == ErrorKind::ConnectionRefused =>
                    {
                        Ok(false)
                    }
                    Err(e) => Err(e),
                },
            },
            Self::Serial {
                file,
                next_retry_ns,
                ..
            } => {
                let Some(f) = file.as_mut() else {
                    return Ok(false);
                };
                let mut off = 0;
                let mut spins = 0u32;
                while off < bytes.len() {
                    match f.write(&bytes[off..]) {
                        Ok(0) => break,
                        Ok(n) => off += n,
                        Err(e)
                            if e.kind() == ErrorKind::WouldBlock
                                || e.kind() == ErrorKind::Interrupted =>
                        {
                            spins += 1;
                            if off == 0 || spins > 1000 {
                                return Ok(false);
                            }
                            std::thread::yield_now();
                        }
                        Err(_) => {
                            *file = None;
                            *next_retry_ns = now_ns + SERIAL_RETRY_NS;
                            return Ok(false);
                        }
                    }
                }
                Ok(off == bytes.len())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_urls() {
        assert_eq!(
            LinkUrl::parse("udpin:127.0.0.1:14540").unwrap(),
            LinkUrl::UdpIn(([127, 0, 0, 1], 14540).into())
        );
        assert_eq!(
            LinkUrl::parse("udpout:127.0.0.1:14580").unwrap(),
            LinkUrl::UdpOut(([127, 0, 0, 1], 14580).into())
        );
        assert_eq!(
            LinkUrl::parse("serial:/dev/ttyTHS1:921600").unwrap(),
            LinkUrl::Serial {
                device: "/dev/ttyTHS1".into(),
                baud: 921_600
            }
        );
        for bad in [
            "tcp:1.2.3.4:5",
            "udpin:nope",
            "serial:/dev/x",
            "serial:/dev/x:fast",
            "x",
        ] {
            let e = LinkUrl::parse(bad).unwrap_err().to_string();
            assert!(e.contains(bad), "{e}");
        }
    }
}
