//! Sealed sample datagrams: a sample batch ([`crate::batch`]) sent as one UDP datagram,
//! encrypted and authenticated with ChaCha20-Poly1305 under a key the two stations agreed on
//! for this pairing, with a replay window. The datagram path of `sample_path` carries them.
//!
//! ```text
//!  0      2     3      4                 12                          len-16      len
//!  ┌──────┬─────┬──────┬─────────────────┬───────────────────────────┬───────────┐
//!  │ "TD" │ ver │ dir  │ counter (u64 LE)│ ciphertext of a TB batch  │ tag (16)  │
//!  └──────┴─────┴──────┴─────────────────┴───────────────────────────┴───────────┘
//!   header (12 bytes) = the AEAD's associated data; nonce = dir (u32 LE) ‖ counter (u64 LE)
//! ```
//!
//! - **Keys.** Each pairing agrees on fresh keys by X25519 between two ephemeral keys whose
//!   public halves travel over the authenticated control path (Zenoh, mutual TLS between
//!   sites): [`KeyExchange`]. HKDF-SHA256 of the shared secret, salted with the trial's
//!   context and both public keys, gives one key per direction, so a nonce is never used twice
//!   under one key even though both stations count from 1.
//! - **Replay.** A receiver takes a counter once, within the 64 below the highest it has
//!   authenticated ([`ReplayWindow`], as IPsec's anti-replay window); older or repeated
//!   datagrams are refused, so a captured datagram cannot be played again, and a reordered one
//!   within the window is still delivered (the sequence tracker above decides whether it is
//!   stale).
//! - **Why not DTLS or QUIC.** The project's QUIC link (quinn) measured 137.5 µs round-trip p50
//!   on loopback against 30.9 µs for raw UDP: every datagram crosses quinn's endpoint and
//!   connection tasks. A datagram sealed in place costs one AEAD pass (about a microsecond for
//!   a packet of ten samples) on the link thread and one `sendto`; the key agreement, the only
//!   part that needs a handshake, rides on the TLS-authenticated control path.
//!
//! Sealing and opening work in buffers the caller owns and reuses: no allocation per datagram.

use ring::aead::{Aad, CHACHA20_POLY1305, LessSafeKey, NONCE_LEN, Nonce, UnboundKey};
use ring::agreement::{self, EphemeralPrivateKey, UnparsedPublicKey, X25519};
use ring::hkdf;
use ring::rand::SystemRandom;
use thiserror::Error;

use crate::batch::MAX_BATCH_BYTES;
use crate::message::Role;

/// The first two bytes of every sealed datagram.
pub const DATAGRAM_MAGIC: [u8; 2] = *b"TD";
/// The format's version (byte 2).
pub const DATAGRAM_VERSION: u8 = 1;
/// Header bytes: magic, version, direction, counter.
pub const HEADER_BYTES: usize = 12;
/// The Poly1305 tag.
pub const TAG_BYTES: usize = 16;
/// The largest datagram a receiver takes: a full batch, sealed.
pub const MAX_DATAGRAM_BYTES: usize = HEADER_BYTES + MAX_BATCH_BYTES + TAG_BYTES;
/// X25519 public key bytes.
pub const PUBLIC_KEY_BYTES: usize = 32;

/// A datagram that is not a sealed batch from the peer, or a key that could not be made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SealError {
    /// Shorter than a header and a tag.
    #[error("a datagram of {len} bytes is shorter than a sealed one")]
    TooShort {
        /// Its length.
        len: usize,
    },
    /// Longer than [`MAX_DATAGRAM_BYTES`] (or a batch longer than a full one to seal).
    #[error("{len} bytes exceed a sealed batch's {MAX_DATAGRAM_BYTES}")]
    Oversize {
        /// Its length.
        len: usize,
    },
    /// Not `TD`.
    #[error("not a sealed datagram (magic)")]
    Magic,
    /// Another version of the format.
    #[error("sealed datagram version {0}, this station speaks {DATAGRAM_VERSION}")]
    Version(u8),
    /// Sent in this station's own direction (a reflection) or an unknown one.
    #[error("a datagram for the other direction ({0})")]
    Direction(u8),
    /// A counter already taken, or older than the replay window.
    #[error("counter {0} replayed or older than the replay window")]
    Replayed(u64),
    /// The tag does not verify: forged, corrupted, or sealed under another pairing's key.
    #[error("the datagram does not authenticate")]
    Forged,
    /// The counter is exhausted (2^64 datagrams: never, at 10 kHz).
    #[error("the sending counter is exhausted")]
    Exhausted,
    /// The key agreement failed (the peer's public key is not a valid X25519 point, or the
    /// system's random source failed).
    #[error("key agreement failed")]
    KeyAgreement,
}

