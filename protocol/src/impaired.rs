//! Latency injection in-process: [`Impaired`] wraps any [`Link`] and impairs what it receives
//! with an [`ImpairmentModel`] ([`crate::impair`]).
//!
//! Impairment happens on the receiving side: frames that arrive from the inner link go into a
//! deadline queue with their release time, and the receiving loop, which polls with a precise
//! clock, takes out what is due. That keeps delays exact to the polling resolution rather than
//! to tokio's 1 ms timer.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};

use crate::clock::Clock;
use crate::impair::{Fate, ImpairmentModel, ImpairmentProfile, ImpairmentStats, ProfileError};
use crate::link::{Frame, Link, LinkError};

/// Frames waiting for their release times, ordered by `(release, arrival order)`: ties release
/// in arrival order. The keys `(release, order, slot)` index a slab of frames, so that ordering
/// moves 24-byte keys, not 514-byte frames (the copies were a seventh of a virtual trial's
/// time). A key released no earlier than the last in-order one joins a FIFO lane, which is every
/// frame of a constant delay; the others, reordered by jitter, go to a heap. The next frame is
/// the smaller of the two lanes' heads, which is the order one heap would give.
#[derive(Debug)]
struct DeadlineQueue {
    in_order: VecDeque<Key>,
    reordered: BinaryHeap<Reverse<Key>>,
    frames: Vec<Frame>,
    free: Vec<u32>,
}

/// `(release ns, arrival order, slot)`.
type Key = (u64, u64, u32);

impl DeadlineQueue {
    fn with_capacity(n: usize) -> Self {
        Self {
            in_order: VecDeque::with_capacity(n),
            reordered: BinaryHeap::with_capacity(n),
            frames: Vec::with_capacity(n),
            free: Vec::with_capacity(n),
        }
    }

    fn push(&mut self, frame: &Frame, release_ns: u64, order: u64) {
        let slot = match self.free.pop() {
            Some(slot) => {
                self.frames[slot as usize].copy_from(frame);
                slot
            }
            None => {
                self.frames.push(*frame);
                u32::try_from(self.frames.len() - 1).unwrap_or(u32::MAX)
            }
        };
        let key = (release_ns, order, slot);
        if self.in_order.back().is_none_or(|last| last.0 <= release_ns) {
            self.in_order.push_back(key);
        } else {
            self.reordered.push(Reverse(key));
        }
    }

    /// The next key, and whether it is the FIFO lane's.
    fn next(&self) -> Option<(Key, bool)> {
        match (self.in_order.front(), self.reordered.peek()) {
            (Some(a), Some(Reverse(b))) if b < a => Some((*b, false)),
            (Some(a), _) => Some((*a, true)),
            (None, Some(Reverse(b))) => Some((*b, false)),
            (None, None) => None,
        }
    }

    fn next_release_ns(&self) -> Option<u64> {
        self.next().map(|((at, _, _), _)| at)
    }

    /// The next frame due by `now_ns`, borrowed from its slot until the next push.
    fn pop_due(&mut self, now_ns: u64) -> Option<&Frame> {
        let ((at, _, slot), fifo) = self.next()?;
        if at > now_ns {
            return None;
        }
        if fifo {
            self.in_order.pop_front();
        } else {
            self.reordered.pop();
        }
        self.free.push(slot);
        self.frames.get(slot as usize)
    }
}

/// A link whose received frames are impaired by an [`ImpairmentModel`]: samples as datagrams
/// (lost, duplicated, reordered), control frames as a reliable stream (delayed, held through
/// outages, never lost or reordered).
#[derive(Debug)]
pub struct Impaired<L, C> {
    inner: L,
    clock: C,
    model: ImpairmentModel,
    next_order: u64,
    samples: DeadlineQueue,
    control: DeadlineQueue,
}

/// Frames the deadline queue holds before it has to grow.
const QUEUE_CAPACITY: usize = 4096;

impl<L: Link, C: Clock> Impaired<L, C> {
    /// Wraps `inner`.
    ///
    /// # Errors
    /// An invalid profile.
    pub fn new(inner: L, clock: C, profile: ImpairmentProfile) -> Result<Self, ProfileError> {
        Ok(Self {
            inner,
            clock,
            model: ImpairmentModel::new(profile)?,
            next_order: 0,
            samples: DeadlineQueue::with_capacity(QUEUE_CAPACITY),
            control: DeadlineQueue::with_capacity(64),
        })
    }

    /// The profile.
    #[must_use]
    pub fn profile(&self) -> &ImpairmentProfile {
        self.model.profile()
    }

    /// What happened so far.
    #[must_use]
    pub fn stats(&self) -> ImpairmentStats {
        self.model.stats()
    }

    /// The wrapped link.
    pub fn inner_mut(&mut self) -> &mut L {
        &mut self.inner
    }

    /// When the next held sample is due, if any.
    #[must_use]
    pub fn next_release_ns(&self) -> Option<u64> {
        self.samples.next_release_ns()
    }

    fn hold(queue: &mut DeadlineQueue, order: &mut u64, frame: &Frame, at: u64) {
        queue.push(frame, at, *order);
        *order += 1;
    }

