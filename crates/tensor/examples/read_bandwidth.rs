//! The machine's memory read bandwidth, the roofline of a batch-1 U-Net step (every weight is
//! read once from memory): `cargo run --release -p poco-tensor --example read_bandwidth --
//! [MIB] [REPS]` (default a 1024 MiB buffer, 5 passes). Each thread sums its contiguous part of
//! the buffer in blocks of four consecutive 16 KiB rows, read as four interleaved streams of
//! 16-lane vectors (one stream alone keeps too few loads in flight to reach the bandwidth), as
//! the packed U-Net's batch-1 kernel reads four weight rows. Printed for every thread count up
//! to rayon's, best pass each. The buffer is on transparent huge pages where the OS grants them
//! ([`poco_tensor::huge_pages`]), as the packed U-Net's weights are.

use poco_tensor::simd::LANES;
use rayon::prelude::*;
use std::time::Instant;

/// Floats per stream and block: four consecutive rows of 16 KiB, as four weight rows of the
/// packed U-Net's batch-1 kernel are.
const ROW: usize = 4096;

/// The sum of `v` read block by block, each block as four interleaved streams (its four rows),
/// 16 lanes at a time.
#[inline(always)]
fn four_streams<const FMA: bool>(v: &[f32], out: &mut f32) {
    let mut acc = [[0.0f32; LANES]; 4];
    let blocks = v.chunks_exact(4 * ROW);
    let tail: f32 = blocks.remainder().iter().sum();
    for block in blocks {
        let (a, rest) = block.split_at(ROW);
        let (b, rest) = rest.split_at(ROW);
        let (c, d) = rest.split_at(ROW);
        for (((va, vb), vc), vd) in a
            .as_chunks::<LANES>()
            .0
            .iter()
            .zip(b.as_chunks::<LANES>().0)
            .zip(c.as_chunks::<LANES>().0)
            .zip(d.as_chunks::<LANES>().0)
        {
            for l in 0..LANES {
                acc[0][l] += va[l];
                acc[1][l] += vb[l];
                acc[2][l] += vc[l];
                acc[3][l] += vd[l];
            }
        }
    }
    *out = acc.iter().flatten().sum::<f32>() + tail;
}

poco_tensor::simd_dispatch!(fn sum_four_streams(v: &[f32], out: &mut f32) => four_streams);

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("arguments: MIB REPS (integers)"))
        .collect();
    let mib = args.first().copied().unwrap_or(1024);
    let reps = args.get(1).copied().unwrap_or(5).max(1);
    let n = mib << 18; // floats
    // On huge pages where the OS grants them, as the packed U-Net's weights are.
    let data = poco_tensor::huge_pages::on_huge_pages((0..n).map(|i| (i % 7) as f32).collect());
    let max_threads = rayon::current_num_threads();
    for threads in 1..=max_threads {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        let part = n.div_ceil(threads);
        let mut best = f64::MAX;
        let mut check = 0.0f32;
        for _ in 0..reps {
            let t = Instant::now();
            check = pool.install(|| {
                data.par_chunks(part)
                    .map(|c| {
                        let mut s = 0.0;
                        sum_four_streams(c, &mut s);
                        s
                    })
                    .sum()
            });
            best = best.min(t.elapsed().as_secs_f64());
        }
        println!(
            "read bandwidth, {mib} MiB, {threads} thread(s): {:.1} GB/s (best of {reps}; sum {check:.3e})",
            (n * 4) as f64 / best / 1e9
        );
    }
}