fn direction_of(sender: Role) -> u8 {
    match sender {
        Role::Master => 0,
        Role::Slave => 1,
    }
}

fn nonce(direction: u8, counter: u64) -> Nonce {
    let mut n = [0u8; NONCE_LEN];
    n[..4].copy_from_slice(&u32::from(direction).to_le_bytes());
    n[4..].copy_from_slice(&counter.to_le_bytes());
    Nonce::assume_unique_for_key(n)
}

fn aead_key(bytes: &[u8; 32]) -> LessSafeKey {
    LessSafeKey::new(UnboundKey::new(&CHACHA20_POLY1305, bytes).expect("a 32-byte key"))
}

/// Seals this station's outgoing batches.
pub struct Sealer {
    key: LessSafeKey,
    direction: u8,
    counter: u64,
}

impl std::fmt::Debug for Sealer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sealer")
            .field("direction", &self.direction)
            .field("counter", &self.counter)
            .finish_non_exhaustive()
    }
}

impl Sealer {
    /// A sealer for `sender`'s direction under `key`.
    #[must_use]
    pub fn new(sender: Role, key: &[u8; 32]) -> Self {
        Self {
            key: aead_key(key),
            direction: direction_of(sender),
            counter: 0,
        }
    }

    /// Seals `batch` into `out` (cleared first; no allocation once `out` has
    /// [`MAX_DATAGRAM_BYTES`] of capacity).
    ///
    /// # Errors
    /// [`SealError::Oversize`] for more than a full batch, [`SealError::Exhausted`].
    pub fn seal(&mut self, batch: &[u8], out: &mut Vec<u8>) -> Result<(), SealError> {
        if batch.len() > MAX_BATCH_BYTES {
            return Err(SealError::Oversize { len: batch.len() });
        }
        self.counter = self.counter.checked_add(1).ok_or(SealError::Exhausted)?;
        out.clear();
        out.extend_from_slice(&DATAGRAM_MAGIC);
        out.push(DATAGRAM_VERSION);
        out.push(self.direction);
        out.extend_from_slice(&self.counter.to_le_bytes());
        out.extend_from_slice(batch);
        let (header, body) = out.split_at_mut(HEADER_BYTES);
        let tag = self
            .key
            .seal_in_place_separate_tag(
                nonce(self.direction, self.counter),
                Aad::from(&*header),
                body,
            )
            .map_err(|_| SealError::Oversize { len: batch.len() })?;
        out.extend_from_slice(tag.as_ref());
        Ok(())
    }
}

/// The 64 counters below the highest authenticated one, as a bitmap (bit `i`: counter
/// `highest − i` was taken).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayWindow {
    highest: u64,
    seen: u64,
}

impl ReplayWindow {
    /// The window's width.
    pub const WIDTH: u64 = 64;

    /// Whether `counter` may be taken (checked before authentication, so a forged datagram
    /// costs no AEAD pass when its counter is stale).
    #[must_use]
    pub fn admits(&self, counter: u64) -> bool {
        if counter == 0 {
            return false;
        }
        if counter > self.highest {
            return true;
        }
        let back = self.highest - counter;
        back < Self::WIDTH && self.seen & (1 << back) == 0
    }

    /// Takes `counter` (after it authenticated).
    pub fn take(&mut self, counter: u64) {
        if counter > self.highest {
            let shift = counter - self.highest;
            self.seen = if shift >= Self::WIDTH {
                0
            } else {
                self.seen << shift
            };
            self.seen |= 1;
            self.highest = counter;
        } else {
            self.seen |= 1 << (self.highest - counter);
        }
    }

    /// The highest counter taken.
    #[must_use]
    pub fn highest(&self) -> u64 {
        self.highest
    }
}

/// Opens the peer's datagrams.
pub struct Opener {
    key: LessSafeKey,
    direction: u8,
    window: ReplayWindow,
}

impl std::fmt::Debug for Opener {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Opener")
            .field("direction", &self.direction)
            .field("window", &self.window)
            .finish_non_exhaustive()
    }
}

/// An opened datagram: its counter and the batch inside.
#[derive(Debug, PartialEq, Eq)]
pub struct Opened<'a> {
    /// The sender's counter (newer than any before it when it moved the window up).
    pub counter: u64,
    /// Whether it is the newest datagram so far (the one a receiver may learn the peer's
    /// address from).
    pub newest: bool,
    /// The sample batch.
    pub batch: &'a [u8],
}

impl Opener {
    /// An opener for datagrams `sender` sealed under `key`.
    #[must_use]
    pub fn new(sender: Role, key: &[u8; 32]) -> Self {
        Self {
            key: aead_key(key),
            direction: direction_of(sender),
            window: ReplayWindow::default(),
        }
    }

