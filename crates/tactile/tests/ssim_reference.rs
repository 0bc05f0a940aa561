//! SSIM cross-checked against independent implementations (pytorch-msssim 1.0.0 and a direct
//! 2-D-window numpy sum) on fixed image pairs; the fixture is written by
//! `bench/tactile_ssim_fixture.py`.

use poco_tactile::{Ssim, TactileImage};
use serde_json::Value;

fn cases() -> Vec<Value> {
    let text = include_str!("fixtures/ssim_reference.json");
    let root: Value = serde_json::from_str(text).expect("fixture is valid JSON");
    root["cases"].as_array().expect("cases array").clone()
}

fn image(case: &Value, key: &str) -> TactileImage {
    let width = case["width"].as_u64().expect("width") as usize;
    let height = case["height"].as_u64().expect("height") as usize;
    let data: Vec<f32> = case[key]
        .as_array()
        .expect("pixel array")
        .iter()
        .map(|v| v.as_f64().expect("number") as f32)
        .collect();
    let img = TactileImage {
        width,
        height,
        data,
    };
    assert!(img.is_consistent());
    img
}

#[test]
fn ssim_matches_pytorch_msssim_and_a_direct_window_sum() {
    let ssim = Ssim::wang();
    let cases = cases();
    assert_eq!(cases.len(), 3);
    for case in &cases {
        let name = case["name"].as_str().unwrap_or("?");
        let ours = ssim
            .compare_images(&image(case, "a"), &image(case, "b"))
            .expect("valid fixture images");
        let f64_window = case["msssim_f64_window"].as_f64().expect("value");
        let direct = case["direct_numpy"].as_f64().expect("value");
        let default = case["msssim_default"].as_f64().expect("value");
        // Same window in f64, same grey values: only summation order differs.
        assert!(
            (ours - f64_window).abs() < 1e-10,
            "{name}: {ours} vs {f64_window}"
        );
        assert!((ours - direct).abs() < 1e-10, "{name}: {ours} vs {direct}");
        // pytorch-msssim's own window is built in float32 (weights rounded to ~6e-8
        // relative), which moves SSIM by up to ~5e-6 on these pairs.
        assert!((ours - default).abs() < 2e-5, "{name}: {ours} vs {default}");
    }
}
