use super::*;
use crate::nn::{BatchNorm2d, Linear, Mode, ModuleT};
use crate::{ParamStore, load_tensors, save_tensors};

fn model(seed: u64) -> (ParamStore, Linear, BatchNorm2d) {
    let store = ParamStore::new(seed);
    let vb = store.root();
    let fc = Linear::new(&vb.pp("head").pp("fc"), 3, 2).unwrap();
    let bn = BatchNorm2d::new(&vb.pp("bn"), 2).unwrap();
    (store, fc, bn)
}

#[test]
fn checkpoint_round_trip_restores_every_tensor_bit_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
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
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name())
        .collect();
    assert_eq!(left.len(), 1, "{left:?}");
}

#[test]
fn sub_model_saves_and_loads_under_a_prefix() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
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
}

#[test]
fn truncated_corrupt_and_mismatched_checkpoints_give_named_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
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
}

#[test]
fn optimiser_and_ema_state_survive_a_file_round_trip() {
    use crate::optim::{AdamW, AdamWConfig, Ema, EmaConfig};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (store, fc, _) = model(4);
    let mut opt = AdamW::new(store.trainable(), AdamWConfig::default()).unwrap();
    let mut ema = Ema::new(&store, EmaConfig::default()).unwrap();
    let x = randn(&[5, 3], 1, 1.0);
    for _ in 0..3 {
        let loss = mean_square(&crate::nn::Module::forward(&fc, &x).unwrap());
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
}

/// A safetensors file with `header` (JSON) and `data` bytes, written as is.
fn raw_file(path: &std::path::Path, header: &str, data: &[u8]) {
    let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend_from_slice(data);
    std::fs::write(path, bytes).unwrap();
}

/// Writes [`raw_file`] and returns the error that loading it gives.
fn raw_file_error(path: &std::path::Path, header: &str, data: &[u8]) -> String {
    raw_file(path, header, data);
    load_tensors(path).unwrap_err().to_string()
}

#[test]
fn declared_sizes_are_checked_against_the_file_before_any_data_is_read() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // Refused, each with a message naming the problem: a header claiming 2^30 floats (4 GiB)
    // over 16 bytes of data (from the header), a shape whose size disagrees with its offsets, a
    // gap between tensors, and an element type poco does not read (by name, before its data).
    let refused: [(&str, &str, usize, &[&str]); 4] = [
        (
            "huge.safetensors",
            r#"{"w":{"dtype":"F32","shape":[1073741824],"data_offsets":[0,4294967296]}}"#,
            16,
            &[
                "huge.safetensors",
                "4294967296 data bytes, the file holds 16",
            ],
        ),
        (
            "lying.safetensors",
            r#"{"w":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}}"#,
            8,
            &["tensor `w` of shape [3]"],
        ),
        (
            "gap.safetensors",
            r#"{"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"b":{"dtype":"F32","shape":[1],"data_offsets":[8,12]}}"#,
            12,
            &["tensor `b` starts at byte 8"],
        ),
        (
            "half.safetensors",
            r#"{"h":{"dtype":"F16","shape":[2],"data_offsets":[0,4]}}"#,
            4,
            &["tensor `h` has dtype F16"],
        ),
    ];
    for (name, header, data_len, expected) in refused {
        let e = raw_file_error(&dir.join(name), header, &vec![0u8; data_len]);
        assert!(expected.iter().all(|part| e.contains(part)), "{e}");
    }
    // A shape whose element count overflows, and a header longer than the file.
    let lying = dir.join("lying.safetensors");
    raw_file(
        &lying,
        r#"{"w":{"dtype":"F32","shape":[4294967296,4294967296,4294967296],"data_offsets":[0,8]}}"#,
        &[0u8; 8],
    );
    assert!(load_tensors(&lying).is_err());
    let gap = dir.join("gap.safetensors");
    let mut short = (1_000_000u64).to_le_bytes().to_vec();
    short.extend_from_slice(b"{}");
    std::fs::write(&gap, short).unwrap();
    let e = load_tensors(&gap).unwrap_err().to_string();
    assert!(
        e.contains("a header of 1000000 bytes in a file of 10 bytes"),
        "{e}"
    );
    // A well-formed file loads, metadata and all.
    let ok = dir.join("ok.safetensors");
    let mut data = 1.5f32.to_le_bytes().to_vec();
    data.extend_from_slice(&(-7i64).to_le_bytes());
    raw_file(
        &ok,
        r#"{"__metadata__":{"format":"pt"},"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"n":{"dtype":"I64","shape":[],"data_offsets":[4,12]}}  "#,
        &data,
    );
    let t = load_tensors(&ok).unwrap();
    assert_eq!(t.len(), 2);
    assert_eq!((t[0].0.as_str(), t[0].1.to_vec()), ("a", vec![1.5]));
    assert_eq!((t[1].0.as_str(), t[1].1.to_vec()), ("n", vec![-7.0]));
}

