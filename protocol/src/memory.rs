//! An in-memory link pair for tests and virtual-time simulation: two endpoints sharing bounded
//! queues. Samples overflow by dropping the oldest (counted); control refuses when full.

use std::sync::Arc;

use crate::link::{Frame, FrameQueue, FrameReceiver, Link, LinkError};

/// One end of an in-memory link.
#[derive(Debug, Clone)]
pub struct MemoryLink {
    samples_out: Arc<FrameQueue>,
    samples_in: Arc<FrameQueue>,
    control_out: Arc<FrameQueue>,
    control_in: Arc<FrameQueue>,
}

impl MemoryLink {
    /// Two connected endpoints, each direction holding up to `capacity` frames per channel.
    #[must_use]
    pub fn pair(capacity: usize) -> (MemoryLink, MemoryLink) {
        let queue = || Arc::new(FrameQueue::new(capacity));
        let (a_to_b, b_to_a) = (queue(), queue());
        let (ca_to_b, cb_to_a) = (queue(), queue());
        (
            MemoryLink {
                samples_out: a_to_b.clone(),
                samples_in: b_to_a.clone(),
                control_out: ca_to_b.clone(),
                control_in: cb_to_a.clone(),
            },
            MemoryLink {
                samples_out: b_to_a,
                samples_in: a_to_b,
                control_out: cb_to_a,
                control_in: ca_to_b,
            },
        )
    }

    /// Received sample frames, for a thread that waits on them.
    #[must_use]
    pub fn samples(&self) -> FrameReceiver {
        FrameReceiver(self.samples_in.clone())
    }

    /// Samples this endpoint sent that were dropped because the peer did not read them.
    #[must_use]
    pub fn dropped_samples(&self) -> u64 {
        self.samples_out.dropped()
    }
}

impl Link for MemoryLink {
    fn send_sample(&mut self, frame: &Frame) -> Result<(), LinkError> {
        self.samples_out.push_dropping_oldest(*frame)
    }

    fn try_recv_sample(&mut self) -> Result<Option<Frame>, LinkError> {
        self.samples_in.pop()
    }

    fn send_control(&mut self, frame: &Frame) -> Result<(), LinkError> {
        self.control_out.try_push(*frame)
    }

    fn try_recv_control(&mut self) -> Result<Option<Frame>, LinkError> {
        self.control_in.pop()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::{ControlCommand, ControlMessage, Expect, Message, decode};

    #[test]
    fn frames_cross_in_both_directions_and_overflow_is_counted() {
        let (mut a, mut b) = MemoryLink::pair(2);
        for i in 0..3_u8 {
            a.send_sample(&Frame::from_slice(&[i]).unwrap()).unwrap();
        }
        assert_eq!(a.dropped_samples(), 1);
        assert_eq!(b.try_recv_sample().unwrap().unwrap().as_slice(), &[1]);
        assert_eq!(b.try_recv_sample().unwrap().unwrap().as_slice(), &[2]);
        assert!(b.try_recv_sample().unwrap().is_none());
        let stop = Message::Control(ControlMessage {
            seq: 1,
            command: ControlCommand::Stop,
        });
        b.send_control(&Frame::encode(4, &stop).unwrap()).unwrap();
        let got = a.try_recv_control().unwrap().unwrap();
        assert_eq!(decode(got.as_slice(), &Expect::ANY).unwrap().1, stop);
        b.send_control(&Frame::from_slice(&[0]).unwrap()).unwrap();
        b.send_control(&Frame::from_slice(&[0]).unwrap()).unwrap();
        assert_eq!(
            b.send_control(&Frame::from_slice(&[0]).unwrap()),
            Err(LinkError::ControlFull)
        );
    }
}
