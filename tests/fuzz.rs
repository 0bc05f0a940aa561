//! Mutation fuzzing of every parser of outside input (docs/reliability.md): poco's MCAP episode
//! and pose-sequence readers, safetensors checkpoints and optimiser state, run.json, policy and
//! ablation configs (TOML) and URDF models.
//!
//! Each parser starts from real files the project writes (its corpus) and is fed mutants: bit
//! flips, bytes set to boundary values, 8-byte words overwritten with boundary lengths (what a
//! length or offset field turns into), truncations, deleted and duplicated ranges. The
//! properties: it never panics, and every refusal is a typed error that names the file. Any
//! violation is saved under `target/fuzz-findings/` with the iteration that produced it.
//!
//! A third property is measured by a counting allocator: the most memory a parser holds at once
//! on its thread while reading a mutant must stay below [`ALLOC_FACTOR`] × the input's size +
//! [`ALLOC_SLACK`], so a declared length or shape (a `u64::MAX` count, a 1 TB tensor) is
//! checked against the file before anything is allocated for it.
//!
//! `POCO_FUZZ_ITERS` sets the executions per parser (default 10 000, the CI smoke run;
//! docs/reliability.md reports a 10⁶ run). Same iteration count, same mutants.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

/// Bytes a parser may hold at once per byte of input (decompressed chunks, decoded images and
/// the structures built from them), beyond [`ALLOC_SLACK`].
const ALLOC_FACTOR: usize = 64;

/// Fixed allowance per execution: the MCAP reader's ceiling on a decompressed chunk (32 MiB, a
/// chunk header's declared size is reserved before decompressing, so a damaged one can claim up
/// to that), plus buffers and the optimiser and EMA the checkpoint mutants are loaded into.
const ALLOC_SLACK: usize = 40 << 20;

/// The system allocator, counting the bytes live on each thread and their peak.
struct Counting;

thread_local! {
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}

fn count(delta: isize) {
    // `try_with`: allocations during thread teardown are not counted.
    let _ = LIVE.try_with(|live| {
        let now = live.get() + delta;
        live.set(now);
        let _ = PEAK.try_with(|peak| peak.set(peak.get().max(now)));
    });
}

// SAFETY: every call is forwarded to `System` unchanged; the counters only observe sizes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract for `alloc` is passed on.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            count(layout.size() as isize);
        }
        p
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as for `alloc`.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            count(layout.size() as isize);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator, i.e. from `System`, with `layout`.
        unsafe { System.dealloc(ptr, layout) };
        count(-(layout.size() as isize));
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: as for `dealloc`; `new_size` is the caller's.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            count(new_size as isize - layout.size() as isize);
        }
        p
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Runs `f`, returning its result and the most bytes it held at once on this thread.
fn peak_bytes<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = LIVE.with(Cell::get);
    PEAK.with(|p| p.set(base));
    let out = f();
    let peak = PEAK.with(Cell::get);
    (out, (peak - base).max(0) as usize)
}

/// SplitMix64: the mutants depend on the parser's name and the iteration only.
struct Mutator(u64);

impl Mutator {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }

    /// One to three mutations of `seed`.
    fn mutate(&mut self, seed: &[u8]) -> Vec<u8> {
        let mut v = seed.to_vec();
        for _ in 0..1 + self.below(3) {
            let len = v.len();
            match self.below(7) {
                0 if len > 0 => {
                    let i = self.below(len);
                    v[i] ^= 1 << self.below(8);
                }
                1 if len > 0 => {
                    let i = self.below(len);
                    v[i] = [0u8, 0xff, 0x7f, 0x80, b'"', b'[', b'0'][self.below(7)];
                }
                2 if len >= 8 => {
                    let i = self.below(len - 7);
                    let word: u64 = [
                        0,
                        u64::MAX,
                        1 << 32,
                        1 << 40,
                        len as u64,
                        len as u64 + 1,
                        i64::MAX as u64,
                    ][self.below(7)];
                    v[i..i + 8].copy_from_slice(&word.to_le_bytes());
                }
                3 => v.truncate(self.below(len + 1)),
                4 if len > 0 => {
                    let a = self.below(len);
                    let b = (a + 1 + self.below(64)).min(len);
                    v.drain(a..b);
                }
                5 if len > 0 => {
                    let a = self.below(len);
                    let b = (a + 1 + self.below(64)).min(len);
                    let copy = v[a..b].to_vec();
                    let at = self.below(len + 1);
                    v.splice(at..at, copy);
                }
                _ if len > 0 => {
                    // Overwrite with a run of digits (a huge number in text formats).
                    let i = self.below(len);
                    let n = (1 + self.below(24)).min(len - i);
                    v[i..i + n].fill(b'9');
                }
                _ => {}
            }
        }
        v
    }
}

/// How one execution ended.
enum Outcome {
    /// Parsed.
    Accepted,
    /// Refused with an error that satisfies the properties.
    Refused,
    /// A property does not hold (the message says which).
    Violation(String),
}