    /// Checks, authenticates and decrypts `datagram` in place.
    ///
    /// # Errors
    /// [`SealError`]: the datagram is refused and the window does not move.
    pub fn open<'a>(&mut self, datagram: &'a mut [u8]) -> Result<Opened<'a>, SealError> {
        let len = datagram.len();
        if len < HEADER_BYTES + TAG_BYTES {
            return Err(SealError::TooShort { len });
        }
        if len > MAX_DATAGRAM_BYTES {
            return Err(SealError::Oversize { len });
        }
        if datagram[..2] != DATAGRAM_MAGIC {
            return Err(SealError::Magic);
        }
        if datagram[2] != DATAGRAM_VERSION {
            return Err(SealError::Version(datagram[2]));
        }
        if datagram[3] != self.direction {
            return Err(SealError::Direction(datagram[3]));
        }
        let counter = u64::from_le_bytes(datagram[4..12].try_into().expect("8 bytes"));
        if !self.window.admits(counter) {
            return Err(SealError::Replayed(counter));
        }
        let (header, body) = datagram.split_at_mut(HEADER_BYTES);
        let plain = self
            .key
            .open_in_place(nonce(self.direction, counter), Aad::from(&*header), body)
            .map_err(|_| SealError::Forged)?;
        let newest = counter > self.window.highest();
        self.window.take(counter);
        Ok(Opened {
            counter,
            newest,
            batch: plain,
        })
    }
}

/// One side of a pairing's key agreement: an ephemeral X25519 key, used once.
pub struct KeyExchange {
    private: EphemeralPrivateKey,
    public: [u8; PUBLIC_KEY_BYTES],
}

impl std::fmt::Debug for KeyExchange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KeyExchange").finish_non_exhaustive()
    }
}

struct KeyPairLen;

impl hkdf::KeyType for KeyPairLen {
    fn len(&self) -> usize {
        64
    }
}

impl KeyExchange {
    /// A fresh ephemeral key.
    ///
    /// # Errors
    /// [`SealError::KeyAgreement`] if the system's random source fails.
    pub fn new() -> Result<Self, SealError> {
        let private = EphemeralPrivateKey::generate(&X25519, &SystemRandom::new())
            .map_err(|_| SealError::KeyAgreement)?;
        let public = private
            .compute_public_key()
            .map_err(|_| SealError::KeyAgreement)?
            .as_ref()
            .try_into()
            .map_err(|_| SealError::KeyAgreement)?;
        Ok(Self { private, public })
    }

    /// The public half, for the peer.
    #[must_use]
    pub fn public(&self) -> [u8; PUBLIC_KEY_BYTES] {
        self.public
    }

