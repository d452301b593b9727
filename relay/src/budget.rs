//! The bytes the relay holds for release, bounded per direction and in all.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The most bytes one direction holds for release. Beyond it a stream's reader waits (the
/// sender sees TCP's back-pressure) and datagrams are dropped ([`crate::direction_stats::DirectionReport::dropped_full`]).
/// 16 MiB is 6.7 s of a 10 kHz pair's Zenoh stream at the 2.4 MB/s measured on loopback.
pub const MAX_HELD_BYTES_PER_DIRECTION: usize = 16 << 20;
/// The most bytes the whole relay holds for release.
pub const MAX_HELD_BYTES: usize = 256 << 20;

/// The bytes a direction holds for release, against its bound and the relay's.
#[derive(Debug)]
pub struct HeldBudget {
    direction: AtomicUsize,
    relay: Arc<AtomicUsize>,
    /// Set when the release thread has gone: a waiting reader stops waiting.
    closed: AtomicBool,
}

/// Bytes reserved in a [`HeldBudget`] for one frame; given back when dropped.
#[derive(Debug)]
pub struct Reservation {
    bytes: usize,
    budget: Option<Arc<HeldBudget>>,
}

impl Reservation {
    /// A frame outside any budget (tests of the release loop).
    #[must_use]
    pub fn untracked() -> Self {
        Self {
            bytes: 0,
            budget: None,
        }
    }
}

impl Drop for Reservation {
    fn drop(&mut self) {
        if let Some(b) = &self.budget {
            b.direction.fetch_sub(self.bytes, Ordering::AcqRel);
            b.relay.fetch_sub(self.bytes, Ordering::AcqRel);
        }
    }
}

impl HeldBudget {
    pub(crate) fn new(relay: Arc<AtomicUsize>) -> Arc<Self> {
        Arc::new(Self {
            direction: AtomicUsize::new(0),
            relay,
            closed: AtomicBool::new(false),
        })
    }

    /// Reserves `bytes`, unless that would take the direction past
    /// [`MAX_HELD_BYTES_PER_DIRECTION`] or the relay past [`MAX_HELD_BYTES`] (a frame into an
    /// empty direction always fits, so one larger than the bound still moves).
    #[must_use]
    pub fn try_reserve(self: &Arc<Self>, bytes: usize) -> Option<Reservation> {
        let before = self.direction.fetch_add(bytes, Ordering::AcqRel);
        let relay_before = self.relay.fetch_add(bytes, Ordering::AcqRel);
        let reservation = Reservation {
            bytes,
            budget: Some(self.clone()),
        };
        let fits = before == 0
            || (before + bytes <= MAX_HELD_BYTES_PER_DIRECTION
                && relay_before + bytes <= MAX_HELD_BYTES);
        fits.then_some(reservation)
    }

    /// Bytes held now.
    #[must_use]
    pub fn held(&self) -> usize {
        self.direction.load(Ordering::Acquire)
    }

    /// The release thread has gone: a waiting reader stops waiting.
    pub(crate) fn close(&self) {
        self.closed.store(true, Ordering::Release);
    }

    /// Whether the release thread has gone.
    pub(crate) fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Acquire)
    }
}