    /// Takes what has arrived from the inner link into the deadline queue, deciding each
    /// frame's fate now. [`Link::try_recv_sample`] calls it; a loop may call it more often.
    ///
    /// # Errors
    /// The inner link's errors.
    pub fn poll_arrivals(&mut self) -> Result<(), LinkError> {
        while let Some(frame) = self.inner.try_recv_sample()? {
            self.accept_sample(&frame);
        }
        while let Some(frame) = self.inner.try_recv_control()? {
            let release = self.model.reliable(self.clock.now_ns(), frame.len());
            Self::hold(&mut self.control, &mut self.next_order, &frame, release);
        }
        Ok(())
    }

    /// Decides the fate of a sample frame that arrived *now*: lost, or held until its release
    /// time. For a link thread that waits on the inner link's own receiver (e.g.
    /// [`crate::FrameReceiver::recv_timeout`] until [`Self::next_release_ns`]) instead of
    /// polling: handing the frame over the moment it wakes stamps its arrival precisely. A
    /// virtual-time loop hands each frame to its receiver's `Impaired` as it is sent.
    pub fn accept_sample(&mut self, frame: &Frame) {
        if let Fate::Deliver {
            release_ns,
            copy_release_ns,
        } = self.model.datagram(self.clock.now_ns(), frame.len())
        {
            Self::hold(&mut self.samples, &mut self.next_order, frame, release_ns);
            if let Some(at) = copy_release_ns {
                Self::hold(&mut self.samples, &mut self.next_order, frame, at);
            }
        }
    }
}

impl<L, C: Clock> Impaired<L, C> {
    /// The next held sample that is due, counted as delivered, without polling the inner link
    /// and without copying it out: for a loop that hands every arrival over with
    /// [`Self::accept_sample`]. [`Link::try_recv_sample`] is this after
    /// [`Self::poll_arrivals`].
    pub fn take_due_sample(&mut self) -> Option<&Frame> {
        let frame = self.samples.pop_due(self.clock.now_ns());
        if frame.is_some() {
            self.model.count_delivered();
        }
        frame
    }
}

impl<L: Link, C: Clock> Link for Impaired<L, C> {
    fn send_sample(&mut self, frame: &Frame) -> Result<(), LinkError> {
        self.inner.send_sample(frame)
    }

    fn send_samples(&mut self, frames: &[Frame]) -> Result<(), LinkError> {
        self.inner.send_samples(frames)
    }

    fn try_recv_sample(&mut self) -> Result<Option<Frame>, LinkError> {
        self.poll_arrivals()?;
        Ok(self.take_due_sample().copied())
    }

    fn send_control(&mut self, frame: &Frame) -> Result<(), LinkError> {
        self.inner.send_control(frame)
    }

    fn try_recv_control(&mut self) -> Result<Option<Frame>, LinkError> {
        self.poll_arrivals()?;
        Ok(self.control.pop_due(self.clock.now_ns()).copied())
    }

    fn on_paired(&mut self) {
        self.inner.on_paired();
    }

    fn sample_path(&self) -> &'static str {
        self.inner.sample_path()
    }

    fn samples_unopened(&self) -> u64 {
        self.inner.samples_unopened()
    }

    fn frames_refused(&self) -> u64 {
        self.inner.frames_refused()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The two lanes release exactly what one ordered list would: by release time, ties in
        /// arrival order, each frame's own bytes, whatever mix of in-order and reordered
        /// releases, with pops interleaved (so slots are reused).
        #[test]
        fn the_deadline_queue_releases_in_release_then_arrival_order(
            releases in proptest::collection::vec((0_u64..50, any::<bool>()), 1..200),
        ) {
            let mut queue = DeadlineQueue::with_capacity(4);
            let mut reference: Vec<(u64, u64)> = Vec::new();
            let mut got: Vec<u64> = Vec::new();
            let mut now = 0;
            for (order, &(delay, pop_now)) in releases.iter().enumerate() {
                let order = order as u64;
                let frame = Frame::from_slice(&order.to_le_bytes()[..1 + (order as usize % 8)])
                    .unwrap();
                queue.push(&frame, now + delay, order);
                reference.push((now + delay, order));
                if pop_now {
                    now += 3;
                    while let Some(f) = queue.pop_due(now) {
                        let mut bytes = [0_u8; 8];
                        bytes[..f.len()].copy_from_slice(f.as_slice());
                        got.push(u64::from_le_bytes(bytes));
                    }
                }
            }
            while let Some(f) = queue.pop_due(u64::MAX) {
                let mut bytes = [0_u8; 8];
                bytes[..f.len()].copy_from_slice(f.as_slice());
                got.push(u64::from_le_bytes(bytes));
            }
            // Whatever was taken at a time `now` was due then; the order over all of it is the
            // reference's, with the frames' own bytes (orders below 256 fit in the first byte).
            reference.sort_unstable();
            let expected: Vec<u64> = reference.iter().map(|&(_, o)| o).collect();
            prop_assert_eq!(got, expected);
        }
    }
}