#[test]
fn a_sparse_file_claiming_gigabytes_is_refused_by_shape_without_reading_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let path = dir.join("model.safetensors");
    let (a, _, _) = model(1);
    // `head.fc.weight` declared as [2, 300_000_000] (2.4 GB) in a sparse file of that length.
    let header =
        r#"{"head.fc.weight":{"dtype":"F32","shape":[2,300000000],"data_offsets":[0,2400000000]}}"#;
    raw_file(&path, header, &[]);
    let f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    f.set_len(8 + header.len() as u64 + 2_400_000_000).unwrap();
    drop(f);
    let declared = crate::declared_tensors(&path).unwrap();
    assert_eq!(declared[0].shape, vec![2, 300_000_000]);
    assert_eq!(declared[0].dtype, "F32");
    let e = a.load(&path).unwrap_err().to_string();
    assert!(
        e.contains("head.fc.weight") && e.contains("[2, 300000000]") && e.contains("[2, 3]"),
        "{e}"
    );
    // A caller's own check sees the declarations first and its error is returned as is.
    let e = crate::load_tensors_checked(&path, |d| {
        Err(crate::TensorError::InvalidArgument {
            op: "test",
            msg: format!("{} declared", d.len()),
        })
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("1 declared"), "{e}");
}

#[test]
fn non_finite_optimiser_or_ema_state_is_refused_by_name() {
    use crate::optim::{AdamW, AdamWConfig, Ema, EmaConfig};
    let (store, fc, _) = model(5);
    let mut opt = AdamW::new(store.trainable(), AdamWConfig::default()).unwrap();
    let mut ema = Ema::new(&store, EmaConfig::default()).unwrap();
    let loss = mean_square(&crate::nn::Module::forward(&fc, &randn(&[4, 3], 2, 1.0)).unwrap());
    opt.step(&loss.backward().unwrap()).unwrap();
    ema.step().unwrap();
    let poison = |tensors: Vec<(String, Tensor)>, victim: &str| -> Vec<(String, Tensor)> {
        tensors
            .into_iter()
            .map(|(n, t)| {
                if n == victim {
                    let mut v = t.to_vec();
                    v[0] = f32::NAN;
                    (n, Tensor::from_vec(v, t.dims()).unwrap())
                } else {
                    (n, t)
                }
            })
            .collect()
    };
    let mut ema2 = Ema::new(&store, EmaConfig::default()).unwrap();
    let e = ema2
        .load_state_tensors(&poison(ema.state_tensors(), "head.fc.weight"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("head.fc.weight") && e.contains("NaN"), "{e}");
    let mut opt2 = AdamW::new(store.trainable(), AdamWConfig::default()).unwrap();
    let e = opt2
        .load_state_tensors(&poison(opt.state_tensors(), "head.fc.bias.exp_avg_sq"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("head.fc.bias.exp_avg_sq") && e.contains("NaN"),
        "{e}"
    );
    // The clean states still load.
    ema2.load_state_tensors(&ema.state_tensors()).unwrap();
    opt2.load_state_tensors(&opt.state_tensors()).unwrap();
}
