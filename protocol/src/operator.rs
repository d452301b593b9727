//! Operator commands with proof of the operator's identity: what a station's `…/command` key
//! carries, so that only its own site's operator can resume or start it.
//!
//! ## The scheme: a per-deployment key and a MAC
//! Each site has an **operator key** (32 random bytes, a hex file readable by its owner only,
//! [`OperatorKey`]). The services that speak for the operator there (web-status, a console)
//! hold it, and so does that site's station. A command is a [`Message::Control`] frame inside
//! a signed envelope:
//!
//! ```text
//!   "THOC" | version 1 | origin length | origin (≤ 32 bytes) | issued (u64 LE, Unix ns)
//!          | frame length (u16 LE) | the Control frame | HMAC-SHA256 (32 bytes)
//! ```
//!
//! The MAC covers everything before it *and the station's command key expression*, so a
//! command for one station cannot be replayed at another. A station accepts a command only if
//! the MAC verifies with its key, it was issued after the station process started, it is newer
//! than the last it accepted (no replay of a captured one), and it is no more than
//! [`MAX_SKEW_NS`] away from the station's wall clock (sites' clocks must agree to that, NTP
//! does). HMAC-SHA256 is `ring`'s (already the TLS provider of the QUIC link and Zenoh, so no
//! new crate), and its verification is constant-time.
//!
//! **Why this and not Zenoh's user/password or TLS ACLs:** the default deployment is two peers
//! on loopback, where no router enforces access control, and a Zenoh peer that may publish on a
//! key may publish anything there. A MAC binds the command itself to the operator, whatever
//! path it took (loopback, routers, a relay), and costs nothing on the sample path. TLS with
//! ACL (`deploy/zenoh/`) still guards who can reach a station across sites.
//!
//! **What is still open:** a local process that can read the key file is the operator (the
//! OS's file permissions are the boundary); stop is honoured from anyone (an unsigned e-stop is
//! obeyed and counted), since refusing a stop is the unsafe failure; samples are not
//! authenticated on loopback, so a local process can forge in-envelope samples (see
//! `docs/safety.md`).

use std::io::Write;
use std::path::{Path, PathBuf};

use ring::hmac;

use crate::message::{ControlMessage, Expect, Message, MessageKind, decode, encode};

/// The envelope's magic.
pub const MAGIC: [u8; 4] = *b"THOC";
/// The envelope version.
pub const VERSION: u8 = 1;
/// Longest origin name (bytes).
pub const MAX_ORIGIN_BYTES: usize = 32;
/// An operator key's length (bytes).
pub const KEY_BYTES: usize = 32;
/// How far a command's issue time may be from the station's wall clock (ns): 10 s.
pub const MAX_SKEW_NS: u64 = 10_000_000_000;
/// Largest envelope (bytes).
pub const MAX_ENVELOPE_BYTES: usize = 4 + 1 + 1 + MAX_ORIGIN_BYTES + 8 + 2 + 64 + 32;

const MAC_BYTES: usize = 32;
const CONTEXT: &[u8] = b"telehaptic operator command v1\0";

/// A site's operator key.
#[derive(Clone)]
pub struct OperatorKey(hmac::Key);

impl std::fmt::Debug for OperatorKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("OperatorKey(…)")
    }
}

/// An operator key file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum KeyFileError {
    /// Reading or creating it failed.
    #[error("operator key {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not 64 hex digits.
    #[error("operator key {path}: not {KEY_BYTES} bytes of hex ({reason})")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Readable or writable by others than its owner.
    #[error("operator key {path}: mode {mode:o} lets others read it; chmod 600 it")]
    Permissions {
        /// The file.
        path: PathBuf,
        /// Its mode bits.
        mode: u32,
    },
}

impl OperatorKey {
    /// A key from its bytes.
    #[must_use]
    pub fn from_bytes(bytes: &[u8; KEY_BYTES]) -> Self {
        Self(hmac::Key::new(hmac::HMAC_SHA256, bytes))
    }

