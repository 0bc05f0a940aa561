//! Batch-1 latency of contact attention with two observation steps (`[2, 64]` features).
//! Run: `cargo bench -p poco-fusion`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use poco_fusion::{ContactAttention, Features, Fusion};
use poco_tensor::{ParamStore, Rng, Tensor, no_grad};

fn attention(c: &mut Criterion) {
    let store = ParamStore::new(0);
    let fusion = ContactAttention::new(&store.root(), 64).expect("valid");
    let mut rng = Rng::new(1);
    let f = Tensor::randn(&[2, 64], &mut rng).expect("shape");
    c.bench_function("contact_attention_2x64", |b| {
        b.iter(|| {
            no_grad(|| {
                black_box(
                    fusion
                        .fuse(&Features {
                            f_pc: black_box(&f),
                            f_pose: Some(&f),
                            f_contact: Some(&f),
                        })
                        .expect("fuses"),
                )
            })
        })
    });
}

criterion_group!(benches, attention);
criterion_main!(benches);
