//! Writes the seed corpora (real files the project writes) under the directory given:
//! `mcap_episodes/`, `mcap_pose_sequences/`, `safetensors/`, `urdf/`.
use poco_tensor::nn::{BatchNorm2d, Linear};
use poco_tensor::optim::{AdamW, AdamWConfig, Ema, EmaConfig};

fn main() {
    let out = std::path::PathBuf::from(std::env::args().nth(1).expect("usage: seeds DIR"));
    for sub in ["mcap_episodes", "mcap_pose_sequences", "safetensors", "urdf"] {
        std::fs::create_dir_all(out.join(sub)).expect("create the seed directory");
    }
    let mut w = poco_data::EpisodeWriter::create(out.join("mcap_episodes/two.mcap")).unwrap();
    w.write_episode(&poco_data::testing::synthetic_episode(1, 3)).unwrap();
    w.write_episode(&poco_data::testing::synthetic_episode(2, 2)).unwrap();
    w.finish().unwrap();
    let mut w =
        poco_data::PoseSequenceWriter::create(out.join("mcap_pose_sequences/one.mcap")).unwrap();
    w.write_sequence(&poco_data::testing::synthetic_pose_sequence(3, 4)).unwrap();
    w.finish().unwrap();
    let store = poco_tensor::ParamStore::new(3);
    Linear::new(&store.root().pp("fc"), 3, 2).unwrap();
    BatchNorm2d::new(&store.root().pp("bn"), 2).unwrap();
    store.save(out.join("safetensors/weights.safetensors")).unwrap();
    let opt = AdamW::new(store.trainable(), AdamWConfig::default()).unwrap();
    let ema = Ema::new(&store, EmaConfig::default()).unwrap();
    poco_tensor::save_state(out.join("safetensors/optimizer.safetensors"), &opt.state_tensors())
        .unwrap();
    poco_tensor::save_state(out.join("safetensors/ema.safetensors"), &ema.state_tensors()).unwrap();
    std::fs::write(out.join("urdf/ur5.urdf"), poco_robot::assets::UR5_URDF).unwrap();
    std::fs::write(
        out.join("urdf/ur5_with_gripper.urdf"),
        poco_robot::assets::UR5_WITH_GRIPPER_URDF,
    )
    .unwrap();
}