    /// Reads the key at `path` (64 hex digits, surrounding whitespace ignored), refusing a
    /// file others may read.
    ///
    /// # Errors
    /// [`KeyFileError`] naming the file and the reason.
    pub fn read(path: &Path) -> Result<Self, KeyFileError> {
        use std::os::unix::fs::PermissionsExt;
        let io = |source| KeyFileError::Io {
            path: path.to_owned(),
            source,
        };
        let mode = std::fs::metadata(path).map_err(io)?.permissions().mode();
        if mode & 0o077 != 0 {
            return Err(KeyFileError::Permissions {
                path: path.to_owned(),
                mode: mode & 0o777,
            });
        }
        let text = std::fs::read_to_string(path).map_err(io)?;
        let malformed = |reason: String| KeyFileError::Malformed {
            path: path.to_owned(),
            reason,
        };
        let hex = text.trim();
        if hex.len() != 2 * KEY_BYTES {
            return Err(malformed(format!("{} characters", hex.len())));
        }
        let mut bytes = [0u8; KEY_BYTES];
        for (i, b) in bytes.iter_mut().enumerate() {
            *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16)
                .map_err(|_| malformed(format!("not hex at {}", 2 * i)))?;
        }
        Ok(Self::from_bytes(&bytes))
    }

    /// Reads the key at `path`, creating it first (random, mode 600, its directory too) if
    /// there is none: what a fresh deployment's first process does. Two processes creating it
    /// at once agree on one key (it is linked into place whole, or not at all).
    ///
    /// # Errors
    /// [`KeyFileError`] naming the file and the reason.
    pub fn read_or_create(path: &Path) -> Result<Self, KeyFileError> {
        use std::os::unix::fs::OpenOptionsExt;
        match std::fs::symlink_metadata(path) {
            Ok(_) => return Self::read(path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => {
                return Err(KeyFileError::Io {
                    path: path.to_owned(),
                    source,
                });
            }
        }
        let io = |source| KeyFileError::Io {
            path: path.to_owned(),
            source,
        };
        let mut bytes = [0u8; KEY_BYTES];
        ring::rand::SecureRandom::fill(&ring::rand::SystemRandom::new(), &mut bytes)
            .map_err(|_| io(std::io::Error::other("no system randomness")))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        std::fs::create_dir_all(dir).map_err(io)?;
        let tmp = dir.join(format!(".operator-key.{}.tmp", std::process::id()));
        let _ = std::fs::remove_file(&tmp);
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&tmp)
            .map_err(io)?;
        let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
        file.write_all(format!("{hex}\n").as_bytes())
            .and_then(|()| file.sync_all())
            .map_err(io)?;
        let linked = std::fs::hard_link(&tmp, path);
        let _ = std::fs::remove_file(&tmp);
        match linked {
            Ok(()) => Ok(Self::from_bytes(&bytes)),
            // Another process created it first: use theirs.
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Self::read(path),
            Err(e) => Err(io(e)),
        }
    }

    /// The signed envelope of `command` for the station whose command key is `station_key`,
    /// from `origin` (who sends it: `web-status`, `console`…), issued at `issued_unix_ns`.
    ///
    /// # Errors
    /// An origin longer than [`MAX_ORIGIN_BYTES`] or not printable ASCII; an unencodable
    /// command.
    pub fn sign(
        &self,
        station_key: &str,
        command: &ControlMessage,
        origin: &str,
        issued_unix_ns: u64,
    ) -> Result<Vec<u8>, CommandError> {
        if origin.len() > MAX_ORIGIN_BYTES || !origin.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(CommandError::Origin);
        }
        let mut frame = [0u8; 64];
        let n = encode(1, &Message::Control(*command), &mut frame)
            .map_err(|_| CommandError::Malformed("the command does not encode"))?;
        let mut out = Vec::with_capacity(MAX_ENVELOPE_BYTES);
        out.extend_from_slice(&MAGIC);
        out.push(VERSION);
        out.push(origin.len() as u8);
        out.extend_from_slice(origin.as_bytes());
        out.extend_from_slice(&issued_unix_ns.to_le_bytes());
        out.extend_from_slice(&(n as u16).to_le_bytes());
        out.extend_from_slice(&frame[..n]);
        let tag = hmac::sign(&self.0, &signed_bytes(station_key, &out));
        out.extend_from_slice(tag.as_ref());
        Ok(out)
    }
}

