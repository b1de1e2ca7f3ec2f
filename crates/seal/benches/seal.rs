//! The cost of signing on: sealing and opening one message of the sizes the swarm sends
//! (a setpoint, a small and a large radio envelope).

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use ed25519_dalek::SigningKey;
use seal::{Channel, Freshness, Opener, RateLimit, Sealer};

fn sizes(c: &mut Criterion) {
    let key = SigningKey::from_bytes(&[1; 32]);
    let verifying = key.verifying_key();
    let mut group = c.benchmark_group("seal");
    for size in [64usize, 1024, 8192] {
        let payload = vec![0xA5u8; size];
        group.throughput(Throughput::Bytes(size as u64));
        let mut sealer = Sealer::new(1, 0, 1, key.clone());
        let mut buf = Vec::new();
        group.bench_with_input(BenchmarkId::new("seal", size), &payload, |b, p| {
            b.iter(|| {
                sealer
                    .seal_into(Channel::Radio, 1.0, black_box(p), &mut buf)
                    .unwrap();
                black_box(buf.len())
            })
        });
        // Opening needs a new number each time: seal a batch ahead, open it in the loop.
        let frames: Vec<Vec<u8>> = (0..4096)
            .map(|_| sealer.seal(Channel::Radio, 1.0, &payload).unwrap())
            .collect();
        group.bench_with_input(BenchmarkId::new("open", size), &frames, |b, frames| {
            let mut opener = new_opener(verifying);
            let mut i = 0;
            b.iter(|| {
                if i == frames.len() {
                    opener = new_opener(verifying);
                    i = 0;
                }
                let opened = opener.open(black_box(&frames[i]), 1.0, Some(0)).unwrap();
                i += 1;
                black_box(opened.payload.len())
            })
        });
    }
    group.finish();
}

fn new_opener(key: ed25519_dalek::VerifyingKey) -> Opener {
    Opener::new(
        1,
        Channel::Radio,
        [(0, key)],
        Freshness::default(),
        RateLimit {
            rate: f64::INFINITY,
            burst: f64::INFINITY,
        },
    )
}

criterion_group!(benches, sizes);
criterion_main!(benches);
