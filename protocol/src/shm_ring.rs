//! A single-producer single-consumer ring of sample frames in a shared mapping, for two
//! stations on one host: the receiver creates the ring (a file in `/dev/shm`, mode 0600,
//! created exclusively, never through a symlink) and tells the sender its path and a random
//! token; the sender maps it and pushes frames; a futex wakes a receiver that sleeps.
//!
//! ```text
//!  0        64       128      192                      256 + i·SLOT_BYTES
//!  ┌────────┬────────┬────────┬────────────────────────┬──────────────────────┐
//!  │ header │ head   │ tail   │ wake (futex), sleeping │ slot i: len u16, frame│ …
//!  └────────┴────────┴────────┴────────────────────────┴──────────────────────┘
//!  header: magic "THSHMR01", token (16 bytes), slot count (u32), slot bytes (u32)
//! ```
//!
//! The producer writes a slot, then publishes `head` (release); the consumer reads `head`
//! (acquire), copies the slot out, then publishes `tail`. `head` and `tail` each have a cache
//! line. A full ring drops the newest frame and counts it: the receiver is then a whole ring
//! behind and the samples it has not read are already stale. A receiver that waits sets
//! `sleeping` and waits on `wake`; the producer bumps `wake` after each push of a batch and
//! calls `FUTEX_WAKE` only when someone sleeps, so a busy pair makes no system call at all.
//!
//! **The peer's memory is untrusted.** Everything read from the mapping is checked: a length
//! beyond a frame, or a `head` more than a ring ahead of `tail`, is refused and counted, never
//! trusted as an index. The bytes are copied out of the mapping before anything decodes them.

use std::fs::{File, OpenOptions};
use std::io;
use std::num::NonZeroUsize;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

use nix::sys::mman::{MapFlags, ProtFlags, mmap, munmap};
use thiserror::Error;

use crate::link::Frame;
use crate::message::MAX_FRAME_BYTES;

/// The header's magic.
pub const RING_MAGIC: [u8; 8] = *b"THSHMR01";
/// Frames a ring holds: 25 ms of a 10 kHz stream.
pub const RING_SLOTS: u32 = 256;
/// One slot: a little-endian `u16` length, then the frame's bytes.
pub const SLOT_BYTES: usize = 2 + MAX_FRAME_BYTES;
const HEAD: usize = 64;
const TAIL: usize = 128;
const WAKE: usize = 192;
const SLEEPING: usize = 196;
const SLOTS: usize = 256;
/// The mapping's size.
pub const RING_BYTES: usize = SLOTS + RING_SLOTS as usize * SLOT_BYTES;

/// A ring that could not be made or opened.
#[derive(Debug, Error)]
pub enum RingError {
    /// Creating, opening or mapping the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// The file is not a ring this station created for us: wrong size, magic, token,
    /// geometry, or another user's file.
    #[error("{path} is not the peer's ring ({why})")]
    NotTheRing {
        /// The file.
        path: PathBuf,
        /// What did not match.
        why: &'static str,
    },
}

/// A ring's mapping (unmapped on drop).
struct Mapping {
    base: NonNull<u8>,
}

// SAFETY: the mapping is plain shared memory; all access goes through atomics or through
// copies into owned buffers, from the one thread that owns the producer or consumer.
#[allow(unsafe_code)]
unsafe impl Send for Mapping {}

#[allow(unsafe_code)]
impl Mapping {
    fn map(file: &File, path: &Path) -> Result<Self, RingError> {
        let len = NonZeroUsize::new(RING_BYTES).expect("non-zero");
        // SAFETY: a fresh shared mapping of a file we hold open, of exactly its size.
        let base = unsafe {
            mmap(
                None,
                len,
                ProtFlags::PROT_READ | ProtFlags::PROT_WRITE,
                MapFlags::MAP_SHARED,
                file,
                0,
            )
        }
        .map_err(|e| RingError::Io {
            path: path.to_owned(),
            source: e.into(),
        })?;
        Ok(Self { base: base.cast() })
    }

    fn atomic_u64(&self, offset: usize) -> &AtomicU64 {
        // SAFETY: `offset` is one of the header's 8-aligned fields inside the mapping, which
        // is page-aligned and lives as long as `self`.
        unsafe { &*self.base.as_ptr().add(offset).cast::<AtomicU64>() }
    }

    fn atomic_u32(&self, offset: usize) -> &AtomicU32 {
        // SAFETY: as `atomic_u64`, for the 4-aligned futex words.
        unsafe { &*self.base.as_ptr().add(offset).cast::<AtomicU32>() }
    }

    fn slot_ptr(&self, index: u64) -> *mut u8 {
        let i = (index % u64::from(RING_SLOTS)) as usize;
        // SAFETY: `i < RING_SLOTS`, so the slot lies inside the mapping.
        unsafe { self.base.as_ptr().add(SLOTS + i * SLOT_BYTES) }
    }

