//! The sample batch, the codec's container for several frames in one transport message: a
//! transport that pays per message (Zenoh: routing, a queue hand-off and a syscall each) sends
//! one batch a millisecond instead of ten frames. The frames inside are [`crate::message`]'s;
//! the batch only frames them.
//!
//! Wire format (a contract, pinned by golden bytes below): `TB`, a count byte (1 to
//! [`MAX_BATCH_FRAMES`]), then each frame as a little-endian `u16` length (1 to
//! [`MAX_FRAME_BYTES`]) and its bytes, nothing after the last.

use thiserror::Error;

use crate::message::MAX_FRAME_BYTES;

/// A sample batch that is not one, and what is wrong with it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error("malformed sample batch: {0}")]
pub struct BatchError(pub &'static str);

/// The most sample frames one batch carries: 3.2 ms of a 10 kHz loop.
pub const MAX_BATCH_FRAMES: usize = 32;
/// A batch's first bytes (a frame's are `TH`, so neither can be taken for the other).
pub const BATCH_MAGIC: [u8; 2] = *b"TB";
/// The largest batch (bytes): magic, count, and each frame with its 2-byte length.
pub const MAX_BATCH_BYTES: usize = BATCH_MAGIC.len() + 1 + MAX_BATCH_FRAMES * (2 + MAX_FRAME_BYTES);

/// Encodes `frames` as one sample batch into `out` (cleared first): `TB`, a count byte
/// (1–[`MAX_BATCH_FRAMES`]), then each frame as a little-endian `u16` length and its bytes.
/// A transport that pays per message (Zenoh: routing, a queue hand-off and a syscall each)
/// sends one batch per millisecond instead of ten frames (`station-runtime`'s link thread).
///
/// # Errors
/// [`BatchError`] for no frames, more than [`MAX_BATCH_FRAMES`], or an empty or oversized one.
pub fn encode_batch<F: AsRef<[u8]>>(frames: &[F], out: &mut Vec<u8>) -> Result<(), BatchError> {
    if frames.is_empty() || frames.len() > MAX_BATCH_FRAMES {
        return Err(BatchError("1 to 32 frames per batch"));
    }
    out.clear();
    out.extend_from_slice(&BATCH_MAGIC);
    out.push(frames.len() as u8);
    for f in frames {
        let f = f.as_ref();
        if f.is_empty() || f.len() > MAX_FRAME_BYTES {
            return Err(BatchError("a frame of 1 to MAX_FRAME_BYTES bytes"));
        }
        out.extend_from_slice(&(f.len() as u16).to_le_bytes());
        out.extend_from_slice(f);
    }
    Ok(())
}

/// The frames of a sample batch, each at most [`MAX_FRAME_BYTES`], after checking the whole
/// batch: hostile input is refused as a whole (typed error, never a panic), never half
/// delivered.
///
/// # Errors
/// [`BatchError`] naming what is wrong.
pub fn batch_frames(bytes: &[u8]) -> Result<impl Iterator<Item = &[u8]>, BatchError> {
    let bad = BatchError;
    if bytes.len() > MAX_BATCH_BYTES {
        return Err(bad("larger than a batch can be"));
    }
    let Some(([m0, m1, count], mut rest)) = bytes.split_first_chunk::<3>() else {
        return Err(bad("shorter than its header"));
    };
    if [*m0, *m1] != BATCH_MAGIC {
        return Err(bad("not a batch (magic)"));
    }
    let count = usize::from(*count);
    if count == 0 || count > MAX_BATCH_FRAMES {
        return Err(bad("frame count out of range"));
    }
    let body = rest;
    for _ in 0..count {
        let Some((len, after)) = rest.split_first_chunk::<2>() else {
            return Err(bad("truncated length"));
        };
        let len = usize::from(u16::from_le_bytes(*len));
        if len == 0 || len > MAX_FRAME_BYTES || len > after.len() {
            return Err(bad("frame length out of range"));
        }
        rest = &after[len..];
    }
    if !rest.is_empty() {
        return Err(bad("trailing bytes"));
    }
    let mut rest = body;
    Ok((0..count).map(move |_| {
        let len = usize::from(u16::from_le_bytes([rest[0], rest[1]]));
        let frame = &rest[2..2 + len];
        rest = &rest[2 + len..];
        frame
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn frames(n: usize) -> Vec<Vec<u8>> {
        (0..n).map(|i| vec![i as u8 + 1; 1 + i * 15]).collect()
    }

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    /// The wire format is a contract: these bytes must not change without a version bump.
    #[test]
    fn golden_bytes() {
        let mut frame = [0u8; MAX_FRAME_BYTES];
        let n = crate::message::encode(
            1,
            &crate::message::Message::Heartbeat(crate::message::Heartbeat {
                seq: 300,
                sender_time_ns: 5,
            }),
            &mut frame,
        )
        .unwrap();
        let heartbeat = &frame[..n];
        let mut buf = Vec::new();
        encode_batch(&[heartbeat, [0xAB, 0xCD].as_slice()], &mut buf).unwrap();
        assert_eq!(
            hex(&buf),
            "544202\
             0b00\
             5448050401000000ac0205\
             0200\
             abcd"
        );
    }

    #[test]
    fn a_batch_carries_its_frames_in_order() {
        let mut buf = Vec::new();
        for n in [1, 10, MAX_BATCH_FRAMES] {
            let sent = frames(n);
            encode_batch(&sent, &mut buf).unwrap();
            assert!(buf.len() <= MAX_BATCH_BYTES);
            let got: Vec<&[u8]> = batch_frames(&buf).unwrap().collect();
            assert_eq!(got.len(), n);
            for (g, s) in got.iter().zip(&sent) {
                assert_eq!(*g, s.as_slice());
            }
        }
    }

    #[test]
    fn malformed_batches_are_refused_whole() {
        let mut buf = Vec::new();
        assert!(encode_batch::<&[u8]>(&[], &mut buf).is_err());
        assert!(
            encode_batch(&[[0u8; 0]], &mut buf).is_err(),
            "an empty frame"
        );
        assert!(encode_batch(&frames(MAX_BATCH_FRAMES + 1), &mut buf).is_err());
        encode_batch(&frames(2), &mut buf).unwrap();
        let cases: [(&str, Vec<u8>); 7] = [
            ("empty", vec![]),
            (
                "a frame, not a batch",
                [b"TH".as_slice(), &buf[2..]].concat(),
            ),
            ("zero frames", vec![b'T', b'B', 0]),
            ("33 frames", [b"TB".as_slice(), &[33], &buf[3..]].concat()),
            ("truncated", buf[..buf.len() - 1].to_vec()),
            ("trailing", [buf.as_slice(), &[0]].concat()),
            ("oversized length", vec![b'T', b'B', 1, 0xFF, 0xFF, 1]),
        ];
        for (what, bytes) in cases {
            assert!(batch_frames(&bytes).is_err(), "{what}");
        }
    }

    proptest! {
        /// Hostile bytes never panic the batch parser, and what it accepts are frames.
        #[test]
        fn any_bytes_parse_or_are_refused(bytes in proptest::collection::vec(any::<u8>(), 0..2048),
                                          as_batch in any::<bool>()) {
            let mut bytes = bytes;
            if as_batch && bytes.len() >= 3 {
                bytes[..2].copy_from_slice(&BATCH_MAGIC);
                bytes[2] = bytes[2] % 4 + 1;
            }
            if let Ok(frames) = batch_frames(&bytes) {
                let frames: Vec<&[u8]> = frames.collect();
                for f in &frames {
                    prop_assert!(!f.is_empty() && f.len() <= MAX_FRAME_BYTES);
                }
                // One encoding: what was accepted re-encodes to the same bytes (the fuzz
                // target `batch` checks the same).
                let mut again = Vec::new();
                encode_batch(&frames, &mut again).unwrap();
                prop_assert_eq!(&again, &bytes);
            }
        }
    }
}
