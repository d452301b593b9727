//! Encode + decode of one sample, 1 DoF and 3 DoF: `decode_into` reusing one `Message` (what a
//! receive loop does) and `decode` returning a fresh one.
//! Run: `cargo bench -p protocol --bench codec`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use protocol::{Axes, Expect, MAX_FRAME_BYTES, Message, Sample, decode, decode_into, encode};

fn sample(dof: usize) -> Sample {
    let v: Vec<f64> = (0..dof).map(|i| 1.0e-3 * (i as f64 + 1.0)).collect();
    Sample {
        seq: 123_456,
        sender_time_ns: 9_876_543_210,
        echo_seq: 123_400,
        echo_hold_ns: 50_000,
        position: Axes::new(&v).expect("valid"),
        velocity: Axes::new(&v).expect("valid"),
        force: Axes::new(&v).expect("valid"),
        method: None,
        energy_j: Some(Axes::new(&v).expect("valid")),
        channel_energy_j: Some(Axes::new(&v).expect("valid")),
        ..Sample::zeros(dof)
    }
}

fn codec(c: &mut Criterion) {
    for dof in [1, 3] {
        let message = Message::Sample(sample(dof));
        let expect = Expect {
            dof: Some(dof),
            pair_id: Some(7),
            ..Expect::ANY
        };
        let mut buf = [0u8; MAX_FRAME_BYTES];
        let mut received = Message::Sample(Sample::zeros(dof));
        c.bench_function(&format!("codec/encode+decode_into/{dof}-dof"), |b| {
            b.iter(|| {
                let n = encode(7, black_box(&message), &mut buf).expect("encodes");
                let header =
                    decode_into(black_box(&buf[..n]), &expect, &mut received).expect("decodes");
                black_box((header, &received));
            })
        });
        c.bench_function(&format!("codec/encode+decode/{dof}-dof"), |b| {
            b.iter(|| {
                let n = encode(7, black_box(&message), &mut buf).expect("encodes");
                let decoded = decode(black_box(&buf[..n]), &expect).expect("decodes");
                black_box(decoded)
            })
        });
        let n = encode(7, &message, &mut buf).expect("encodes");
        c.bench_function(&format!("codec/encode/{dof}-dof"), |b| {
            b.iter(|| black_box(encode(7, black_box(&message), &mut buf).expect("encodes")))
        });
        let frame = buf;
        c.bench_function(&format!("codec/decode/{dof}-dof"), |b| {
            b.iter(|| black_box(decode(black_box(&frame[..n]), &expect).expect("decodes")))
        });
    }
}

criterion_group!(benches, codec);
criterion_main!(benches);