    fn header(&self) -> [u8; 32] {
        let mut h = [0u8; 32];
        // SAFETY: the first 32 bytes of the mapping, copied out.
        unsafe { std::ptr::copy_nonoverlapping(self.base.as_ptr(), h.as_mut_ptr(), 32) };
        h
    }
}

#[allow(unsafe_code)]
impl Drop for Mapping {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, unmapped once.
        let _ = unsafe { munmap(self.base.cast(), RING_BYTES) };
    }
}

fn futex(word: &AtomicU32, op: libc::c_int, value: u32, timeout: Option<&libc::timespec>) {
    let ts = timeout.map_or(std::ptr::null(), std::ptr::from_ref);
    // SAFETY: FUTEX_WAIT/FUTEX_WAKE on a 4-aligned word of a shared mapping (not
    // FUTEX_PRIVATE: the peer is another process); the kernel only reads the word.
    #[allow(unsafe_code)]
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            op,
            value,
            ts,
            std::ptr::null::<u32>(),
            0,
        );
    }
}

/// The receiving end: creates the ring, removes its file when dropped.
pub struct RingReceiver {
    map: Mapping,
    path: PathBuf,
    token: [u8; 16],
    refused: u64,
}

impl std::fmt::Debug for RingReceiver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RingReceiver")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl RingReceiver {
    /// Creates a ring at `dir/telehaptic-<tag>-<random>` (mode 0600, exclusively).
    ///
    /// # Errors
    /// [`RingError::Io`] if the file cannot be made or mapped.
    pub fn create(dir: &Path, tag: &str) -> Result<Self, RingError> {
        let mut token = [0u8; 16];
        ring::rand::SecureRandom::fill(&ring::rand::SystemRandom::new(), &mut token).map_err(
            |_| RingError::Io {
                path: dir.to_owned(),
                source: io::Error::other("no random token"),
            },
        )?;
        let hex: String = token[..8].iter().map(|b| format!("{b:02x}")).collect();
        // A ring of the same station's previous incarnation (killed, so it never removed its
        // own) is removed: nothing reads it any more.
        let prefix = format!("telehaptic-{tag}-");
        if let Ok(entries) = std::fs::read_dir(dir) {
            for e in entries.flatten() {
                let name = e.file_name();
                let name = name.to_string_lossy();
                if name.len() == prefix.len() + 16 && name.starts_with(&prefix) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        let path = dir.join(format!("telehaptic-{tag}-{hex}"));
        let io = |source| RingError::Io {
            path: path.clone(),
            source,
        };
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .map_err(io)?;
        file.set_len(RING_BYTES as u64).map_err(io)?;
        let map = Mapping::map(&file, &path)?;
        let mut header = [0u8; 32];
        header[..8].copy_from_slice(&RING_MAGIC);
        header[8..24].copy_from_slice(&token);
        header[24..28].copy_from_slice(&RING_SLOTS.to_le_bytes());
        header[28..32].copy_from_slice(&(SLOT_BYTES as u32).to_le_bytes());
        // SAFETY: the mapping's first 32 bytes; nobody else knows the file yet.
        #[allow(unsafe_code)]
        unsafe {
            std::ptr::copy_nonoverlapping(header.as_ptr(), map.base.as_ptr(), 32);
        };
        Ok(Self {
            map,
            path,
            token,
            refused: 0,
        })
    }

    /// The file, for the peer.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The token the peer must find in the header.
    #[must_use]
    pub fn token(&self) -> [u8; 16] {
        self.token
    }

    /// Entries the peer wrote that were not frames (refused, counted).
    #[must_use]
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// The next frame, if one is waiting.
    pub fn try_recv(&mut self) -> Option<Frame> {
        loop {
            let tail_word = self.map.atomic_u64(TAIL);
            let tail = tail_word.load(Ordering::Relaxed);
            let head = self.map.atomic_u64(HEAD).load(Ordering::Acquire);
            if head == tail {
                return None;
            }
            if head.wrapping_sub(tail) > u64::from(RING_SLOTS) {
                // Not a ring any more: skip to the producer's head.
                self.refused += 1;
                tail_word.store(head, Ordering::Release);
                return None;
            }
            let mut slot = [0u8; SLOT_BYTES];
            // SAFETY: a slot inside the mapping, copied out before it is read.
            #[allow(unsafe_code)]
            unsafe {
                std::ptr::copy_nonoverlapping(
                    self.map.slot_ptr(tail),
                    slot.as_mut_ptr(),
                    SLOT_BYTES,
                );
            };
            tail_word.store(tail.wrapping_add(1), Ordering::Release);
            let len = usize::from(u16::from_le_bytes([slot[0], slot[1]]));
            if len <= MAX_FRAME_BYTES
                && let Ok(f) = Frame::from_slice(&slot[2..2 + len])
            {
                return Some(f);
            }
            self.refused += 1;
        }
    }

    /// Waits up to `timeout` for a frame, asleep on the futex.
    pub fn recv_timeout(&mut self, timeout: Duration) -> Option<Frame> {
        if let Some(f) = self.try_recv() {
            return Some(f);
        }
        self.map.atomic_u32(SLEEPING).store(1, Ordering::SeqCst);
        let seen = self.map.atomic_u32(WAKE).load(Ordering::SeqCst);
        let got = self.try_recv();
        if got.is_none() {
            let ts = libc::timespec {
                tv_sec: timeout.as_secs() as libc::time_t,
                tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
            };
            futex(self.map.atomic_u32(WAKE), libc::FUTEX_WAIT, seen, Some(&ts));
        }
        self.map.atomic_u32(SLEEPING).store(0, Ordering::SeqCst);
        got.or_else(|| self.try_recv())
    }
}

impl Drop for RingReceiver {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// How long a ring may stay full before its sender takes the reader for gone (a killed
/// process leaves its ring mapped but unread): eight rings' worth of a 10 kHz stream, far
/// beyond the stalls a loaded two-core machine gives a link thread.
pub const READER_GONE: Duration = Duration::from_millis(200);

/// The sending end: maps the peer's ring.
pub struct RingSender {
    map: Mapping,
    dropped: u64,
    full_since: Option<std::time::Instant>,
}

impl std::fmt::Debug for RingSender {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RingSender")
            .field("dropped", &self.dropped)
            .finish_non_exhaustive()
    }
}

impl RingSender {
    /// Opens the peer's ring at `path`, which must carry `token` and belong to this user.
    ///
    /// # Errors
    /// [`RingError`]: not openable, or not the peer's ring.
    pub fn open(path: &Path, token: &[u8; 16]) -> Result<Self, RingError> {
        let io = |source| RingError::Io {
            path: path.to_owned(),
            source,
        };
        let not = |why| RingError::NotTheRing {
            path: path.to_owned(),
            why,
        };
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOFOLLOW)
            .open(path)
            .map_err(io)?;
        let meta = file.metadata().map_err(io)?;
        if meta.len() != RING_BYTES as u64 {
            return Err(not("size"));
        }
        if meta.uid() != nix::unistd::getuid().as_raw() {
            return Err(not("another user's file"));
        }
        let map = Mapping::map(&file, path)?;
        let h = map.header();
        if h[..8] != RING_MAGIC {
            return Err(not("magic"));
        }
        if h[8..24] != token[..] {
            return Err(not("token"));
        }
        if h[24..28] != RING_SLOTS.to_le_bytes() || h[28..32] != (SLOT_BYTES as u32).to_le_bytes() {
            return Err(not("geometry"));
        }
        Ok(Self {
            map,
            dropped: 0,
            full_since: None,
        })
    }

    /// Whether the ring has been full for [`READER_GONE`]: nobody reads it any more.
    #[must_use]
    pub fn reader_gone(&self) -> bool {
        self.full_since.is_some_and(|t| t.elapsed() >= READER_GONE)
    }

    /// Frames dropped because the ring was full.
    #[must_use]
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Pushes `frames` (dropping what does not fit) and wakes a sleeping receiver once.
    pub fn send(&mut self, frames: &[Frame]) {
        let head_word = self.map.atomic_u64(HEAD);
        let mut head = head_word.load(Ordering::Relaxed);
        for frame in frames {
            let tail = self.map.atomic_u64(TAIL).load(Ordering::Acquire);
            if head.wrapping_sub(tail) >= u64::from(RING_SLOTS) {
                self.dropped += 1;
                self.full_since.get_or_insert_with(std::time::Instant::now);
                continue;
            }
            self.full_since = None;
            let bytes = frame.as_slice();
            let dst = self.map.slot_ptr(head);
            // SAFETY: a slot inside the mapping that the consumer has released (head − tail
            // < slots); the length then the bytes, both within SLOT_BYTES.
            #[allow(unsafe_code)]
            unsafe {
                std::ptr::copy_nonoverlapping((bytes.len() as u16).to_le_bytes().as_ptr(), dst, 2);
                std::ptr::copy_nonoverlapping(bytes.as_ptr(), dst.add(2), bytes.len());
            };
            head = head.wrapping_add(1);
            head_word.store(head, Ordering::Release);
        }
        let (wake, sleeping) = (self.map.atomic_u32(WAKE), self.map.atomic_u32(SLEEPING));
        wake.fetch_add(1, Ordering::SeqCst);
        if sleeping.load(Ordering::SeqCst) != 0 {
            futex(wake, libc::FUTEX_WAKE, 1, None);
        }
    }
}