/// Domain separation for the recordings replies' tags (never a command's MAC).
const REPLY_CONTEXT: &[u8] = b"telehaptic recordings reply v1\0";
/// A recordings reply tag's length (bytes).
pub const REPLY_TAG_BYTES: usize = MAC_BYTES;
/// The longest nonce a recordings query carries (bytes of hex).
pub const MAX_NONCE_CHARS: usize = 64;

impl OperatorKey {
    /// The tag a station puts on its recordings reply on `reply_key` to a query that carried
    /// `nonce`: HMAC-SHA256 over the reply key, the nonce and the payload, so that only a
    /// holder of the site's key can answer for a station, and an old answer cannot be
    /// replayed to a new query (`protocol::recordings_api`).
    #[must_use]
    pub fn tag_reply(&self, reply_key: &str, nonce: &str, payload: &[u8]) -> [u8; REPLY_TAG_BYTES] {
        let mut ctx = hmac::Context::with_key(&self.0);
        for part in [
            REPLY_CONTEXT,
            reply_key.as_bytes(),
            b"\0",
            nonce.as_bytes(),
            b"\0",
            payload,
        ] {
            ctx.update(part);
        }
        let mut tag = [0u8; REPLY_TAG_BYTES];
        tag.copy_from_slice(ctx.sign().as_ref());
        tag
    }

    /// Whether `tag` is this key's tag of the reply (compared in constant time).
    #[must_use]
    pub fn verify_reply(&self, reply_key: &str, nonce: &str, payload: &[u8], tag: &[u8]) -> bool {
        let expected = self.tag_reply(reply_key, nonce, payload);
        tag.len() == expected.len()
            && expected
                .iter()
                .zip(tag)
                .fold(0_u8, |acc, (a, b)| acc | (a ^ b))
                == 0
    }
}

