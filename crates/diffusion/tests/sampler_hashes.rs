//! Pins every generator's sampling and training bit for bit: the fingerprints of
//! `common/hash_probe.rs` with the arithmetic probe denoiser, measured on the samplers as they
//! were before the generic sampling loop replaced their four hand-written loops.
//!
//! `POCO_PRINT_HASHES=1 cargo test -p poco-diffusion --test sampler_hashes -- --nocapture`
//! prints the table in this file's format.

#[path = "common/hash_probe.rs"]
mod hash_probe;

use hash_probe::ProbeDenoiser;

/// Measured on commit 359db10 (the four hand-written sampling loops).
#[rustfmt::skip]
const EXPECTED: &[(&str, u64)] = &[
    ("ddpm/steps=1/sample", 0x7426370a72afd189),
    ("ddpm/steps=1/trace", 0x3c491735e6d0d3af),
    ("ddpm/steps=2/sample", 0x3c100ae78d20d110),
    ("ddpm/steps=2/trace", 0x59ed8ee58503798f),
    ("ddpm/steps=7/sample", 0x8f16f7184b8e7d72),
    ("ddpm/steps=7/trace", 0x50e3f3732da93ccb),
    ("ddpm/steps=100/sample", 0x407a71e23cdc95e0),
    ("ddpm/steps=100/trace", 0x1fff3297f9a54a73),
    ("ddpm/training_loss", 0xa439e5b8ae2542bf),
    ("ddpm/errors", 0x9688783b734a9878),
    ("ddpm_sample_trailing/steps=1/sample", 0x6102f8f9ddf00860),
    ("ddpm_sample_trailing/steps=1/trace", 0xda00ca939289962a),
    ("ddpm_sample_trailing/steps=2/sample", 0x14f844fac9975b11),
    ("ddpm_sample_trailing/steps=2/trace", 0xcca4a37c54fa7eea),
    ("ddpm_sample_trailing/steps=7/sample", 0xcd9973b458ac5a07),
    ("ddpm_sample_trailing/steps=7/trace", 0x99f27f25b3bdb6b4),
    ("ddpm_sample_trailing/steps=100/sample", 0x8a58bdeda54a284d),
    ("ddpm_sample_trailing/steps=100/trace", 0x0393511eb1054bf9),
    ("ddpm_sample_trailing/training_loss", 0xdc904937682b93b6),
    ("ddpm_sample_trailing/errors", 0x9688783b734a9878),
    ("ddim/steps=1/sample", 0x7426370a72afd189),
    ("ddim/steps=1/trace", 0x3c491735e6d0d3af),
    ("ddim/steps=2/sample", 0xa59cbf4bd21de05f),
    ("ddim/steps=2/trace", 0xa7d56e2dac6daf79),
    ("ddim/steps=7/sample", 0xa9847c021bfb9aa9),
    ("ddim/steps=7/trace", 0x778752bd137fbedd),
    ("ddim/steps=15/sample", 0xc370348bdd96e167),
    ("ddim/steps=15/trace", 0x33de86e8d9dda2c6),
    ("ddim/steps=100/sample", 0xa71a6058049cf84c),
    ("ddim/steps=100/trace", 0x10c465e8e4bb4f43),
    ("ddim/training_loss", 0xa439e5b8ae2542bf),
    ("ddim/errors", 0xd3e7be6a9079792b),
    ("ddim_eta_trailing/steps=1/sample", 0xef50e4126b648ea5),
    ("ddim_eta_trailing/steps=1/trace", 0xeae2d0a0b42018b7),
    ("ddim_eta_trailing/steps=2/sample", 0x3e420fd055e46bc7),
    ("ddim_eta_trailing/steps=2/trace", 0xe14971b50b6019c5),
    ("ddim_eta_trailing/steps=7/sample", 0x49ab697d638731b6),
    ("ddim_eta_trailing/steps=7/trace", 0x334e5d86cd4cda5c),
    ("ddim_eta_trailing/steps=15/sample", 0xc89e9265579ad625),
    ("ddim_eta_trailing/steps=15/trace", 0x348f852fe2199567),
    ("ddim_eta_trailing/steps=100/sample", 0xcdf994d93093f98f),
    ("ddim_eta_trailing/steps=100/trace", 0x39dc0e1bb167082e),
    ("ddim_eta_trailing/training_loss", 0xa439e5b8ae2542bf),
    ("ddim_eta_trailing/errors", 0xd3e7be6a9079792b),
    ("ddim_sample_raw_eta1/steps=1/sample", 0x4e082875769eb3a9),
    ("ddim_sample_raw_eta1/steps=1/trace", 0xb7fb41175f068d4b),
    ("ddim_sample_raw_eta1/steps=2/sample", 0x96c2a7c9682be16b),
    ("ddim_sample_raw_eta1/steps=2/trace", 0x32830b2480fbb4ee),
    ("ddim_sample_raw_eta1/steps=7/sample", 0x61da1647f1198268),
    ("ddim_sample_raw_eta1/steps=7/trace", 0xad8cbd200608ce08),
    ("ddim_sample_raw_eta1/steps=15/sample", 0x1a1900b1a630f045),
    ("ddim_sample_raw_eta1/steps=15/trace", 0x078aadef9e4d2617),
    ("ddim_sample_raw_eta1/steps=100/sample", 0x6def966814dfab6b),
    ("ddim_sample_raw_eta1/steps=100/trace", 0xe2b1563bf88d7309),
    ("ddim_sample_raw_eta1/training_loss", 0xdc904937682b93b6),
    ("ddim_sample_raw_eta1/errors", 0xd3e7be6a9079792b),
    ("reference_guided/steps=1/sample", 0x295c386751f7cbd8),
    ("reference_guided/steps=1/trace", 0x99d1cacb201a8f96),
    ("reference_guided/steps=2/sample", 0xf8df9aa11b5b7ca5),
    ("reference_guided/steps=2/trace", 0x259a2ebc5af264cc),
    ("reference_guided/steps=5/sample", 0x948b24a1d8ce9a47),
    ("reference_guided/steps=5/trace", 0x2f7c4cf242e8a7c9),
    ("reference_guided/steps=7/sample", 0xa92e141e09081a04),
    ("reference_guided/steps=7/trace", 0xe75686d7d989e5bb),
    ("reference_guided/steps=100/sample", 0x41323f52b46258a3),
    ("reference_guided/steps=100/trace", 0xf1b21a957f6b4b01),
    ("reference_guided/training_loss", 0x9653c01f66e067c2),
    ("reference_guided/errors", 0x80ac5e9c4b280464),
    ("reference_guided_eta/steps=1/sample", 0x295c386751f7cbd8),
    ("reference_guided_eta/steps=1/trace", 0x99d1cacb201a8f96),
    ("reference_guided_eta/steps=2/sample", 0xa63a55bd18d5c1d4),
    ("reference_guided_eta/steps=2/trace", 0x0308580a90eafb10),
    ("reference_guided_eta/steps=5/sample", 0xd9efc120c38287a5),
    ("reference_guided_eta/steps=5/trace", 0x759baccfd0d756dd),
    ("reference_guided_eta/steps=7/sample", 0x0e97bb5ccd8785a1),
    ("reference_guided_eta/steps=7/trace", 0x38150a2bfbd22d26),
    ("reference_guided_eta/steps=100/sample", 0x54984a947907be74),
    ("reference_guided_eta/steps=100/trace", 0x0af8bb8d46180fdb),
    ("reference_guided_eta/training_loss", 0x9653c01f66e067c2),
    ("reference_guided_eta/errors", 0x80ac5e9c4b280464),
    ("reference_guided_ref_only_noclip_eta/steps=1/sample", 0x62e22e4ea828bd2c),
    ("reference_guided_ref_only_noclip_eta/steps=1/trace", 0xbf29e798f343a502),
    ("reference_guided_ref_only_noclip_eta/steps=2/sample", 0x09c2506bc81ce8e6),
    ("reference_guided_ref_only_noclip_eta/steps=2/trace", 0x516f0be1132e9b9b),
    ("reference_guided_ref_only_noclip_eta/steps=5/sample", 0x3558e26e900e43f9),
    ("reference_guided_ref_only_noclip_eta/steps=5/trace", 0xc0425fffe02596bf),
    ("reference_guided_ref_only_noclip_eta/steps=7/sample", 0x754fc5852da44581),
    ("reference_guided_ref_only_noclip_eta/steps=7/trace", 0xdc7e875d96ea3936),
    ("reference_guided_ref_only_noclip_eta/steps=100/sample", 0xe329d7e64797ebff),
    ("reference_guided_ref_only_noclip_eta/steps=100/trace", 0x7a46a7b1bd7d7a5c),
    ("reference_guided_ref_only_noclip_eta/training_loss", 0x37f92404b63db93c),
    ("reference_guided_ref_only_noclip_eta/errors", 0xbc347000dffe3fc0),
    ("flow_matching/steps=1/sample", 0x562f10da5979c637),
    ("flow_matching/steps=1/trace", 0xd39fc534d06ee595),
    ("flow_matching/steps=2/sample", 0x73635f38d8a28451),
    ("flow_matching/steps=2/trace", 0xbee80e1d5f407a5c),
    ("flow_matching/steps=5/sample", 0x04195328b647d8e9),
    ("flow_matching/steps=5/trace", 0xb8445e6719677a96),
    ("flow_matching/steps=7/sample", 0x4cef740ad8f20cbf),
    ("flow_matching/steps=7/trace", 0xe0051db3443f9ffa),
    ("flow_matching/steps=100/sample", 0x48d8e741f76a7366),
    ("flow_matching/steps=100/trace", 0x55901856c2deff1f),
    ("flow_matching/training_loss", 0x5de34c8619b4dec1),
    ("flow_matching/errors", 0x8e1ad54d745a80bb),
    ("flow_matching_scale/steps=1/sample", 0x562f10da5979c637),
    ("flow_matching_scale/steps=1/trace", 0xd39fc534d06ee595),
    ("flow_matching_scale/steps=2/sample", 0x73287276faee898b),
    ("flow_matching_scale/steps=2/trace", 0x128f20cadd3917de),
    ("flow_matching_scale/steps=5/sample", 0xb7bd7a296797c7d5),
    ("flow_matching_scale/steps=5/trace", 0x1faffcec709c18d5),
    ("flow_matching_scale/steps=7/sample", 0xb91ff8df8bae419f),
    ("flow_matching_scale/steps=7/trace", 0x738f4c7db2e344fe),
    ("flow_matching_scale/steps=100/sample", 0x0a146ce9f36dee61),
    ("flow_matching_scale/steps=100/trace", 0x3685547a99f3f5b3),
    ("flow_matching_scale/training_loss", 0xa48145ad19d7339e),
    ("flow_matching_scale/errors", 0x8e1ad54d745a80bb),
];

#[test]
fn samples_traces_losses_and_errors_are_bit_identical_to_the_pinned_ones() {
    let got = hash_probe::fingerprints(&|outputs| Box::new(ProbeDenoiser { outputs }));
    if std::env::var_os("POCO_PRINT_HASHES").is_some() {
        for (label, hash) in &got {
            println!("    (\"{label}\", 0x{hash:016x}),");
        }
    }
    let got: Vec<(&str, u64)> = got.iter().map(|(l, h)| (l.as_str(), *h)).collect();
    assert_eq!(got, EXPECTED);
}
