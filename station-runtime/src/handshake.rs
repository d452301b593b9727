//! Pairing a master with a slave over the control channel (`Hello` / `Welcome`), pure so the
//! link thread and tests drive it with their own clocks.
//!
//! - The **master** sends `Hello` every [`HELLO_INTERVAL_S`] until a `Welcome` answers. An
//!   accepted `Welcome` pairs it; a refusal is final (the station stops and says why).
//! - The **slave** answers every master `Hello`: accepted when protocol version, DoF, rate,
//!   α, β and the parameter digest all agree, otherwise refused with the first disagreement.
//!   An accepted `Hello` starts a new session, so a restarted master simply pairs again;
//!   except a `Hello` that comes before any sample of the session it would replace: that is
//!   the master repeating itself because its `Welcome` is late (a lossy control path: under
//!   5 % loss through two routers a retransmitted segment outlasts [`HELLO_INTERVAL_S`]), or
//!   a master that died before its first sample. Either way the session holds nothing to
//!   forget, so the slave answers with the same `Welcome` and keeps it.
//! - Neither station sends samples before it is paired. So a slave that receives master
//!   samples while unpaired (or sealed sample packets it cannot open, `Link::samples_unopened`:
//!   sealed under its previous incarnation's keys) is a restarted slave talking to a master
//!   that was paired with its previous incarnation: it prompts with its own `Hello` (every [`HELLO_INTERVAL_S`] while
//!   that lasts), which the master takes as "pair again".
//!
//! Each new session tells the station to forget the previous peer's samples
//! ([`StationCore::begin_session`](crate::core::StationCore::begin_session)); the supervisor's
//! watchdog and re-alignment do the rest, so a rejoin never jumps.

use protocol::{Hello, Message, RejectReason, Role, Welcome};

/// How often an unpaired station repeats its `Hello` (s).
pub const HELLO_INTERVAL_S: f64 = 0.2;

/// The protocol version this build speaks.
pub const PROTOCOL_VERSION: u8 = 1;

/// What the station should do about a handshake message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandshakeEvent {
    /// Paired: session number `session` begins.
    Paired {
        /// Sessions so far, this one included.
        session: u32,
    },
    /// The peer refused us (final at a master).
    RefusedByPeer(RejectReason),
    /// We refused the peer's `Hello`.
    RefusedPeer(RejectReason),
}

/// One station's side of the handshake.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Handshake {
    mine: Hello,
    paired: bool,
    refused: bool,
    sessions: u32,
    last_hello_s: Option<f64>,
    peer_thinks_paired: bool,
    /// A sample of the current session has arrived (module docs: a repeated `Hello`).
    samples_this_session: bool,
}

/// The first way `theirs` disagrees with `mine`, or `None`.
#[must_use]
pub fn disagreement(mine: &Hello, theirs: &Hello) -> Option<RejectReason> {
    if theirs.protocol_version != mine.protocol_version {
        Some(RejectReason::VersionMismatch)
    } else if theirs.role == mine.role {
        Some(RejectReason::RoleConflict)
    } else if theirs.dof != mine.dof {
        Some(RejectReason::DofMismatch)
    } else if theirs.rate_hz != mine.rate_hz
        || theirs.alpha.to_bits() != mine.alpha.to_bits()
        || theirs.beta.to_bits() != mine.beta.to_bits()
        || theirs.params_digest != mine.params_digest
    {
        Some(RejectReason::ParamsMismatch)
    } else {
        None
    }
}

/// A stable name for logs.
#[must_use]
pub fn reason_name(reason: RejectReason) -> &'static str {
    match reason {
        RejectReason::None => "none",
        RejectReason::VersionMismatch => "protocol version differs",
        RejectReason::DofMismatch => "degrees of freedom differ",
        RejectReason::RoleConflict => "both stations claim the same role",
        RejectReason::ParamsMismatch => {
            "rate, scaling (alpha, beta) or control parameters (digest) differ"
        }
    }
}

