//! The `Link` between two stations: best-effort samples and a reliable control channel, over
//! whatever transport. Frames are fixed-capacity byte buffers so the sample path never
//! allocates; what a frame means is the codec's business ([`crate::message`]).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use thiserror::Error;

use crate::batch::{BatchError, batch_frames};
use crate::message::{EncodeError, MAX_FRAME_BYTES, Message, encode};

/// One encoded frame, stored inline. Two frames are equal when their bytes are; what lies past
/// the length is not part of the frame ([`Frame::copy_from`] leaves it).
#[derive(Clone, Copy)]
pub struct Frame {
    len: u16,
    bytes: [u8; MAX_FRAME_BYTES],
}

impl Frame {
    /// A frame holding a copy of `bytes`.
    ///
    /// # Errors
    /// More than [`MAX_FRAME_BYTES`].
    pub fn from_slice(bytes: &[u8]) -> Result<Self, LinkError> {
        if bytes.len() > MAX_FRAME_BYTES {
            return Err(LinkError::Oversize { len: bytes.len() });
        }
        let mut f = Self {
            len: bytes.len() as u16,
            bytes: [0; MAX_FRAME_BYTES],
        };
        f.bytes[..bytes.len()].copy_from_slice(bytes);
        Ok(f)
    }

    /// Encodes `message` for `pair_id` into a frame.
    ///
    /// # Errors
    /// As [`encode`].
    pub fn encode(pair_id: u32, message: &Message) -> Result<Self, EncodeError> {
        let mut f = Self::default();
        f.encode_in_place(pair_id, message)?;
        Ok(f)
    }

    /// Encodes `message` for `pair_id` into this frame, replacing what it held: a sender that
    /// keeps one frame encodes every period without building (and zeroing) a new one. On error
    /// the frame is empty.
    ///
    /// # Errors
    /// As [`encode`].
    pub fn encode_in_place(&mut self, pair_id: u32, message: &Message) -> Result<(), EncodeError> {
        self.len = 0;
        self.len = encode(pair_id, message, &mut self.bytes)? as u16;
        Ok(())
    }

    /// Makes this frame a copy of `other`, moving only its bytes rather than the whole
    /// capacity: what a queue that keeps its slots does instead of `*self = *other`.
    pub fn copy_from(&mut self, other: &Frame) {
        let n = other.len();
        self.bytes[..n].copy_from_slice(other.as_slice());
        self.len = other.len;
    }

    /// The bytes.
    #[must_use]
    pub fn as_slice(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }

    /// Length in bytes.
    #[must_use]
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Whether empty.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl Default for Frame {
    /// An empty frame.
    fn default() -> Self {
        Self {
            len: 0,
            bytes: [0; MAX_FRAME_BYTES],
        }
    }
}

impl PartialEq for Frame {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl Eq for Frame {}

impl AsRef<[u8]> for Frame {
    fn as_ref(&self) -> &[u8] {
        self.as_slice()
    }
}

impl std::fmt::Debug for Frame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Frame({} bytes)", self.len)
    }
}

/// A link failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum LinkError {
    /// The peer or the transport is gone.
    #[error("the link is closed")]
    Closed,
    /// A frame larger than [`MAX_FRAME_BYTES`].
    #[error("frame of {len} bytes exceeds {MAX_FRAME_BYTES}")]
    Oversize {
        /// Its length.
        len: usize,
    },
    /// The reliable channel's queue is full (back-pressure, never silent loss).
    #[error("the control channel is full")]
    ControlFull,
    /// A transport error.
    #[error("transport error: {0}")]
    Transport(&'static str),
    /// A sample batch that is not one ([`crate::batch::batch_frames`]).
    #[error(transparent)]
    MalformedBatch(#[from] BatchError),
}

/// A bidirectional link to the peer station.
///
/// Samples are best effort: `send_sample` never blocks and may drop (the freshest sample is
/// what matters); control frames are reliable and ordered. Receiving is polled: the caller
/// (an I/O task, or a virtual-time loop) asks for what has arrived.
pub trait Link {
    /// Sends a sample frame without blocking.
    ///
    /// # Errors
    /// [`LinkError`] if the link is unusable; a dropped sample is not an error.
    fn send_sample(&mut self, frame: &Frame) -> Result<(), LinkError>;

    /// Sends several sample frames at once, oldest first. The default sends each; a
    /// transport that pays per message sends them as one batch
    /// ([`crate::batch::encode_batch`]).
    ///
    /// # Errors
    /// As [`Link::send_sample`].
    fn send_samples(&mut self, frames: &[Frame]) -> Result<(), LinkError> {
        frames.iter().try_for_each(|f| self.send_sample(f))
    }

    /// The next sample frame that has arrived, if any.
    ///
    /// # Errors
    /// [`LinkError`] if the link is unusable.
    fn try_recv_sample(&mut self) -> Result<Option<Frame>, LinkError>;

    /// Sends a control frame reliably and in order.
    ///
    /// # Errors
    /// [`LinkError::ControlFull`] when the peer does not keep up, or the link is unusable.
    fn send_control(&mut self, frame: &Frame) -> Result<(), LinkError>;

    /// The next control frame that has arrived, if any.
    ///
    /// # Errors
    /// [`LinkError`] if the link is unusable.
    fn try_recv_control(&mut self) -> Result<Option<Frame>, LinkError>;

    /// The handshake paired the stations (again): a transport whose sample path depends on
    /// the peer's identity agrees on it now (`zenoh_link`'s sealed datagrams and shared
    /// memory). The default does nothing.
    fn on_paired(&mut self) {}

    /// The path samples go out on now, for summaries and logs (`zenoh`, `datagram`, `shm`;
    /// `link` for a transport with one path).
    fn sample_path(&self) -> &'static str {
        "link"
    }

    /// Sample packets that reached this link but could not be opened, since it opened: sealed
    /// under another pairing's keys (the peer is still paired with this station's previous
    /// incarnation, or this station's keys are not agreed yet) or forged. An unpaired station
    /// takes a rising count as a sign that the peer thinks it is paired, as it does a sample
    /// (`station_runtime::handshake`). Transports without sealed samples have none.
    fn samples_unopened(&self) -> u64 {
        0
    }

    /// Frames that reached this link but could not be frames (oversized) and were never
    /// queued, since it opened; transports without such a check refuse none.
    fn frames_refused(&self) -> u64 {
        0
    }
}

