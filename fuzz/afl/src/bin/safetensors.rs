//! AFL++ target: poco's safetensors reader, then the loaders a checkpoint is fed to (a
//! parameter store, AdamW's and the EMA's state).
use poco_tensor::nn::{BatchNorm2d, Linear};
use poco_tensor::optim::{AdamW, AdamWConfig, Ema, EmaConfig};

fn main() {
    let file = poco_afl::scratch_file("safetensors");
    let store = poco_tensor::ParamStore::new(3);
    Linear::new(&store.root().pp("fc"), 3, 2).expect("layer");
    BatchNorm2d::new(&store.root().pp("bn"), 2).expect("layer");
    afl::fuzz!(|bytes: &[u8]| {
        poco_afl::put(&file, bytes);
        match poco_tensor::load_tensors(&file) {
            Ok(tensors) => {
                // Refusals of content that parsed are fine here; a panic is not.
                let _ = store.load(&file);
                let mut o = AdamW::new(store.trainable(), AdamWConfig::default()).expect("adamw");
                let _ = o.load_state_tensors(&tensors);
                let mut e = Ema::new(&store, EmaConfig::default()).expect("ema");
                let _ = e.load_state_tensors(&tensors);
            }
            Err(e) => poco_afl::refused(&e.to_string(), &file),
        }
    });
}