/// FNV-1a (64 bit) of `text`: the parameter digest both stations compare.
#[must_use]
pub fn params_digest(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

impl Handshake {
    /// This station, announcing `mine`.
    #[must_use]
    pub fn new(mine: Hello) -> Self {
        Self {
            mine,
            paired: false,
            refused: false,
            sessions: 0,
            last_hello_s: None,
            peer_thinks_paired: false,
            samples_this_session: false,
        }
    }

    /// A sample arrived from the peer: at an unpaired slave, the peer believes it is paired
    /// (module docs), so the next [`Handshake::poll`] prompts it.
    pub fn on_sample(&mut self) {
        if self.paired {
            self.samples_this_session = true;
        } else {
            self.peer_thinks_paired = true;
        }
    }

    /// Whether paired now.
    #[must_use]
    pub fn paired(&self) -> bool {
        self.paired
    }

    /// Sessions begun so far.
    #[must_use]
    pub fn sessions(&self) -> u32 {
        self.sessions
    }

    /// The `Hello` to send now, if one is due.
    pub fn poll(&mut self, now_s: f64) -> Option<Message> {
        let due = self
            .last_hello_s
            .is_none_or(|t| now_s - t >= HELLO_INTERVAL_S);
        let asks = match self.mine.role {
            Role::Master => true,
            Role::Slave => self.peer_thinks_paired,
        };
        (!self.paired && !self.refused && asks && due).then(|| {
            self.last_hello_s = Some(now_s);
            Message::Hello(self.mine)
        })
    }

    fn begin(&mut self) -> HandshakeEvent {
        self.paired = true;
        self.peer_thinks_paired = false;
        self.samples_this_session = false;
        self.sessions += 1;
        HandshakeEvent::Paired {
            session: self.sessions,
        }
    }

    /// Handles a control-channel message: the reply to send, if any, and what happened.
    pub fn on_message(
        &mut self,
        message: &Message,
        now_s: f64,
    ) -> (Option<Message>, Option<HandshakeEvent>) {
        match (self.mine.role, message) {
            (Role::Slave, Message::Hello(theirs)) => {
                let reason = disagreement(&self.mine, theirs);
                let reply = Message::Welcome(Welcome {
                    accepted: reason.is_none(),
                    reason: reason.unwrap_or(RejectReason::None),
                    responder: self.mine,
                });
                let event = match reason {
                    // A repeat before any sample of this session: the same session.
                    None if self.paired && !self.samples_this_session => None,
                    None => Some(self.begin()),
                    Some(r) => Some(HandshakeEvent::RefusedPeer(r)),
                };
                (Some(reply), event)
            }
            (Role::Master, Message::Welcome(w)) if !self.paired && !self.refused => {
                if w.accepted && disagreement(&self.mine, &w.responder).is_none() {
                    (None, Some(self.begin()))
                } else {
                    self.refused = true;
                    let reason = if w.accepted {
                        // Accepted by a slave whose own parameters differ: refuse anyway.
                        disagreement(&self.mine, &w.responder).unwrap_or(RejectReason::None)
                    } else {
                        w.reason
                    };
                    (None, Some(HandshakeEvent::RefusedByPeer(reason)))
                }
            }
            (Role::Master, Message::Hello(theirs)) if theirs.role == Role::Slave => {
                // A slave without a session (new or restarted): pair again.
                self.paired = false;
                self.last_hello_s = None;
                (self.poll(now_s), None)
            }
            _ => (None, None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hello(role: Role) -> Hello {
        Hello {
            role,
            dof: 1,
            rate_hz: 10_000,
            alpha: 1.0,
            beta: 1.0,
            params_digest: params_digest("forceps cdob"),
            protocol_version: PROTOCOL_VERSION,
        }
    }

    /// Delivers `m` to `to`, and any reply back, until quiet; returns the events.
    fn exchange(
        from: &mut Handshake,
        to: &mut Handshake,
        m: Message,
        now_s: f64,
    ) -> Vec<HandshakeEvent> {
        let mut events = Vec::new();
        let (mut next, mut pair) = (Some(m), (to, from));
        while let Some(m) = next.take() {
            let (reply, event) = pair.0.on_message(&m, now_s);
            events.extend(event);
            next = reply;
            pair = (pair.1, pair.0);
        }
        events
    }

    #[test]
    fn matching_stations_pair_and_a_restarted_master_pairs_again() {
        let (mut master, mut slave) = (
            Handshake::new(hello(Role::Master)),
            Handshake::new(hello(Role::Slave)),
        );
        let h = master.poll(0.0).unwrap();
        assert_eq!(master.poll(0.1), None, "not due yet");
        let events = exchange(&mut master, &mut slave, h, 0.0);
        assert_eq!(
            events,
            vec![
                HandshakeEvent::Paired { session: 1 },
                HandshakeEvent::Paired { session: 1 }
            ]
        );
        assert!(master.paired() && slave.paired());
        assert_eq!(
            (master.poll(1.0), slave.poll(1.0)),
            (None, None),
            "paired: quiet"
        );
        // The master repeats its Hello (its Welcome was late): answered, the same session.
        let (reply, event) = slave.on_message(&Message::Hello(hello(Role::Master)), 0.3);
        assert!(matches!(reply, Some(Message::Welcome(w)) if w.accepted));
        assert_eq!((event, slave.sessions()), (None, 1));
        // A new master process after samples flowed: the slave starts session 2.
        slave.on_sample();
        let mut restarted = Handshake::new(hello(Role::Master));
        let h = restarted.poll(5.0).unwrap();
        let events = exchange(&mut restarted, &mut slave, h, 5.0);
        assert_eq!(events[0], HandshakeEvent::Paired { session: 2 });
        assert!(restarted.paired());
    }

    #[test]
    fn a_restarted_slave_prompts_the_master_to_pair_again() {
        let (mut master, mut slave) = (
            Handshake::new(hello(Role::Master)),
            Handshake::new(hello(Role::Slave)),
        );
        let h = master.poll(0.0).unwrap();
        exchange(&mut master, &mut slave, h, 0.0);
        let mut new_slave = Handshake::new(hello(Role::Slave));
        assert_eq!(new_slave.poll(3.0), None, "a fresh slave waits for a hello");
        new_slave.on_sample();
        let prompt = new_slave.poll(3.0).unwrap();
        let events = exchange(&mut new_slave, &mut master, prompt, 3.0);
        // The master answers the prompt with a Hello, which the new slave accepts.
        assert_eq!(
            events,
            vec![
                HandshakeEvent::Paired { session: 1 },
                HandshakeEvent::Paired { session: 2 }
            ]
        );
        assert!(master.paired() && new_slave.paired());
    }

    #[test]
    fn each_disagreement_is_refused_with_its_reason_and_the_refusal_is_final() {
        type Change = fn(&mut Hello);
        let cases: [(Change, RejectReason); 6] = [
            (|h| h.protocol_version += 1, RejectReason::VersionMismatch),
            (|h| h.role = Role::Slave, RejectReason::RoleConflict),
            (|h| h.dof = 2, RejectReason::DofMismatch),
            (|h| h.rate_hz = 5_000, RejectReason::ParamsMismatch),
            (|h| h.alpha = 2.0, RejectReason::ParamsMismatch),
            (|h| h.params_digest ^= 1, RejectReason::ParamsMismatch),
        ];
        for (change, reason) in cases {
            let mut theirs = hello(Role::Master);
            change(&mut theirs);
            let mut master = Handshake::new(theirs);
            let mut slave = Handshake::new(hello(Role::Slave));
            let events = exchange(&mut master, &mut slave, Message::Hello(theirs), 0.0);
            assert_eq!(events[0], HandshakeEvent::RefusedPeer(reason));
            if theirs.role == Role::Master {
                assert_eq!(events[1], HandshakeEvent::RefusedByPeer(reason));
                assert_eq!(master.poll(10.0), None, "a refused master stops asking");
            }
            assert!(!slave.paired());
        }
    }

    #[test]
    fn the_digest_is_fnv1a() {
        // The published FNV-1a 64 test vectors.
        assert_eq!(params_digest(""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(params_digest("a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(params_digest("foobar"), 0x8594_4171_f739_67e8);
    }
}
