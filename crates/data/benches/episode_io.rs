//! Write and read throughput of episode files at the paper's sizes (512 points, two 84×84
//! cameras, two 84×84 tactile images, 11×11 markers), per tactile encoding.
//!
//! Run: `CARGO_TARGET_DIR=... cargo bench -p poco-data --bench episode_io`
//! The synthetic values are pseudo-random, so they barely compress: real simulator data (smooth
//! images, repeated backgrounds) gives smaller files and faster compression.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use poco_data::testing::{SyntheticSpec, synthetic_episode_with};
use poco_data::{EpisodeReader, EpisodeWriter, TactileImageEncoding, WriterOptions};

const STEPS: usize = 50;

fn bench_io(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temp dir");
    let episode = synthetic_episode_with(&SyntheticSpec::paper(), 1, STEPS);
    let mut group = c.benchmark_group("episode_io");
    group.sample_size(10);
    group.throughput(Throughput::Elements(STEPS as u64));
    for (name, encoding) in [
        ("rgb8", TactileImageEncoding::Rgb8),
        ("f32", TactileImageEncoding::Float32),
    ] {
        let options = WriterOptions {
            tactile_encoding: encoding,
            ..WriterOptions::default()
        };
        let path: PathBuf = dir.path().join(format!("{name}.mcap"));
        let write = |path: &PathBuf| {
            let mut w = EpisodeWriter::create_with_options(path, options).expect("create");
            w.write_episode(&episode).expect("write");
            w.finish().expect("finish")
        };
        let report = write(&path);
        eprintln!(
            "episode_io/{name}: {STEPS} steps -> {} bytes ({:.1} KiB per step)",
            report.bytes,
            report.bytes as f64 / STEPS as f64 / 1024.0
        );
        group.bench_function(format!("write_{name}"), |b| {
            b.iter(|| black_box(write(&path)))
        });
        group.bench_function(format!("read_{name}"), |b| {
            b.iter(|| {
                let episodes: Vec<_> = EpisodeReader::open(&path)
                    .expect("open")
                    .collect::<Result<_, _>>()
                    .expect("read");
                black_box(episodes)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_io);
criterion_main!(benches);
