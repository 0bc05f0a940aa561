//! Data-parallel training steps: one batch split into contiguous shards that run on rayon's
//! threads, their gradients combined in shard order (docs/architecture.md, "Training").
//!
//! For a loss that is a mean over the batch, Σₛ (nₛ/n)·∇lossₛ is the full batch's gradient, so
//! sharding changes only what depends on the batch as a whole: BatchNorm normalises each shard
//! with its own statistics (as PyTorch's DistributedDataParallel does without SyncBatchNorm), and
//! only the first shard updates the running statistics. Every shard draws its diffusion noise from
//! a generator forked off the run's noise generator in shard order, and the reduction order is
//! fixed, so a run is bit-reproducible for a given shard count whatever the thread scheduling.
//! Each shard runs on a one-thread pool of its own (its ops do not split further), so with more
//! than one shard the result does not depend on the machine's thread count either.
//! One shard is exactly the unsharded step.

use poco_tensor::nn::without_running_stats;
use poco_tensor::{Gradients, Rng};
use std::sync::{Arc, Mutex};

use crate::dataset::{Dataset, Window};
use crate::error::Result;
use crate::policy::Policy;

/// The loss of one batch of `windows` and, where it is finite, its gradients (empty otherwise:
/// the caller reports the divergence), computed in `shards` contiguous shards on rayon's threads
/// (1: the unsharded step, on this thread, drawing from `noise` itself). This is what every step
/// of [`train`](super::train) runs.
pub fn batch_loss_and_gradients(
    policy: &Policy,
    dataset: &Dataset,
    windows: &[Window],
    shards: usize,
    noise: &mut Rng,
) -> Result<(f32, Gradients)> {
    let n = windows.len();
    let s = shards.clamp(1, n.max(1));
    if s == 1 {
        return shard_loss(policy, dataset, windows, noise);
    }
    let rngs: Vec<Rng> = (0..s).map(|_| noise.fork()).collect();
    let pools = shard_pools(s)?;
    // Each shard on a one-thread pool of its own: the ops inside a shard then run sequentially
    // (no nested splitting of small products over the same two cores), and every op sees one
    // thread whatever the machine, so a step depends only on the shard count.
    let parts: Vec<Result<(f32, Gradients)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = rngs
            .into_iter()
            .enumerate()
            .map(|(i, mut rng)| {
                let pool = pools[i].clone();
                scope.spawn(move || {
                    pool.install(|| {
                        let part = &windows[i * n / s..(i + 1) * n / s];
                        if i == 0 {
                            shard_loss(policy, dataset, part, &mut rng)
                        } else {
                            without_running_stats(|| shard_loss(policy, dataset, part, &mut rng))
                        }
                    })
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| match h.join() {
                Ok(r) => r,
                Err(p) => std::panic::resume_unwind(p),
            })
            .collect()
    });
    let mut value = 0.0f64;
    let mut shard_grads = Vec::with_capacity(s);
    for (i, part) in parts.into_iter().enumerate() {
        let (v, g) = part?;
        let weight = ((i + 1) * n / s - i * n / s) as f32 / n as f32;
        value += f64::from(weight) * f64::from(v);
        if !v.is_finite() {
            return Ok((v, Gradients::new()));
        }
        shard_grads.push((g, weight));
    }
    // The first shard's buffers become the sum: scaled by its weight, then every other shard
    // added in shard order, in one pass over each gradient (the values of scaling it and
    // accumulating the others one call at a time, bit for bit).
    let mut shards_in_order = shard_grads.into_iter();
    let (mut grads, weight) = shards_in_order.next().expect("s ≥ 2 shards");
    let rest: Vec<(Gradients, f32)> = shards_in_order.collect();
    let others: Vec<(&Gradients, f32)> = rest.iter().map(|(g, w)| (g, *w)).collect();
    grads.scale_then_accumulate(weight, &others)?;
    Ok((value as f32, grads))
}

/// `count` one-thread rayon pools, built once per process and reused by every step.
fn shard_pools(count: usize) -> Result<Vec<Arc<rayon::ThreadPool>>> {
    static POOLS: Mutex<Vec<Arc<rayon::ThreadPool>>> = Mutex::new(Vec::new());
    let mut pools = POOLS.lock().unwrap_or_else(|e| e.into_inner());
    while pools.len() < count {
        let i = pools.len();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .thread_name(move |_| format!("poco-shard-{i}"))
            .build()
            .map_err(|e| crate::error::EvalError::Input {
                what: "training shards",
                message: format!("cannot start shard thread {i}: {e}"),
            })?;
        pools.push(Arc::new(pool));
    }
    Ok(pools[..count].to_vec())
}

/// One shard's loss and gradients (none if the loss is not finite).
fn shard_loss(
    policy: &Policy,
    dataset: &Dataset,
    windows: &[Window],
    rng: &mut Rng,
) -> Result<(f32, Gradients)> {
    poco_tensor::profile::mark();
    let batch = dataset.batch(windows, policy.normalizer())?;
    poco_tensor::profile::charge("batch assembly");
    let loss = policy.training_loss(&batch, rng)?;
    let value = loss.item()?;
    if !value.is_finite() {
        return Ok((value, Gradients::new()));
    }
    Ok((value, loss.backward()?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{TempDir, sane_episode, tiny_config};
    use poco_data::EpisodeWriter;
    use poco_tensor::Param;

    /// A w/o-PoseEst policy (its tactile ResNet has BatchNorm) and a data set of 3 episodes.
    fn setup(dir: &TempDir) -> (Dataset, impl Fn() -> Policy) {
        let path = dir.path().join("demo.mcap");
        let mut writer = EpisodeWriter::create(&path).unwrap();
        for i in 0..3 {
            writer.write_episode(&sane_episode(i, 20, 8)).unwrap();
        }
        writer.finish().unwrap();
        let config = tiny_config(
            "[tactile]\nencoder = \"wo_pose_est\"\nimage_size = 16\nresnet_width = 8\n\
             resnet_norm = \"batch_norm\"\nfeature_dim = 16\nmarker_widths = [8, 16]\n",
        );
        let ds = Dataset::load(&path, &config, None, &mut |_, _| {}).unwrap();
        let (spec, norm) = (ds.spec().clone(), ds.normalizer().clone());
        (ds, move || {
            Policy::new(config.clone(), spec.clone(), norm.clone(), None).unwrap()
        })
    }

    fn named(policy: &Policy, name: &str) -> Param {
        policy.store().get(name).unwrap()
    }

    /// Every parameter's gradient (by name) and every buffer's value, to compare two policies.
    fn snapshot(policy: &Policy, grads: &Gradients) -> Vec<(String, Vec<f32>, Vec<f32>)> {
        policy
            .store()
            .all()
            .iter()
            .map(|p| {
                let g = grads.get(p).map(|g| g.to_vec()).unwrap_or_default();
                (p.name().to_string(), g, p.detached().to_vec())
            })
            .collect()
    }

    #[test]
    fn two_shards_are_the_weighted_halves_and_update_batch_norm_once() {
        let dir = TempDir::new("shard-halves");
        let (ds, make) = setup(&dir);
        let windows: Vec<Window> = ds.train_windows()[..6].to_vec();
        let sharded = make();
        let mut noise = Rng::new(11);
        let (loss, grads) =
            batch_loss_and_gradients(&sharded, &ds, &windows, 2, &mut noise).unwrap();
        assert!(loss.is_finite() && !grads.is_empty());
        // By hand: forks in shard order, halves of 3, the second without running statistics.
        let by_hand = make();
        let mut hand_noise = Rng::new(11);
        let (mut a, mut b) = (hand_noise.fork(), hand_noise.fork());
        let (la, ga) = shard_loss(&by_hand, &ds, &windows[..3], &mut a).unwrap();
        let (lb, gb) =
            without_running_stats(|| shard_loss(&by_hand, &ds, &windows[3..], &mut b)).unwrap();
        let mut want = Gradients::new();
        want.accumulate(&ga, 0.5).unwrap();
        want.accumulate(&gb, 0.5).unwrap();
        assert_eq!(loss, (0.5 * f64::from(la) + 0.5 * f64::from(lb)) as f32);
        assert_eq!(snapshot(&sharded, &grads), snapshot(&by_hand, &want));
        assert_eq!(noise.state(), hand_noise.state());
        // BatchNorm counted one batch, not two.
        let tracked: Vec<String> = sharded
            .store()
            .names()
            .into_iter()
            .filter(|n| n.ends_with("num_batches_tracked"))
            .collect();
        assert!(!tracked.is_empty(), "the tactile ResNet has BatchNorm");
        for name in tracked {
            assert_eq!(
                named(&sharded, &name).detached().item().unwrap(),
                1.0,
                "{name}"
            );
        }
    }

    #[test]
    fn sharded_steps_do_not_depend_on_the_thread_pool_and_one_shard_is_unsharded() {
        let dir = TempDir::new("shard-pool");
        let (ds, make) = setup(&dir);
        let windows: Vec<Window> = ds.train_windows()[..7].to_vec();
        let run = |threads: usize, shards: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let policy = make();
                let mut noise = Rng::new(3);
                let (loss, grads) =
                    batch_loss_and_gradients(&policy, &ds, &windows, shards, &mut noise).unwrap();
                (loss, snapshot(&policy, &grads))
            })
        };
        let two = run(2, 3);
        assert_eq!(run(1, 3), two, "3 shards on 1 thread and on 2 threads");
        // One shard is the plain step on the run's own generator.
        let policy = make();
        let mut noise = Rng::new(3);
        let (l1, g1) = shard_loss(&policy, &ds, &windows, &mut noise).unwrap();
        assert_eq!(run(2, 1), (l1, snapshot(&policy, &g1)));
        assert_ne!(two.0, l1, "sharding draws other noise");
        // More shards than windows: one window per shard.
        let (l, _) = run(2, 50);
        assert!(l.is_finite());
    }
}
