use super::*;
use crate::nn::{BatchNorm2d, Linear, Mode, ModuleT};
use crate::{ParamStore, load_tensors, save_tensors};
use std::path::PathBuf;

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("poco-tensor-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn model(seed: u64) -> (ParamStore, Linear, BatchNorm2d) {
    let store = ParamStore::new(seed);
    let vb = store.root();
    let fc = Linear::new(&vb.pp("head").pp("fc"), 3, 2).unwrap();
    let bn = BatchNorm2d::new(&vb.pp("bn"), 2).unwrap();
    (store, fc, bn)
}

#[test]
fn checkpoint_round_trip_restores_every_tensor_bit_exactly() {
    let dir = tmp_dir("roundtrip");
    let path = dir.join("model.safetensors");
    let (a, _, bn) = model(1);
    bn.forward_t(&randn(&[4, 2, 3, 3], 1, 1.0), Mode::Train)
        .unwrap();
    a.save(&path).unwrap();
    let (b, _, _) = model(2);
    assert!(
        !a.get("head.fc.weight")
            .unwrap()
            .detached()
            .bit_eq(&b.get("head.fc.weight").unwrap().detached())
    );
    b.load(&path).unwrap();
    for p in a.all() {
        assert!(
            p.detached().bit_eq(&b.get(p.name()).unwrap().detached()),
            "{}",
            p.name()
        );
    }
    // num_batches_tracked is stored as i64, as PyTorch does.
    let raw = std::fs::read(&path).unwrap();
    let header_len = u64::from_le_bytes(raw[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&raw[8..8 + header_len]).unwrap();
    assert!(
        header.contains("\"bn.num_batches_tracked\":{\"dtype\":\"I64\",\"shape\":[]"),
        "{header}"
    );
    // No temporary file is left behind.
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .collect();
    assert_eq!(left.len(), 1, "{left:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn sub_model_saves_and_loads_under_a_prefix() {
    let dir = tmp_dir("prefix");
    let path = dir.join("head.safetensors");
    let (a, _, _) = model(1);
    a.save_under(&path, "head").unwrap();
    let names: Vec<String> = load_tensors(&path)
        .unwrap()
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    assert_eq!(names, ["fc.bias", "fc.weight"]);
    let (b, _, _) = model(3);
    b.load_under(&path, "head").unwrap();
    assert!(
        a.get("head.fc.weight")
            .unwrap()
            .detached()
            .bit_eq(&b.get("head.fc.weight").unwrap().detached())
    );
    assert!(
        !a.get("bn.weight")
            .unwrap()
            .detached()
            .bit_eq(&Tensor::zeros(&[2]).unwrap())
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn truncated_corrupt_and_mismatched_checkpoints_give_named_errors() {
    let dir = tmp_dir("bad");
    let path = dir.join("model.safetensors");
    let (a, _, _) = model(1);
    a.save(&path).unwrap();
    let good = std::fs::read(&path).unwrap();
    let (b, _, _) = model(2);
    let before = b.get("head.fc.weight").unwrap().detached();

    let cut = dir.join("truncated.safetensors");
    std::fs::write(&cut, &good[..good.len() - 7]).unwrap();
    let e = b.load(&cut).unwrap_err().to_string();
    assert!(
        e.contains("truncated.safetensors") && e.contains("not a valid safetensors file"),
        "{e}"
    );

    let junk = dir.join("corrupt.safetensors");
    let mut bad = good.clone();
    bad[8] = b'#'; // breaks the JSON header
    std::fs::write(&junk, &bad).unwrap();
    assert!(
        b.load(&junk)
            .unwrap_err()
            .to_string()
            .contains("corrupt.safetensors")
    );
    std::fs::write(&junk, [1u8, 2, 3]).unwrap();
    assert!(b.load(&junk).is_err());

    // A file from a different model: wrong shape, missing and extra tensors.
    let other = dir.join("other.safetensors");
    let s = ParamStore::new(0);
    Linear::new(&s.root().pp("head").pp("fc"), 4, 2).unwrap();
    s.save(&other).unwrap();
    let e = b.load(&other).unwrap_err().to_string();
    assert!(
        e.contains("head.fc.weight") && e.contains("[2, 4]") && e.contains("[2, 3]"),
        "{e}"
    );
    let e = b.load_under(&other, "head").unwrap_err().to_string();
    assert!(
        e.contains("missing") || e.contains("not in the model"),
        "{e}"
    );
    save_tensors(
        &other,
        &[("head.fc.weight".into(), Tensor::zeros(&[2, 3]).unwrap())],
    )
    .unwrap();
    let e = b.load(&other).unwrap_err().to_string();
    assert!(e.contains("is missing"), "{e}");
    let mut extra = a
        .all()
        .into_iter()
        .map(|p| (p.name().to_string(), p.detached()))
        .collect::<Vec<_>>();
    extra.push(("ghost".into(), Tensor::zeros(&[1]).unwrap()));
    save_tensors(&other, &extra).unwrap();
    let e = b.load(&other).unwrap_err().to_string();
    assert!(e.contains("`ghost` is not in the model"), "{e}");
    let e = b
        .load(dir.join("absent.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("absent.safetensors"), "{e}");
    // Failed loads changed nothing.
    assert!(b.get("head.fc.weight").unwrap().detached().bit_eq(&before));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn optimiser_and_ema_state_survive_a_file_round_trip() {
    use crate::optim::{AdamW, AdamWConfig, Ema, EmaConfig};
    let dir = tmp_dir("optstate");
    let (store, fc, _) = model(4);
    let mut opt = AdamW::new(store.trainable(), AdamWConfig::default()).unwrap();
    let mut ema = Ema::new(&store, EmaConfig::default()).unwrap();
    let x = randn(&[5, 3], 1, 1.0);
    for _ in 0..3 {
        let loss = crate::nn::Module::forward(&fc, &x)
            .unwrap()
            .square()
            .unwrap()
            .mean_all()
            .unwrap();
        opt.step(&loss.backward().unwrap()).unwrap();
        ema.step().unwrap();
    }
    crate::save_state(dir.join("opt.safetensors"), &opt.state_tensors()).unwrap();
    crate::save_state(dir.join("ema.safetensors"), &ema.state_tensors()).unwrap();
    let mut opt2 = AdamW::new(store.trainable(), AdamWConfig::default()).unwrap();
    opt2.load_state_tensors(&load_tensors(dir.join("opt.safetensors")).unwrap())
        .unwrap();
    let mut ema2 = Ema::new(&store, EmaConfig::default()).unwrap();
    ema2.load_state_tensors(&load_tensors(dir.join("ema.safetensors")).unwrap())
        .unwrap();
    assert_eq!(opt2.steps(), 3);
    assert_eq!(ema2.steps(), 3);
    let a: Vec<_> = opt.state_tensors();
    let b: Vec<_> = opt2.state_tensors();
    for ((na, ta), (nb, tb)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        assert!(ta.bit_eq(tb), "{na}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