fn iterations() -> usize {
    std::env::var("POCO_FUZZ_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000)
}

/// A refusal must be a non-empty message naming `file`.
fn refusal(message: String, file: &Path) -> Outcome {
    let name = file.file_name().unwrap().to_string_lossy().to_string();
    if message.contains(&name) {
        Outcome::Refused
    } else {
        Outcome::Violation(format!("error does not name the file `{name}`: {message}"))
    }
}

/// Runs `iterations()` mutants of `corpus` through `parse`; fails listing every violation.
fn fuzz(name: &str, corpus: &[Vec<u8>], mut parse: impl FnMut(&[u8]) -> Outcome) {
    assert!(!corpus.is_empty(), "{name}: empty corpus");
    for (k, seed) in corpus.iter().enumerate() {
        match parse(seed) {
            Outcome::Accepted => {}
            Outcome::Refused => panic!("{name}: corpus file {k} is refused"),
            Outcome::Violation(v) => panic!("{name}: corpus file {k}: {v}"),
        }
    }
    let salt = name
        .bytes()
        .fold(0u64, |h, b| h.wrapping_mul(31).wrapping_add(u64::from(b)));
    let n = iterations();
    let (mut accepted, mut refused) = (0usize, 0usize);
    // The most bytes held at once, and the size of that input.
    let mut worst = (0usize, 0usize);
    let mut findings = Vec::new();
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    for i in 0..n {
        let mut m = Mutator(salt ^ (i as u64).wrapping_mul(0x2545_f491_4f6c_dd1d));
        let pick = m.below(corpus.len());
        let input = m.mutate(&corpus[pick]);
        let (result, held) = peak_bytes(|| catch_unwind(AssertUnwindSafe(|| parse(&input))));
        if held > worst.0 {
            worst = (held, input.len());
        }
        let bound = ALLOC_FACTOR * input.len() + ALLOC_SLACK;
        let outcome = match result {
            Ok(_) if held > bound => Outcome::Violation(format!(
                "held {held} bytes at once for a {}-byte input (bound {bound})",
                input.len()
            )),
            Ok(o) => o,
            Err(panic) => Outcome::Violation(format!(
                "panicked: {}",
                panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default()
            )),
        };
        match outcome {
            Outcome::Accepted => accepted += 1,
            Outcome::Refused => refused += 1,
            Outcome::Violation(v) => {
                let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("fuzz-findings");
                std::fs::create_dir_all(&dir).unwrap();
                let file = dir.join(format!("{name}-{i}.bin"));
                std::fs::write(&file, &input).unwrap();
                findings.push(format!("iteration {i} ({}): {v}", file.display()));
            }
        }
    }
    std::panic::set_hook(previous);
    println!(
        "{name}: {n} executions, {accepted} accepted, {refused} refused, {} findings; most \
         memory held at once {:.2} MiB (for a {}-byte input)",
        findings.len(),
        worst.0 as f64 / (1 << 20) as f64,
        worst.1
    );
    assert!(
        findings.is_empty(),
        "{name}: {} of {n} mutants break a property:\n{}",
        findings.len(),
        findings[..findings.len().min(10)].join("\n")
    );
}

#[test]
fn fuzz_mcap_episode_reader() {
    use poco_data::testing::synthetic_episode;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let seed_file = dir.join("seed.mcap");
    let mut writer = poco_data::EpisodeWriter::create(&seed_file).unwrap();
    writer.write_episode(&synthetic_episode(1, 3)).unwrap();
    writer.write_episode(&synthetic_episode(2, 2)).unwrap();
    writer.finish().unwrap();
    let corpus = vec![std::fs::read(&seed_file).unwrap()];
    let file = dir.join("mutant.mcap");
    fuzz("mcap-episodes", &corpus, |bytes| {
        std::fs::write(&file, bytes).unwrap();
        let reader = match poco_data::EpisodeReader::open(&file) {
            Ok(r) => r,
            Err(e) => return refusal(e.to_string(), &file),
        };
        for episode in reader {
            if let Err(e) = episode {
                return refusal(e.to_string(), &file);
            }
        }
        Outcome::Accepted
    });
}

#[test]
fn fuzz_mcap_pose_sequence_reader() {
    use poco_data::testing::synthetic_pose_sequence;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let seed_file = dir.join("seed.mcap");
    let mut writer = poco_data::PoseSequenceWriter::create(&seed_file).unwrap();
    writer
        .write_sequence(&synthetic_pose_sequence(3, 4))
        .unwrap();
    writer.finish().unwrap();
    let corpus = vec![std::fs::read(&seed_file).unwrap()];
    let file = dir.join("mutant.mcap");
    fuzz("mcap-pose", &corpus, |bytes| {
        std::fs::write(&file, bytes).unwrap();
        let reader = match poco_data::PoseSequenceReader::open(&file) {
            Ok(r) => r,
            Err(e) => return refusal(e.to_string(), &file),
        };
        for sequence in reader {
            if let Err(e) = sequence {
                return refusal(e.to_string(), &file);
            }
        }
        Outcome::Accepted
    });
}

#[test]
fn fuzz_safetensors_checkpoints_and_optimiser_state() {
    use poco_tensor::nn::{BatchNorm2d, Linear};
    use poco_tensor::optim::{AdamW, AdamWConfig, Ema, EmaConfig};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let store = poco_tensor::ParamStore::new(3);
    Linear::new(&store.root().pp("fc"), 3, 2).unwrap();
    BatchNorm2d::new(&store.root().pp("bn"), 2).unwrap();
    let weights = dir.join("weights.safetensors");
    store.save(&weights).unwrap();
    let opt = AdamW::new(store.trainable(), AdamWConfig::default()).unwrap();
    let ema = Ema::new(&store, EmaConfig::default()).unwrap();
    let opt_file = dir.join("optimizer.safetensors");
    let ema_file = dir.join("ema.safetensors");
    poco_tensor::save_state(&opt_file, &opt.state_tensors()).unwrap();
    poco_tensor::save_state(&ema_file, &ema.state_tensors()).unwrap();
    let corpus: Vec<Vec<u8>> = [&weights, &opt_file, &ema_file]
        .iter()
        .map(|f| std::fs::read(f).unwrap())
        .collect();
    let file = dir.join("mutant.safetensors");
    fuzz("safetensors", &corpus, |bytes| {
        std::fs::write(&file, bytes).unwrap();
        let tensors = match poco_tensor::load_tensors(&file) {
            Ok(t) => t,
            Err(e) => return refusal(e.to_string(), &file),
        };
        // What a checkpoint is then fed to: the store (strict), the optimiser and the EMA.
        // Their refusals concern content the file parsed into, so any clear error will do;
        // what matters is that none panics.
        let _ = store.load(&file);
        let mut o = AdamW::new(store.trainable(), AdamWConfig::default()).unwrap();
        let _ = o.load_state_tensors(&tensors);
        let mut e = Ema::new(&store, EmaConfig::default()).unwrap();
        let _ = e.load_state_tensors(&tensors);
        Outcome::Accepted
    });
}

#[test]
fn fuzz_run_json() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
    let corpus: Vec<Vec<u8>> = [
        "pocodp3-plug-insert",
        "dp3-plug-insert",
        "wo-poseest-plug-insert",
    ]
    .iter()
    .map(|m| std::fs::read(root.join(m).join("run.json")).unwrap())
    .collect();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let file = dir.join("run.json");
    fuzz("run-json", &corpus, |bytes| {
        std::fs::write(&file, bytes).unwrap();
        match poco_eval::policy::read_run_info(dir) {
            Ok(_) => Outcome::Accepted,
            Err(e) => refusal(e.to_string(), &file),
        }
    });
}

