//! Prints bit-level fingerprints (FNV-1a) of every generator's samples, traces and training
//! losses, with the arithmetic probe denoiser (pinned in `tests/sampler_hashes.rs`) and with a
//! seeded MLP denoiser (whose matrix products may round differently on other CPUs, so it is
//! compared only on one machine, before and after a change).
//!
//! ```sh
//! cargo run -p poco-diffusion --release --example sampler_hashes > before.txt
//! # ... change the samplers ...
//! cargo run -p poco-diffusion --release --example sampler_hashes | diff before.txt -
//! ```

#[path = "../tests/common/hash_probe.rs"]
mod hash_probe;

use hash_probe::{C, DA, H, ProbeDenoiser};
use poco_diffusion::{Denoiser, MlpDenoiser, MlpDenoiserConfig};
use poco_tensor::ParamStore;

fn main() {
    let probe = hash_probe::fingerprints(&|outputs| Box::new(ProbeDenoiser { outputs }));
    let mlp = hash_probe::fingerprints(&|outputs| {
        let store = ParamStore::new(3);
        let config = MlpDenoiserConfig {
            horizon: H,
            action_dim: DA,
            output_dim: outputs,
            condition_dim: C,
            hidden: vec![24, 24],
            time_embed_dim: 8,
        };
        Box::new(MlpDenoiser::new(&store.root().pp("denoiser"), config).unwrap())
            as Box<dyn Denoiser>
    });
    for (denoiser, prints) in [("probe", &probe), ("mlp", &mlp)] {
        for (label, hash) in prints.iter() {
            println!("{denoiser} {label} {hash:016x}");
        }
        println!("{denoiser} digest {:016x}", hash_probe::digest(prints));
    }
}