/// A bounded, thread-safe queue of frames between a transport's receive side and the link's
/// `try_recv_*` (or between the two ends of an in-memory link). Consumers wake on a condition
/// variable (threads) or a [`tokio::sync::Notify`] (tasks). The condition variable is signalled
/// only when a thread waits on it: `Condvar::notify_one` is a `futex` system call even with no
/// waiter, and a virtual-time trial, which never waits, made two a period.
#[derive(Debug)]
pub(crate) struct FrameQueue {
    frames: Mutex<VecDeque<Frame>>,
    arrived: Condvar,
    /// Threads in [`FrameQueue::pop_timeout`]'s wait, counted under the lock.
    waiting: std::sync::atomic::AtomicUsize,
    arrived_async: tokio::sync::Notify,
    capacity: usize,
    dropped: AtomicU64,
    refused: AtomicU64,
}

impl FrameQueue {
    pub(crate) fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            frames: Mutex::new(VecDeque::with_capacity(capacity)),
            arrived: Condvar::new(),
            waiting: std::sync::atomic::AtomicUsize::new(0),
            arrived_async: tokio::sync::Notify::new(),
            capacity,
            dropped: AtomicU64::new(0),
            refused: AtomicU64::new(0),
        }
    }

    /// Best effort: when full, the oldest frame makes room (and is counted).
    pub(crate) fn push_dropping_oldest(&self, frame: Frame) -> Result<(), LinkError> {
        let mut q = self.frames.lock().map_err(|_| LinkError::Closed)?;
        if q.len() == self.capacity {
            q.pop_front();
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        q.push_back(frame);
        drop(q);
        self.wake();
        Ok(())
    }

    /// Called after the frame is queued and the lock released: a consumer that counted itself
    /// waiting did so under the lock, before the push, so it is seen here.
    fn wake(&self) {
        if self.waiting.load(Ordering::SeqCst) > 0 {
            self.arrived.notify_one();
        }
        self.arrived_async.notify_one();
    }

    /// A transport's receive callback: queues a copy of `bytes`, counting what cannot be a frame
    /// (oversized: hostile or broken senders) as refused, apart from what the consumer was too
    /// slow for.
    #[cfg_attr(not(any(feature = "zenoh", feature = "quic")), allow(dead_code))]
    pub(crate) fn deliver(&self, bytes: &[u8]) {
        match Frame::from_slice(bytes) {
            Ok(frame) => {
                let _ = self.push_dropping_oldest(frame);
            }
            Err(_) => {
                self.refused.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// A transport's receive callback for a sample batch: queues each of its frames, or counts
    /// the whole as one refused frame when it is not a batch.
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
    pub(crate) fn deliver_batch(&self, bytes: &[u8]) {
        match batch_frames(bytes) {
            Ok(frames) => frames.for_each(|f| self.deliver(f)),
            Err(_) => {
                self.refused.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Reliable: when full, the sender is told.
    pub(crate) fn try_push(&self, frame: Frame) -> Result<(), LinkError> {
        let mut q = self.frames.lock().map_err(|_| LinkError::Closed)?;
        if q.len() == self.capacity {
            return Err(LinkError::ControlFull);
        }
        q.push_back(frame);
        drop(q);
        self.wake();
        Ok(())
    }

    pub(crate) fn pop(&self) -> Result<Option<Frame>, LinkError> {
        Ok(self
            .frames
            .lock()
            .map_err(|_| LinkError::Closed)?
            .pop_front())
    }

    /// Waits up to `timeout` for a frame (for an I/O thread that should sleep, not spin).
    pub(crate) fn pop_timeout(&self, timeout: Duration) -> Result<Option<Frame>, LinkError> {
        let q = self.frames.lock().map_err(|_| LinkError::Closed)?;
        self.waiting.fetch_add(1, Ordering::SeqCst);
        let waited = self
            .arrived
            .wait_timeout_while(q, timeout, |q| q.is_empty());
        self.waiting.fetch_sub(1, Ordering::SeqCst);
        let (mut q, _) = waited.map_err(|_| LinkError::Closed)?;
        Ok(q.pop_front())
    }

    /// Waits for a frame without blocking a thread (`Notify` keeps one permit, so a frame
    /// pushed between the check and the wait is not missed).
    pub(crate) async fn pop_async(&self) -> Result<Frame, LinkError> {
        loop {
            if let Some(frame) = self.pop()? {
                return Ok(frame);
            }
            self.arrived_async.notified().await;
        }
    }

    pub(crate) fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Frames that arrived but could not be frames (more than [`MAX_FRAME_BYTES`]).
    pub(crate) fn refused(&self) -> u64 {
        self.refused.load(Ordering::Relaxed)
    }
}

/// The receiving half of a link's sample or control queue, for an I/O thread that should sleep
/// rather than spin ([`FrameReceiver::recv_timeout`]) or a tokio task ([`FrameReceiver::recv`]).
/// It shares the queue with the link's `try_recv_*`: a frame goes to whichever asks first.
#[derive(Debug, Clone)]
pub struct FrameReceiver(pub(crate) Arc<FrameQueue>);

impl FrameReceiver {
    /// The next frame, if one has arrived.
    ///
    /// # Errors
    /// [`LinkError::Closed`] if the queue is poisoned.
    pub fn try_recv(&self) -> Result<Option<Frame>, LinkError> {
        self.0.pop()
    }

    /// Waits up to `timeout` for the next frame.
    ///
    /// # Errors
    /// [`LinkError::Closed`] if the queue is poisoned.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Option<Frame>, LinkError> {
        self.0.pop_timeout(timeout)
    }

    /// Waits for the next frame.
    ///
    /// # Errors
    /// [`LinkError::Closed`] if the queue is poisoned.
    pub async fn recv(&self) -> Result<Frame, LinkError> {
        self.0.pop_async().await
    }

    /// Frames dropped on arrival because the consumer did not keep up (samples only: control
    /// frames are refused, never dropped).
    #[must_use]
    pub fn dropped(&self) -> u64 {
        self.0.dropped()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn frames(n: usize) -> Vec<Frame> {
        (0..n)
            .map(|i| Frame::from_slice(&vec![i as u8 + 1; 1 + i * 15]).unwrap())
            .collect()
    }

    #[test]
    fn a_queue_takes_each_frame_of_a_batch_and_refuses_what_is_not_one() {
        let mut buf = Vec::new();
        let q = FrameQueue::new(64);
        crate::batch::encode_batch(&frames(3), &mut buf).unwrap();
        q.deliver_batch(&buf);
        q.deliver_batch(b"TH\x03\x01");
        assert_eq!(
            q.pop().unwrap().unwrap().as_slice(),
            frames(1)[0].as_slice()
        );
        assert_eq!((q.pop().unwrap().unwrap().len(), q.refused()), (16, 1));
    }

    #[test]
    fn pop_timeout_waits_for_a_frame_or_gives_up() {
        let q = Arc::new(FrameQueue::new(4));
        let start = Instant::now();
        assert!(q.pop_timeout(Duration::from_millis(20)).unwrap().is_none());
        assert!(start.elapsed() >= Duration::from_millis(20));
        let producer = {
            let q = q.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(10));
                q.push_dropping_oldest(Frame::from_slice(&[7]).unwrap())
                    .unwrap();
            })
        };
        let waited = Instant::now();
        let got = q.pop_timeout(Duration::from_secs(5)).unwrap().unwrap();
        assert_eq!(got.as_slice(), &[7]);
        // Woken by the push, not by the timeout running out (a missed wake waits all 5 s).
        assert!(
            waited.elapsed() < Duration::from_secs(4),
            "{:?}",
            waited.elapsed()
        );
        producer.join().unwrap();
        for i in 0..6_u8 {
            q.push_dropping_oldest(Frame::from_slice(&[i]).unwrap())
                .unwrap();
        }
        assert_eq!(q.dropped(), 2);
        assert_eq!(q.pop().unwrap().unwrap().as_slice(), &[2]);
    }

    #[test]
    fn async_receive_wakes_on_a_frame_pushed_from_another_thread() {
        let q = Arc::new(FrameQueue::new(4));
        let rx = FrameReceiver(q.clone());
        let q2 = q.clone();
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .unwrap();
        let producer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(10));
            q.deliver(&[9, 9]);
            q.deliver(&[0; MAX_FRAME_BYTES + 1]);
        });
        let got = rt
            .block_on(async { tokio::time::timeout(Duration::from_secs(5), rx.recv()).await })
            .expect("woken before the timeout")
            .unwrap();
        assert_eq!(got.as_slice(), &[9, 9]);
        producer.join().unwrap();
        assert_eq!(rx.dropped(), 0, "nothing was too late");
        assert_eq!(q2.refused(), 1, "the oversize frame is counted, not queued");
        assert!(rx.try_recv().unwrap().is_none());
    }
}