/// Where rings are made: `/dev/shm` when this system has it.
#[must_use]
pub fn default_dir() -> Option<PathBuf> {
    let dir = PathBuf::from("/dev/shm");
    dir.is_dir().then_some(dir)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::{Message, Sample};

    fn frame(seq: u32) -> Frame {
        Frame::encode(
            1,
            &Message::Sample(Sample {
                seq,
                ..Sample::zeros(1)
            }),
        )
        .unwrap()
    }

    fn dir() -> tempfile::TempDir {
        tempfile::tempdir().unwrap()
    }

    #[test]
    fn frames_cross_in_order_and_a_full_ring_drops_the_newest() {
        let d = dir();
        let mut rx = RingReceiver::create(d.path(), "t").unwrap();
        let mut tx = RingSender::open(rx.path(), &rx.token()).unwrap();
        let frames: Vec<Frame> = (0..RING_SLOTS + 10).map(frame).collect();
        tx.send(&frames);
        assert_eq!(tx.dropped(), 10);
        for f in &frames[..RING_SLOTS as usize] {
            assert_eq!(rx.try_recv().as_ref(), Some(f));
        }
        assert_eq!(rx.try_recv(), None);
        tx.send(&frames[..1]);
        assert_eq!(rx.recv_timeout(Duration::from_millis(1)), Some(frames[0]));
    }

    #[test]
    fn a_ring_nobody_reads_tells_its_sender_and_a_restart_removes_it() {
        let d = dir();
        let rx = RingReceiver::create(d.path(), "gone").unwrap();
        let mut tx = RingSender::open(rx.path(), &rx.token()).unwrap();
        let frames: Vec<Frame> = (0..RING_SLOTS + 1).map(frame).collect();
        tx.send(&frames);
        assert!(!tx.reader_gone(), "full for an instant is a stall");
        std::thread::sleep(READER_GONE);
        tx.send(&frames[..1]);
        assert!(tx.reader_gone());
        // The same station again (its predecessor was killed and left its ring).
        let old = rx.path().to_owned();
        std::mem::forget(rx);
        let again = RingReceiver::create(d.path(), "gone").unwrap();
        assert!(!old.exists() && again.path().exists());
    }

    #[test]
    fn a_sleeping_receiver_is_woken_by_another_process_s_push() {
        let d = dir();
        let mut rx = RingReceiver::create(d.path(), "w").unwrap();
        let (path, token) = (rx.path().to_owned(), rx.token());
        let sender = std::thread::spawn(move || {
            let mut tx = RingSender::open(&path, &token).unwrap();
            std::thread::sleep(Duration::from_millis(50));
            tx.send(&[frame(7)]);
        });
        let start = std::time::Instant::now();
        let got = rx.recv_timeout(Duration::from_secs(5));
        assert_eq!(got, Some(frame(7)));
        assert!(
            start.elapsed() < Duration::from_secs(4),
            "woken, not timed out"
        );
        sender.join().unwrap();
    }

    #[test]
    fn only_the_ring_with_its_token_opens_and_garbage_in_it_is_refused() {
        let d = dir();
        let mut rx = RingReceiver::create(d.path(), "g").unwrap();
        let err = RingSender::open(rx.path(), &[0; 16]).unwrap_err();
        assert!(err.to_string().contains("token"), "{err}");
        let other = d.path().join("plain");
        std::fs::write(&other, vec![0u8; RING_BYTES]).unwrap();
        assert!(RingSender::open(&other, &rx.token()).is_err());
        let link = d.path().join("link");
        std::os::unix::fs::symlink(rx.path(), &link).unwrap();
        assert!(RingSender::open(&link, &rx.token()).is_err(), "no symlinks");
        // A peer that writes a length beyond a frame, and a head far beyond the tail.
        let tx = RingSender::open(rx.path(), &rx.token()).unwrap();
        #[allow(unsafe_code)]
        // SAFETY: the first slot of the test's own mapping.
        unsafe {
            std::ptr::copy_nonoverlapping([0xff, 0xff].as_ptr(), tx.map.slot_ptr(0), 2);
        };
        tx.map.atomic_u64(HEAD).store(1, Ordering::Release);
        assert_eq!(rx.try_recv(), None);
        assert_eq!(rx.refused(), 1);
        tx.map.atomic_u64(HEAD).store(1 << 40, Ordering::Release);
        assert_eq!(rx.try_recv(), None);
        assert_eq!(rx.refused(), 2);
        let path = rx.path().to_owned();
        drop(rx);
        assert!(!path.exists(), "the receiver removes its ring");
    }
}
