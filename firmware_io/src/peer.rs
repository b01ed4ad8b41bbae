//! Who the UDP link sends to ([`PeerLock`]): the rule that decides which sender is the autopilot.
//!
//! ## Overview
//! A `udpin` link learns its peer from the traffic it receives: PX4 SITL sends from port 14580 to
//! our 14540, and whatever address sends the autopilot's frames is where our setpoints go. That
//! makes the peer an attack surface: any local process can send datagrams to our port. The rule
//! here is what keeps it ours.
//!
//! ## The rule
//! [`Link::poll`](crate::Link::poll) parses every datagram on its own (a partial frame never joins
//! the bytes of another datagram or sender) and offers the lock only frames that passed every
//! check: a complete frame with a valid CRC, the autopilot's system and component ids, and the
//! signature policy (a valid, fresh signature when signing is required). Then:
//!
//! - `udpout` (fixed peer): the peer never moves.
//! - No peer yet: the first sender of such a frame becomes the peer.
//! - The current peer: refreshes its lease; a signed frame marks the lock *signed*.
//! - Another sender with a **validly signed** frame: takes the lock at once (a signature cannot be
//!   forged without the key, and a replayed frame was already rejected by its timestamp), e.g. an
//!   autopilot that restarted on another port.
//! - Another sender with an **unsigned** frame: refused while the lock is signed (a signed link
//!   re-locks only on a signed frame), and refused while the current peer has been heard within
//!   [`RELOCK_SILENCE_NS`]; only a peer silent for longer can be replaced by an unsigned sender.
//!
//! A frame from a sender the lock refuses is not applied to the vehicle state either (counted as
//! `peer_refused` in [`LinkStats`](crate::LinkStats)): a forger cannot inject telemetry while the
//! autopilot is alive. `docs/security.md` states the threat model and the tests behind each line.

use std::net::SocketAddr;

/// How long the current peer must have been silent before an *unsigned* frame from another sender
/// may take its place [ns]. PX4 streams telemetry at 30-100 Hz, so 500 ms of silence means the
/// autopilot has stopped or moved.
pub const RELOCK_SILENCE_NS: u64 = 500_000_000;

/// What [`PeerLock::offer`] decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// The sender is the peer (it was already, or it just took an empty lock).
    Peer,
    /// The sender took the lock from another address.
    Moved,
    /// The sender is not the peer and may not become it: ignore its frame.
    Refused,
}

/// The UDP peer lock (see the module docs for the rule).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeerLock {
    peer: Option<SocketAddr>,
    fixed: bool,
    signed: bool,
    last_heard_ns: u64,
}

impl PeerLock {
    /// A lock that learns its peer (`udpin`).
    pub fn learning() -> Self {
        Self {
            peer: None,
            fixed: false,
            signed: false,
            last_heard_ns: 0,
        }
    }

    /// A lock on a fixed peer (`udpout`) that never moves.
    pub fn fixed(peer: SocketAddr) -> Self {
        Self {
            peer: Some(peer),
            fixed: true,
            signed: false,
            last_heard_ns: 0,
        }
    }

    /// Where our frames go, if anywhere yet.
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// Whether the current peer has proved itself with a valid signature.
    pub fn is_signed(&self) -> bool {
        self.signed
    }

    /// Offers a frame that passed every check (CRC, autopilot ids, signature policy) from `from`;
    /// `signed` says whether it carried a valid, fresh signature. Returns whether the frame's
    /// sender is (now) the peer.
    pub fn offer(&mut self, from: SocketAddr, signed: bool, now_ns: u64) -> Offer {
        if self.fixed {
            // udpout: the socket is not connected, so anyone can send to it; only the configured
            // address is the autopilot.
            return if self.peer == Some(from) {
                self.signed |= signed;
                self.last_heard_ns = now_ns;
                Offer::Peer
            } else {
                Offer::Refused
            };
        }
        match self.peer {
            None => {
                self.take(from, signed, now_ns);
                Offer::Peer
            }
            Some(p) if p == from => {
                self.signed |= signed;
                self.last_heard_ns = now_ns;
                Offer::Peer
            }
            Some(_) => {
                let silent = now_ns.saturating_sub(self.last_heard_ns) >= RELOCK_SILENCE_NS;
                if signed || (!self.signed && silent) {
                    self.take(from, signed, now_ns);
                    Offer::Moved
                } else {
                    Offer::Refused
                }
            }
        }
    }

    fn take(&mut self, from: SocketAddr, signed: bool, now_ns: u64) {
        self.peer = Some(from);
        self.signed = signed;
        self.last_heard_ns = now_ns;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn a(port: u16) -> SocketAddr {
        ([127, 0, 0, 1], port).into()
    }

    #[test]
    fn first_sender_locks_and_a_live_peer_keeps_it() {
        let mut l = PeerLock::learning();
        assert_eq!(l.offer(a(1), false, 0), Offer::Peer);
        assert_eq!(l.offer(a(2), false, 10_000_000), Offer::Refused);
        assert_eq!(l.offer(a(1), false, 400_000_000), Offer::Peer);
        assert_eq!(l.offer(a(2), false, 899_999_999), Offer::Refused);
        assert_eq!(l.peer(), Some(a(1)));
    }

    #[test]
    fn a_silent_unsigned_peer_can_be_replaced() {
        let mut l = PeerLock::learning();
        l.offer(a(1), false, 0);
        assert_eq!(l.offer(a(2), false, RELOCK_SILENCE_NS), Offer::Moved);
        assert_eq!(l.peer(), Some(a(2)));
    }

    #[test]
    fn a_signed_lock_moves_only_on_a_signed_frame() {
        let mut l = PeerLock::learning();
        l.offer(a(1), true, 0);
        assert!(l.is_signed());
        // Silent for an hour: still no unsigned sender takes it.
        assert_eq!(l.offer(a(2), false, 3_600_000_000_000), Offer::Refused);
        assert_eq!(l.offer(a(3), true, 3_600_000_000_001), Offer::Moved);
        assert_eq!(l.peer(), Some(a(3)));
    }

    #[test]
    fn a_fixed_peer_never_moves() {
        let mut l = PeerLock::fixed(a(1));
        assert_eq!(l.offer(a(2), true, u64::MAX), Offer::Refused);
        assert_eq!(l.offer(a(1), false, 5), Offer::Peer);
        assert_eq!(l.peer(), Some(a(1)));
    }
}