/// Every `.toml` under `configs/SUB` of the repository.
fn config_corpus(sub: &str) -> Vec<Vec<u8>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut out = Vec::new();
    for dir in sub.split(',') {
        let mut files: Vec<_> = std::fs::read_dir(root.join(dir))
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        files.sort();
        out.extend(files.iter().map(|f| std::fs::read(f).unwrap()));
    }
    out
}

#[test]
fn fuzz_policy_configs() {
    let corpus = config_corpus("cpu,demo,paper,diagnostic");
    fuzz(
        "policy-config",
        &corpus,
        |bytes| match poco_eval::PolicyConfig::from_toml_str(&String::from_utf8_lossy(bytes)) {
            Ok(_) => Outcome::Accepted,
            Err(e) if e.to_string().trim().is_empty() => {
                Outcome::Violation("empty error message".into())
            }
            Err(_) => Outcome::Refused,
        },
    );
}

#[test]
fn fuzz_ablation_configs() {
    let corpus = config_corpus("ablations");
    fuzz(
        "ablation-config",
        &corpus,
        |bytes| match poco_eval::ablate::AblationConfig::from_toml_str(&String::from_utf8_lossy(
            bytes,
        )) {
            Ok(_) => Outcome::Accepted,
            Err(e) if e.to_string().trim().is_empty() => {
                Outcome::Violation("empty error message".into())
            }
            Err(_) => Outcome::Refused,
        },
    );
}

#[test]
fn fuzz_urdf() {
    let corpus = vec![
        poco_robot::assets::UR5_URDF.as_bytes().to_vec(),
        poco_robot::assets::UR5_WITH_GRIPPER_URDF
            .as_bytes()
            .to_vec(),
    ];
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let file = dir.join("mutant.urdf");
    fuzz("urdf", &corpus, |bytes| {
        std::fs::write(&file, bytes).unwrap();
        match poco_robot::Robot::from_urdf_file(&file) {
            Ok(_) => Outcome::Accepted,
            Err(e) => refusal(e.to_string(), &file),
        }
    });
}
