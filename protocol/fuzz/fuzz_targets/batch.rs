//! Feeds arbitrary bytes to `protocol::batch_frames`: it must return (Ok or a typed error),
//! never panic; whatever it accepts is 1 to 32 frames of 1 to `MAX_FRAME_BYTES` bytes that
//! re-encode to the same batch, and each frame goes through the message decoder (which must
//! not panic either).
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocol::{Expect, MAX_BATCH_FRAMES, MAX_FRAME_BYTES, batch_frames, decode, encode_batch};

fuzz_target!(|data: &[u8]| {
    if let Ok(frames) = batch_frames(data) {
        let frames: Vec<&[u8]> = frames.collect();
        assert!((1..=MAX_BATCH_FRAMES).contains(&frames.len()));
        for f in &frames {
            assert!(!f.is_empty() && f.len() <= MAX_FRAME_BYTES);
            let _ = decode(f, &Expect::ANY);
        }
        let mut again = Vec::new();
        encode_batch(&frames, &mut again).expect("an accepted batch re-encodes");
        assert_eq!(again, data, "the batch format has one encoding");
    }
});