    /// Agrees with the peer's public key: this station (`role`)'s sealer and its opener of
    /// the peer's datagrams. `context` names the pairing (the trial), so keys of one trial
    /// never open another's.
    ///
    /// # Errors
    /// [`SealError::KeyAgreement`] for an invalid peer key.
    pub fn agree(
        self,
        role: Role,
        peer_public: &[u8; PUBLIC_KEY_BYTES],
        context: &[u8],
    ) -> Result<(Sealer, Opener), SealError> {
        let mine = self.public;
        let (master_pub, slave_pub) = match role {
            Role::Master => (mine, *peer_public),
            Role::Slave => (*peer_public, mine),
        };
        agreement::agree_ephemeral(
            self.private,
            &UnparsedPublicKey::new(&X25519, peer_public),
            |secret| {
                let prk = hkdf::Salt::new(hkdf::HKDF_SHA256, b"telehaptic sealed samples v1")
                    .extract(secret);
                let info = [context, &master_pub[..], &slave_pub[..]];
                let mut keys = [0u8; 64];
                prk.expand(&info, KeyPairLen)
                    .and_then(|okm| okm.fill(&mut keys))
                    .map(|()| keys)
            },
        )
        .map_err(|_| SealError::KeyAgreement)?
        .map_err(|_| SealError::KeyAgreement)
        .map(|keys| {
            let (m2s, s2m): ([u8; 32], [u8; 32]) = (
                keys[..32].try_into().expect("32"),
                keys[32..].try_into().expect("32"),
            );
            match role {
                Role::Master => (
                    Sealer::new(Role::Master, &m2s),
                    Opener::new(Role::Slave, &s2m),
                ),
                Role::Slave => (
                    Sealer::new(Role::Slave, &s2m),
                    Opener::new(Role::Master, &m2s),
                ),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::encode_batch;

    fn pair() -> ((Sealer, Opener), (Sealer, Opener)) {
        let (m, s) = (KeyExchange::new().unwrap(), KeyExchange::new().unwrap());
        let (mp, sp) = (m.public(), s.public());
        (
            m.agree(Role::Master, &sp, b"trial-a").unwrap(),
            s.agree(Role::Slave, &mp, b"trial-a").unwrap(),
        )
    }

    #[test]
    fn both_directions_open_what_the_other_sealed_and_nothing_else() {
        let ((mut m_seal, mut m_open), (mut s_seal, mut s_open)) = pair();
        let mut batch = Vec::new();
        encode_batch(&[&[1u8, 2, 3][..], &[4, 5]], &mut batch).unwrap();
        let mut d = Vec::new();
        m_seal.seal(&batch, &mut d).unwrap();
        assert_eq!(d.len(), HEADER_BYTES + batch.len() + TAG_BYTES);
        // The master's own opener refuses its datagram (a reflection).
        assert_eq!(m_open.open(&mut d.clone()), Err(SealError::Direction(0)));
        let mut copy = d.clone();
        let opened = s_open.open(&mut copy).unwrap();
        assert_eq!((opened.counter, opened.newest), (1, true));
        assert_eq!(opened.batch, &batch[..]);
        // Played again: refused.
        assert_eq!(s_open.open(&mut d.clone()), Err(SealError::Replayed(1)));
        s_seal.seal(&batch, &mut d).unwrap();
        assert_eq!(m_open.open(&mut d).unwrap().batch, &batch[..]);
    }

    #[test]
    fn a_flipped_bit_anywhere_or_another_trials_key_is_forged() {
        let key = [3u8; 32];
        let mut d = Vec::new();
        Sealer::new(Role::Master, &key)
            .seal(b"TB\x00", &mut d)
            .unwrap();
        for i in 0..d.len() {
            let mut bad = d.clone();
            bad[i] ^= 0x10;
            assert!(
                Opener::new(Role::Master, &key).open(&mut bad).is_err(),
                "byte {i}"
            );
        }
        assert!(Opener::new(Role::Master, &key).open(&mut d.clone()).is_ok());
        // Keys agreed for another trial do not open this one's datagrams.
        let (m, s) = (KeyExchange::new().unwrap(), KeyExchange::new().unwrap());
        let (mp, sp) = (m.public(), s.public());
        let (mut seal, _) = m.agree(Role::Master, &sp, b"trial-b").unwrap();
        let (_, mut open) = s.agree(Role::Slave, &mp, b"trial-a").unwrap();
        seal.seal(b"TB\x00", &mut d).unwrap();
        assert_eq!(open.open(&mut d), Err(SealError::Forged));
    }

    #[test]
    fn the_window_takes_each_counter_once_and_refuses_what_fell_behind() {
        let mut w = ReplayWindow::default();
        assert!(!w.admits(0));
        for c in [5, 3, 4, 70, 7, 69] {
            assert!(w.admits(c), "{c}");
            w.take(c);
            assert!(!w.admits(c), "{c} again");
        }
        // 70 − 63 = 7 is the oldest counter still in the window (and was taken); 6 is gone.
        assert!(w.admits(8) && !w.admits(7) && !w.admits(6) && !w.admits(3));
        w.take(1_000);
        assert!(w.admits(999) && w.admits(1_000 - 63) && !w.admits(1_000 - 64) && !w.admits(70));
    }

    proptest::proptest! {
        /// Whatever arrives, opening returns a verdict and never panics; only what this
        /// opener's key sealed is ever accepted.
        #[test]
        fn arbitrary_datagrams_are_refused_not_panicked_on(
            bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..MAX_DATAGRAM_BYTES + 64),
        ) {
            let mut open = Opener::new(Role::Master, &[9u8; 32]);
            let mut copy = bytes.clone();
            proptest::prop_assert!(open.open(&mut copy).is_err());
        }
    }

    #[test]
    fn golden_bytes() {
        // A fixed key and counter: ChaCha20-Poly1305 is deterministic, so the bytes are too.
        // Checked against an independent implementation (pyca/cryptography's
        // `ChaCha20Poly1305(bytes([7] * 32)).encrypt(nonce, b"TB\0", header)`).
        let key = [7u8; 32];
        let mut seal = Sealer::new(Role::Slave, &key);
        let mut d = Vec::new();
        seal.seal(b"TB\x00", &mut d).unwrap();
        assert_eq!(
            d,
            [
                b'T', b'D', 1, 1, 1, 0, 0, 0, 0, 0, 0,
                0, // header: slave → master, counter 1
                113, 228, 57, // ciphertext of "TB\0"
                66, 3, 204, 193, 1, 99, 61, 123, 54, 255, 25, 21, 90, 144, 59, 168, // tag
            ]
        );
        let mut open = Opener::new(Role::Slave, &key);
        assert_eq!(open.open(&mut d).unwrap().batch, b"TB\x00");
    }
}
