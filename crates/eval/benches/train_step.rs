//! Training throughput of the CPU-sized configs: one optimiser step (encoders, U-Net, generator
//! loss, backward, AdamW) on a batch of the config's size, on synthetic data with the config's
//! sensor sizes (11×11 markers, its point count and tactile image size).
//!
//! ```sh
//! CARGO_TARGET_DIR=target cargo bench -p poco-eval --bench train_step
//! ```
//!
//! Samples per second = batch size / time per step (printed after the criterion report).
//! `POCO_BENCH_DOWN_DIMS=64,128,256` overrides the configs' U-Net widths (`denoiser.down_dims`);
//! `POCO_BENCH_CONFIGS=dp3.toml` measures only the named configs (comma-separated, from
//! configs/cpu; default `pocodp3.toml,dp3.toml`). `POCO_BENCH_SHARDED_ONLY=N` runs only `poco
//! train`'s sharded step, N times, and prints its mean (for profilers).

use std::path::Path;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use poco_data::EpisodeWriter;
use poco_eval::PolicyConfig;
use poco_eval::dataset::Dataset;
use poco_eval::policy::Policy;
use poco_eval::testing::{TempDir, sane_episode_with, untrained_pose_dir};
use poco_eval::train::batch_loss_and_gradients;
use poco_tactile::PoseFrontEnd;
use poco_tactile::SensorSpec;
use poco_tensor::Rng;
use poco_tensor::optim::{AdamW, AdamWConfig};

struct Setup {
    policy: Policy,
    dataset: Dataset,
    _dir: TempDir,
}

fn setup(config_file: &str) -> Setup {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/cpu");
    let mut config = PolicyConfig::from_file(root.join(config_file)).expect("config");
    if let Ok(dims) = std::env::var("POCO_BENCH_DOWN_DIMS")
        && !dims.trim().is_empty()
    {
        config.denoiser.down_dims = dims
            .split(',')
            .map(|d| {
                d.trim()
                    .parse()
                    .expect("POCO_BENCH_DOWN_DIMS: comma-separated widths")
            })
            .collect();
    }
    config.training.val_fraction = 0.0;
    let dir = TempDir::new("bench-train");
    let sensor = SensorSpec {
        gel_width_mm: 15.0,
        gel_height_mm: 15.0,
        image_width: config.tactile.image_size,
        image_height: config.tactile.image_size,
        marker_rows: 11,
        marker_cols: 11,
    };
    let data = dir.path().join("data.mcap");
    let mut writer = EpisodeWriter::create(&data).expect("create");
    for seed in 0..4 {
        writer
            .write_episode(&sane_episode_with(
                seed,
                60,
                config.point_cloud.points,
                &sensor,
            ))
            .expect("write");
    }
    writer.finish().expect("finish");
    let pose = if config.needs_pose_front_end() {
        let pose_dir = dir.path().join("pose");
        untrained_pose_dir(&config, &pose_dir, 0).expect("pose dir");
        Some(PoseFrontEnd::load(&pose_dir).expect("pose"))
    } else {
        None
    };
    let dataset = Dataset::load(&data, &config, pose.as_ref(), &mut |_, _| {}).expect("dataset");
    let policy = Policy::new(
        config,
        dataset.spec().clone(),
        dataset.normalizer().clone(),
        pose,
    )
    .expect("policy");
    Setup {
        policy,
        dataset,
        _dir: dir,
    }
}