/// A fresh random nonce for a recordings query (16 bytes as hex).
///
/// # Errors
/// The system has no randomness.
pub fn reply_nonce() -> Result<String, CommandError> {
    let mut bytes = [0u8; 16];
    ring::rand::SecureRandom::fill(&ring::rand::SystemRandom::new(), &mut bytes)
        .map_err(|_| CommandError::Malformed("no system randomness"))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

fn signed_bytes(station_key: &str, body: &[u8]) -> Vec<u8> {
    let mut m = Vec::with_capacity(CONTEXT.len() + station_key.len() + 1 + body.len());
    m.extend_from_slice(CONTEXT);
    m.extend_from_slice(station_key.as_bytes());
    m.push(0);
    m.extend_from_slice(body);
    m
}

/// A command a station received, as far as it could tell who sent it.
#[derive(Debug, Clone, PartialEq)]
pub enum ReceivedCommand {
    /// Signed with this station's operator key, fresh and not replayed.
    Verified {
        /// The command.
        command: ControlMessage,
        /// Who sent it, as the envelope names it (covered by the MAC).
        origin: String,
    },
    /// A well-formed bare `Control` frame with no proof of identity (an old client, or a
    /// party without the key): only its e-stop is honoured.
    Unsigned(ControlMessage),
}

/// Why a command was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CommandError {
    /// Neither a signed envelope nor a bare control frame, or torn.
    #[error("malformed command: {0}")]
    Malformed(&'static str),
    /// An origin name that is too long or not printable ASCII.
    #[error("the origin must be 1 to {MAX_ORIGIN_BYTES} printable ASCII bytes")]
    Origin,
    /// The MAC does not verify with this station's key.
    #[error("the command's MAC does not verify: not this site's operator")]
    BadMac,
    /// Issued before this station started, or not newer than one already accepted.
    #[error("a replayed or out-of-order command")]
    Replayed,
    /// Issued too far from the station's wall clock.
    #[error("issued {skew_ms} ms from this station's clock (at most {} ms)", MAX_SKEW_NS / 1_000_000)]
    Skewed {
        /// How far (ms).
        skew_ms: u64,
    },
}

/// A station's check of the commands on its `…/command` key (module docs).
#[derive(Debug)]
pub struct CommandVerifier {
    key: Option<OperatorKey>,
    station_key: String,
    last_issued_ns: u64,
}

impl CommandVerifier {
    /// A verifier for the station whose command key is `station_key`, holding its site's
    /// `key` (none: every command is unsigned to it), started at `started_unix_ns`: commands
    /// issued before are replays.
    #[must_use]
    pub fn new(key: Option<OperatorKey>, station_key: String, started_unix_ns: u64) -> Self {
        Self {
            key,
            station_key,
            last_issued_ns: started_unix_ns,
        }
    }

    /// Checks the untrusted `bytes` received at `now_unix_ns`. Never panics.
    ///
    /// # Errors
    /// [`CommandError`] for anything but a bare control frame or a valid signed command.
    pub fn check(
        &mut self,
        bytes: &[u8],
        now_unix_ns: u64,
    ) -> Result<ReceivedCommand, CommandError> {
        let only_control = Expect {
            kinds: &[MessageKind::Control],
            pair_id: None,
            dof: None,
        };
        let control = |frame: &[u8]| match decode(frame, &only_control) {
            Ok((_, Message::Control(c))) => Ok(c),
            _ => Err(CommandError::Malformed("not a control frame")),
        };
        if bytes.len() > MAX_ENVELOPE_BYTES {
            return Err(CommandError::Malformed("too long"));
        }
        let Some(rest) = bytes.strip_prefix(&MAGIC) else {
            return control(bytes).map(ReceivedCommand::Unsigned);
        };
        let (&version, rest) = rest.split_first().ok_or(CommandError::Malformed("torn"))?;
        if version != VERSION {
            return Err(CommandError::Malformed("unknown envelope version"));
        }
        let (&origin_len, rest) = rest.split_first().ok_or(CommandError::Malformed("torn"))?;
        let origin_len = usize::from(origin_len);
        if origin_len > MAX_ORIGIN_BYTES || rest.len() < origin_len + 8 + 2 + MAC_BYTES {
            return Err(CommandError::Malformed("torn"));
        }
        let (origin, rest) = rest.split_at(origin_len);
        let (issued, rest) = rest.split_at(8);
        let (frame_len, rest) = rest.split_at(2);
        let frame_len = usize::from(u16::from_le_bytes([frame_len[0], frame_len[1]]));
        if rest.len() != frame_len + MAC_BYTES {
            return Err(CommandError::Malformed("torn"));
        }
        let (frame, tag) = rest.split_at(frame_len);
        let Some(key) = &self.key else {
            return Err(CommandError::BadMac);
        };
        let body = &bytes[..bytes.len() - MAC_BYTES];
        hmac::verify(&key.0, &signed_bytes(&self.station_key, body), tag)
            .map_err(|_| CommandError::BadMac)?;
        let origin = std::str::from_utf8(origin)
            .ok()
            .filter(|o| o.bytes().all(|b| b.is_ascii_graphic()))
            .ok_or(CommandError::Origin)?;
        let issued = u64::from_le_bytes(
            issued
                .try_into()
                .map_err(|_| CommandError::Malformed("torn"))?,
        );
        let skew = issued.abs_diff(now_unix_ns);
        if skew > MAX_SKEW_NS {
            return Err(CommandError::Skewed {
                skew_ms: skew / 1_000_000,
            });
        }
        if issued <= self.last_issued_ns {
            return Err(CommandError::Replayed);
        }
        let command = control(frame)?;
        self.last_issued_ns = issued;
        Ok(ReceivedCommand::Verified {
            command,
            origin: origin.to_owned(),
        })
    }
}

/// Now on the wall clock (Unix ns), for issuing and checking commands.
#[must_use]
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// Where an operator key is by default: `$TELEHAPTIC_OPERATOR_KEY`, else
/// `$XDG_CONFIG_HOME/telehaptic/operator.key`, else `~/.config/telehaptic/operator.key`, else
/// `operator.key` in the working directory. On one host every process of a deployment run by
/// one user finds the same key with no configuration.
#[must_use]
pub fn default_key_path() -> PathBuf {
    let env = |k| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    if let Some(p) = env("TELEHAPTIC_OPERATOR_KEY") {
        return p;
    }
    env("XDG_CONFIG_HOME")
        .or_else(|| env("HOME").map(|h| h.join(".config")))
        .map_or_else(
            || PathBuf::from("operator.key"),
            |c| c.join("telehaptic").join("operator.key"),
        )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reply_tag_binds_the_key_expression_the_nonce_and_the_payload() {
        let key = OperatorKey::from_bytes(&[7; KEY_BYTES]);
        let other = OperatorKey::from_bytes(&[8; KEY_BYTES]);
        let at = "telehaptic/t1/slave/recordings/index";
        let tag = key.tag_reply(at, "00ff", b"{}");
        assert!(key.verify_reply(at, "00ff", b"{}", &tag));
        assert!(
            !other.verify_reply(at, "00ff", b"{}", &tag),
            "another site's key"
        );
        assert!(!key.verify_reply("telehaptic/t1/master/recordings/index", "00ff", b"{}", &tag));
        assert!(
            !key.verify_reply(at, "00fe", b"{}", &tag),
            "a replayed answer"
        );
        assert!(
            !key.verify_reply(at, "00ff", b"{ }", &tag),
            "another payload"
        );
        assert!(!key.verify_reply(at, "00ff", b"{}", &tag[..31]));
        let (a, b) = (reply_nonce().unwrap(), reply_nonce().unwrap());
        assert_eq!(a.len(), 32);
        assert_ne!(a, b);
    }
    use crate::message::ControlCommand;

    const STATION: &str = "telehaptic/t1/slave/command";
    const T0: u64 = 1_800_000_000_000_000_000;

    fn key(b: u8) -> OperatorKey {
        OperatorKey::from_bytes(&[b; KEY_BYTES])
    }

    fn ack(seq: u32) -> ControlMessage {
        ControlMessage {
            seq,
            command: ControlCommand::AcknowledgeFault,
        }
    }

    #[test]
    fn a_signed_command_verifies_once_and_only_for_its_station_and_key() {
        let env = key(7)
            .sign(STATION, &ack(1), "web-status", T0 + 10)
            .unwrap();
        let mut v = CommandVerifier::new(Some(key(7)), STATION.into(), T0);
        assert_eq!(
            v.check(&env, T0 + 20).unwrap(),
            ReceivedCommand::Verified {
                command: ack(1),
                origin: "web-status".into()
            }
        );
        assert_eq!(v.check(&env, T0 + 30), Err(CommandError::Replayed));
        // Another station, another key, a command issued before the station started.
        let mut other =
            CommandVerifier::new(Some(key(7)), "telehaptic/t1/master/command".into(), T0);
        assert_eq!(other.check(&env, T0 + 20), Err(CommandError::BadMac));
        let mut wrong = CommandVerifier::new(Some(key(8)), STATION.into(), T0);
        assert_eq!(wrong.check(&env, T0 + 20), Err(CommandError::BadMac));
        let mut later = CommandVerifier::new(Some(key(7)), STATION.into(), T0 + 11);
        assert_eq!(later.check(&env, T0 + 20), Err(CommandError::Replayed));
        let mut keyless = CommandVerifier::new(None, STATION.into(), T0);
        assert_eq!(keyless.check(&env, T0 + 20), Err(CommandError::BadMac));
        // Too far from the clock.
        let mut v = CommandVerifier::new(Some(key(7)), STATION.into(), T0);
        assert!(matches!(
            v.check(&env, T0 + 11 * MAX_SKEW_NS / 10),
            Err(CommandError::Skewed { .. })
        ));
    }

    #[test]
    fn every_flipped_bit_is_refused_and_a_bare_frame_is_unsigned() {
        let env = key(7).sign(STATION, &ack(1), "console", T0 + 10).unwrap();
        for i in 0..env.len() * 8 {
            let mut bad = env.clone();
            bad[i / 8] ^= 1 << (i % 8);
            let mut v = CommandVerifier::new(Some(key(7)), STATION.into(), T0);
            assert!(
                !matches!(v.check(&bad, T0 + 20), Ok(ReceivedCommand::Verified { .. })),
                "bit {i}"
            );
        }
        let mut frame = [0u8; 64];
        let n = encode(1, &Message::Control(ack(3)), &mut frame).unwrap();
        let mut v = CommandVerifier::new(Some(key(7)), STATION.into(), T0);
        assert_eq!(
            v.check(&frame[..n], T0),
            Ok(ReceivedCommand::Unsigned(ack(3)))
        );
        for cut in 0..env.len() {
            assert!(v.check(&env[..cut], T0 + 20).is_err(), "cut at {cut}");
        }
        assert_eq!(
            key(7).sign(STATION, &ack(1), "a b", T0).unwrap_err(),
            CommandError::Origin
        );
    }

    #[test]
    fn the_golden_envelope_of_an_acknowledge() {
        let env = key(1).sign(STATION, &ack(2), "ws", 5).unwrap();
        let hex: String = env.iter().map(|b| format!("{b:02x}")).collect();
        // "THOC", version 1, origin "ws" (2 bytes), issued 5 (u64 LE), frame length 10 (u16
        // LE), then the frame: "TH", protocol 4, kind Control (5), pair 1 (u32 LE), seq 2
        // (varint), AcknowledgeFault (variant 3); then the 32-byte MAC.
        let head = concat!(
            "54484f43",
            "01",
            "02",
            "7773",
            "0500000000000000",
            "0a00",
            "5448",
            "05",
            "05",
            "01000000",
            "02",
            "03"
        );
        assert_eq!(&hex[..head.len()], head);
        assert_eq!(env.len(), head.len() / 2 + 32);
        // The MAC is HMAC-SHA256 over the context, the station's key, a NUL and the body.
        let mut m = b"telehaptic operator command v1\0".to_vec();
        m.extend_from_slice(STATION.as_bytes());
        m.push(0);
        m.extend_from_slice(&env[..env.len() - 32]);
        let tag = hmac::sign(&hmac::Key::new(hmac::HMAC_SHA256, &[1; 32]), &m);
        assert_eq!(&env[env.len() - 32..], tag.as_ref());
    }

    #[test]
    fn a_key_file_is_created_private_read_back_and_refused_when_others_may_read_it() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("site").join("operator.key");
        let a = OperatorKey::read_or_create(&path).unwrap();
        let mode = std::fs::metadata(&path).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600);
        let b = OperatorKey::read_or_create(&path).unwrap();
        let env = a.sign(STATION, &ack(1), "x", T0 + 1).unwrap();
        let mut v = CommandVerifier::new(Some(b), STATION.into(), T0);
        assert!(v.check(&env, T0 + 2).is_ok(), "the same key read back");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert!(matches!(
            OperatorKey::read(&path),
            Err(KeyFileError::Permissions { .. })
        ));
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        std::fs::write(&path, "abcd\n").unwrap();
        assert!(matches!(
            OperatorKey::read(&path),
            Err(KeyFileError::Malformed { .. })
        ));
    }
}