fn bench_train_step(c: &mut Criterion) {
    // As the `poco` binary does (set POCO_BENCH_DEFAULT_MALLOC=1 to measure without it).
    if std::env::var_os("POCO_BENCH_DEFAULT_MALLOC").is_none() {
        poco_tensor::profile::tune_allocator_for_training();
    }
    let mut group = c.benchmark_group("train_step");
    group.sample_size(10);
    let files = std::env::var("POCO_BENCH_CONFIGS")
        .ok()
        .filter(|f| !f.trim().is_empty())
        .unwrap_or_else(|| "pocodp3.toml,dp3.toml".to_string());
    for file in files.split(',').map(str::trim) {
        let s = setup(file);
        let batch_size = s.policy.config().training.batch_size;
        let windows: Vec<_> = s.dataset.train_windows()[..batch_size].to_vec();
        if let Some(reps) = std::env::var("POCO_BENCH_SHARDED_ONLY")
            .ok()
            .and_then(|r| r.parse::<usize>().ok())
        {
            // For `perf record`: only `poco train`'s sharded step, `reps` times.
            let mut optimizer =
                AdamW::new(s.policy.store().trainable(), AdamWConfig::default()).expect("adamw");
            let mut rng = Rng::new(0);
            let shards = rayon::current_num_threads();
            let (mut loss_s, mut step_s) = (0.0, 0.0);
            // One unmeasured step first: the allocator's arenas grow to the step's working set
            // (page faults) only once.
            let (_, grads) =
                batch_loss_and_gradients(&s.policy, &s.dataset, &windows, shards, &mut rng)
                    .expect("sharded loss");
            optimizer.step(&grads).expect("step");
            poco_tensor::profile::reset();
            for _ in 0..reps {
                let t = Instant::now();
                let (_, grads) =
                    batch_loss_and_gradients(&s.policy, &s.dataset, &windows, shards, &mut rng)
                        .expect("sharded loss");
                loss_s += t.elapsed().as_secs_f64();
                let t = Instant::now();
                optimizer.step(&grads).expect("step");
                step_s += t.elapsed().as_secs_f64();
            }
            let per = |s: f64| s * 1e3 / reps.max(1) as f64;
            println!(
                "{file}: `poco train` step, {shards} shard(s): {:.1} ms = {:.1} ms shards' loss \
                 and gradients (combined) + {:.1} ms AdamW",
                per(loss_s + step_s),
                per(loss_s),
                per(step_s)
            );
            if poco_tensor::profile::enabled() {
                // POCO_PROFILE_OPS=1: the op table of those steps, summed over the shards'
                // threads.
                println!(
                    "{file}: op profile of {reps} sharded steps\n{}",
                    poco_tensor::profile::report_table()
                );
                poco_tensor::profile::reset();
            }
            continue;
        }
        let batch = s
            .dataset
            .batch(&windows, s.policy.normalizer())
            .expect("batch");
        let mut optimizer =
            AdamW::new(s.policy.store().trainable(), AdamWConfig::default()).expect("adamw");
        let mut rng = Rng::new(0);
        let mut step = || {
            poco_tensor::profile::mark();
            let loss = s.policy.training_loss(&batch, &mut rng).expect("loss");
            let grads = loss.backward().expect("backward");
            optimizer.step(&grads).expect("step");
        };
        group.bench_function(format!("{file} batch {batch_size}"), |b| b.iter(&mut step));
        // Plain-timer figures in samples/s for docs/benchmarks.md: the step above (batch
        // assembled once), then what `poco train` runs per step (batch assembly included), with
        // 1 shard and with one shard per thread.
        let reps = 10;
        step();
        poco_tensor::profile::reset();
        let t = Instant::now();
        for _ in 0..reps {
            step();
        }
        let per_step = t.elapsed().as_secs_f64() / reps as f64;
        println!(
            "{file}: {:.1} ms per step of {batch_size} windows = {:.0} samples/s",
            per_step * 1e3,
            batch_size as f64 / per_step
        );
        if poco_tensor::profile::enabled() {
            // POCO_PROFILE_OPS=1: where the time of those steps went, by op.
            println!(
                "{file}: op profile of {reps} steps\n{}",
                poco_tensor::profile::report_table()
            );
            poco_tensor::profile::reset();
        }
        let threads = rayon::current_num_threads();
        let mut shard_counts = vec![1];
        if threads > 1 {
            shard_counts.push(threads);
        }
        for shards in shard_counts {
            let mut sharded = || {
                let (_, grads) =
                    batch_loss_and_gradients(&s.policy, &s.dataset, &windows, shards, &mut rng)
                        .expect("sharded loss");
                optimizer.step(&grads).expect("step");
            };
            sharded();
            let t = Instant::now();
            for _ in 0..reps {
                sharded();
            }
            let per_step = t.elapsed().as_secs_f64() / reps as f64;
            println!(
                "{file}: `poco train` step, {shards} shard(s) on {threads} thread(s): {:.1} ms = \
                 {:.0} samples/s",
                per_step * 1e3,
                batch_size as f64 / per_step
            );
        }
        // Batch assembly (gather + normalise) per step, for comparison.
        let t = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(
                s.dataset
                    .batch(&windows, s.policy.normalizer())
                    .expect("batch"),
            );
        }
        println!(
            "{file}: batch assembly {:.2} ms",
            t.elapsed().as_secs_f64() * 1e3 / reps as f64
        );
    }
    group.finish();
}

criterion_group!(benches, bench_train_step);
criterion_main!(benches);
