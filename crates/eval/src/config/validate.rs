//! The checks of a [`PolicyConfig`]: each value on its own, then the rules across sections.

use poco_diffusion::GeneratorConfig;
use poco_diffusion::unet::UnetConfig;

use super::{
    FusionKind, HeadNetworks, ImageEncoderKind, NormKind, PointCloudEncoderKind, PolicyConfig,
    StateEncoderKind, TactileEncoderKind,
};
use crate::error::{EvalError, Result};

fn fail<T>(key: &str, message: impl Into<String>) -> Result<T> {
    Err(EvalError::config(key, message))
}

fn positive(key: &str, value: usize) -> Result<()> {
    if value == 0 {
        return fail(key, "must be at least 1");
    }
    Ok(())
}

fn finite_positive(key: &str, value: f64) -> Result<()> {
    if !(value.is_finite() && value > 0.0) {
        return fail(key, format!("= {value}: must be a finite number > 0"));
    }
    Ok(())
}

fn widths(key: &str, widths: &Option<Vec<usize>>) -> Result<()> {
    if let Some(w) = widths
        && (w.is_empty() || w.contains(&0))
    {
        return fail(key, format!("= {w:?}: needs at least one width, all ≥ 1"));
    }
    Ok(())
}

pub(super) fn validate(c: &PolicyConfig) -> Result<()> {
    if !poco_sim::TASK_NAMES.contains(&c.task.as_str()) {
        return fail(
            "task",
            format!(
                "unknown task `{}`; allowed: {}",
                c.task,
                poco_sim::TASK_NAMES.join(", ")
            ),
        );
    }
    horizon(c)?;
    encoders(c)?;
    fusion(c)?;
    denoiser(c)?;
    generator(c)?;
    training(c)
}

fn horizon(c: &PolicyConfig) -> Result<()> {
    let h = &c.horizon;
    positive("horizon.obs_steps", h.obs_steps)?;
    positive("horizon.prediction", h.prediction)?;
    positive("horizon.action_steps", h.action_steps)?;
    if h.obs_steps > h.prediction {
        return fail(
            "horizon.obs_steps",
            format!(
                "= {} exceeds horizon.prediction = {}",
                h.obs_steps, h.prediction
            ),
        );
    }
    // The executed slice To−1 … To+Ta−2 must lie inside the H predicted steps.
    let max_ta = h.prediction - h.obs_steps + 1;
    if h.action_steps > max_ta {
        return fail(
            "horizon.action_steps",
            format!(
                "= {} exceeds prediction − obs_steps + 1 = {max_ta} (executed steps To−1 … \
                 To+Ta−2 must lie inside the chunk)",
                h.action_steps
            ),
        );
    }
    if let Some(m) = h.temporal_ensemble
        && (!m.is_finite() || m < 0.0)
    {
        return fail(
            "horizon.temporal_ensemble",
            format!("= {m}: the weight decay must be finite and ≥ 0"),
        );
    }
    Ok(())
}

fn encoders(c: &PolicyConfig) -> Result<()> {
    let pc = &c.point_cloud;
    if pc.encoder == PointCloudEncoderKind::Dp3 {
        positive("point_cloud.points", pc.points)?;
        if pc.points > poco_sim::MAX_POINTS {
            return fail(
                "point_cloud.points",
                format!(
                    "= {}: the simulator renders at most {} points per cloud",
                    pc.points,
                    poco_sim::MAX_POINTS
                ),
            );
        }
        positive("point_cloud.out_dim", pc.out_dim)?;
        widths("point_cloud.widths", &pc.widths)?;
        if pc.color && pc.widths.as_ref().is_some_and(|w| w.len() < 2) {
            return fail(
                "point_cloud.widths",
                "the XYZRGB encoder (color = true) needs at least two widths",
            );
        }
    }
    let t = &c.tactile;
    if t.encoder != TactileEncoderKind::None {
        positive("tactile.feature_dim", t.feature_dim)?;
        widths("tactile.marker_widths", &t.marker_widths)?;
    }
    if t.encoder == TactileEncoderKind::DualBranch && t.image_size < 11 {
        return fail(
            "tactile.image_size",
            format!(
                "= {}: the contact gate's SSIM needs at least 11×11 images (its Gaussian window)",
                t.image_size
            ),
        );
    }
    if t.uses_images() {
        if t.image_size < 8 {
            return fail(
                "tactile.image_size",
                format!("= {}: must be at least 8 pixels", t.image_size),
            );
        }
        resnet("tactile", t.resnet_width, t.resnet_norm, t.group_channels)?;
        let channels = 8 * t.resnet_width;
        let heads = t.attention_heads.unwrap_or((channels / 64).max(1));
        if heads == 0 || !channels.is_multiple_of(heads) {
            return fail(
                "tactile.attention_heads",
                format!(
                    "= {heads}: must divide the {channels} channels of the last feature map \
                     (8 × resnet_width)"
                ),
            );
        }
        positive("tactile.pose_head_hidden", t.pose_head_hidden)?;
        finite_positive(
            "tactile.pose_translation_scale",
            f64::from(t.pose_translation_scale),
        )?;
        finite_positive(
            "tactile.pose_rotation_scale",
            f64::from(t.pose_rotation_scale),
        )?;
        if !(t.contact_margin.is_finite() && t.contact_margin >= 0.0) {
            return fail(
                "tactile.contact_margin",
                format!("= {}: must be a finite number ≥ 0", t.contact_margin),
            );
        }
    }
    let im = &c.image;
    if im.encoder == ImageEncoderKind::Resnet18 {
        if im.cameras.is_empty() {
            return fail("image.cameras", "name at least one of \"front\", \"wrist\"");
        }
        for (i, cam) in im.cameras.iter().enumerate() {
            if im.cameras[..i].contains(cam) {
                return fail("image.cameras", format!("lists {cam:?} twice"));
            }
        }
        if im.image_size < 8 {
            return fail(
                "image.image_size",
                format!("= {}: must be at least 8 pixels", im.image_size),
            );
        }
        if let Some(crop) = im.crop
            && !(8..=im.image_size).contains(&crop)
        {
            return fail(
                "image.crop",
                format!(
                    "= {crop}: must lie in 8 ..= image.image_size = {}",
                    im.image_size
                ),
            );
        }
        resnet(
            "image",
            im.resnet_width,
            NormKind::GroupNorm,
            im.group_channels,
        )?;
        positive("image.keypoints", im.keypoints)?;
        positive("image.feature_dim", im.feature_dim)?;
    }
    if c.state.encoder == StateEncoderKind::Mlp {
        positive("state.hidden", c.state.hidden)?;
        positive("state.out_dim", c.state.out_dim)?;
    }
    if pc.encoder == PointCloudEncoderKind::None
        && im.encoder == ImageEncoderKind::None
        && !c.state.privileged
    {
        return fail(
            "point_cloud.encoder",
            "the policy needs a vision input: point_cloud.encoder = \"dp3\" or \
             image.encoder = \"resnet18\" (only the state oracle, state.privileged = true, \
             runs without one)",
        );
    }
    if pc.encoder == PointCloudEncoderKind::Dp3 && im.encoder == ImageEncoderKind::Resnet18 {
        return fail(
            "image.encoder",
            "\"resnet18\" (the DP baseline) cannot be combined with point_cloud.encoder = \"dp3\"",
        );
    }
    if im.encoder == ImageEncoderKind::Resnet18 && t.encoder != TactileEncoderKind::None {
        return fail(
            "tactile.encoder",
            "the image baseline (image.encoder = \"resnet18\") takes no touch: set \"none\"",
        );
    }
    Ok(())
}

fn resnet(section: &str, width: usize, norm: NormKind, group_channels: usize) -> Result<()> {
    positive(&format!("{section}.resnet_width"), width)?;
    if norm == NormKind::GroupNorm && (group_channels == 0 || !width.is_multiple_of(group_channels))
    {
        return fail(
            &format!("{section}.group_channels"),
            format!(
                "= {group_channels}: must divide resnet_width = {width} (every stage has a \
                 multiple of it)"
            ),
        );
    }
    Ok(())
}

fn fusion(c: &PolicyConfig) -> Result<()> {
    let t = &c.tactile;
    let pc = c.point_cloud.encoder == PointCloudEncoderKind::Dp3;
    let kind = c.fusion.kind;
    let tactile_name = match t.encoder {
        TactileEncoderKind::DualBranch => "dual_branch",
        TactileEncoderKind::WoPoseEst => "wo_pose_est",
        TactileEncoderKind::ContactOnly => "contact_only",
        TactileEncoderKind::None => "none",
    };
    match kind {
        FusionKind::None => {
            if t.encoder != TactileEncoderKind::None {
                return fail(
                    "fusion.kind",
                    format!(
                        "\"none\" keeps only the vision feature but tactile.encoder = \
                         \"{tactile_name}\"; allowed with touch: contact_attention, concat, \
                         concat_contact"
                    ),
                );
            }
        }
        FusionKind::ContactAttention | FusionKind::Concat => {
            if !pc {
                return fail(
                    "fusion.kind",
                    "needs F_pc: set point_cloud.encoder = \"dp3\" (or fusion.kind = \"none\")",
                );
            }
            if !t.has_pose_feature() {
                return fail(
                    "fusion.kind",
                    format!(
                        "needs F_pose, which tactile.encoder = \"{tactile_name}\" does not give; \
                         use \"dual_branch\" or \"wo_pose_est\""
                    ),
                );
            }
            if kind == FusionKind::ContactAttention && !t.has_contact_feature() {
                return fail("fusion.kind", "contact_attention needs F_contact");
            }
        }
        FusionKind::ConcatContact => {
            if !pc {
                return fail(
                    "fusion.kind",
                    "needs F_pc: set point_cloud.encoder = \"dp3\"",
                );
            }
            if !t.has_contact_feature() {
                return fail(
                    "fusion.kind",
                    "concat_contact needs F_contact: tactile.encoder must not be \"none\"",
                );
            }
        }
    }
    if kind != FusionKind::None && t.feature_dim != c.point_cloud.out_dim {
        return fail(
            "tactile.feature_dim",
            format!(
                "= {} must equal point_cloud.out_dim = {} (the fusion combines them)",
                t.feature_dim, c.point_cloud.out_dim
            ),
        );
    }
    Ok(())
}

fn denoiser(c: &PolicyConfig) -> Result<()> {
    let d = &c.denoiser;
    let unet = UnetConfig {
        action_dim: poco_data::ACTION_DIM,
        global_cond_dim: 1,
        down_dims: d.down_dims.clone(),
        kernel_size: d.kernel_size,
        step_embed_dim: d.step_embed_dim,
        n_groups: d.n_groups,
        film: d.film,
        output_multiplier: 1,
    };
    unet.validate()
        .map_err(|e| EvalError::config("denoiser", e.to_string()))?;
    let levels = d.down_dims.len();
    let factor = 1usize << (levels - 1).min(16);
    if !c.horizon.prediction.is_multiple_of(factor) {
        return fail(
            "horizon.prediction",
            format!(
                "= {} must be divisible by 2^(levels − 1) = {factor} for the {levels}-level \
                 U-Net (denoiser.down_dims)",
                c.horizon.prediction
            ),
        );
    }
    if d.networks == HeadNetworks::Two
        && matches!(
            c.generator,
            GeneratorConfig::ReferenceGuided(poco_diffusion::ReferenceGuidedConfig {
                objective: poco_diffusion::ReferenceObjective::Reference,
                ..
            })
        )
    {
        return fail(
            "denoiser.networks",
            "\"two\" networks need both heads: generator.objective = \"reference\" predicts \
             only Â_ref (use \"one\")",
        );
    }
    if d.networks == HeadNetworks::Two
        && !matches!(c.generator, GeneratorConfig::ReferenceGuided(_))
    {
        return fail(
            "denoiser.networks",
            "\"two\" is for the reference-guided generator's two heads; others use \"one\"",
        );
    }
    Ok(())
}

fn generator(c: &PolicyConfig) -> Result<()> {
    let check = |r: poco_diffusion::Result<()>| {
        r.map_err(|e| EvalError::config("generator", e.to_string()))
    };
    match &c.generator {
        GeneratorConfig::Ddpm(_) => {}
        GeneratorConfig::Ddim(g) => check(g.validate())?,
        GeneratorConfig::ReferenceGuided(g) => check(g.build_schedule().map(|_| ()))?,
        GeneratorConfig::FlowMatching(g) => check(g.validate())?,
        // Asking for its step limit builds it, which runs its factory's checks.
        GeneratorConfig::Registered { .. } => {}
    }
    // The training steps (DDPM, DDIM, reference-guided), unbounded for flow matching.
    let train_steps = c
        .generator
        .max_steps()
        .map_err(|e| EvalError::config("generator", e.to_string()))?
        .unwrap_or(usize::MAX);
    if train_steps == 0 {
        return fail("generator.num_train_steps", "must be at least 1");
    }
    if let Some(steps) = c.sampling.steps
        && (steps == 0 || steps > train_steps)
    {
        let limit = if train_steps == usize::MAX {
            "≥ 1".to_string()
        } else {
            format!("in 1 ..= {train_steps} (the training steps)")
        };
        return fail("sampling.steps", format!("= {steps}: must be {limit}"));
    }
    // Building the generator runs the generator's own checks (schedules, grids).
    let chunk = poco_diffusion::ChunkShape::new(c.horizon.prediction, poco_data::ACTION_DIM)
        .map_err(|e| EvalError::config("horizon.prediction", e.to_string()))?;
    c.generator
        .build(chunk)
        .map_err(|e| EvalError::config("generator", e.to_string()))?;
    Ok(())
}

fn training(c: &PolicyConfig) -> Result<()> {
    let t = &c.training;
    positive("training.batch_size", t.batch_size)?;
    positive("training.epochs", t.epochs)?;
    positive("training.checkpoint_every", t.checkpoint_every)?;
    positive("training.keep_last", t.keep_last)?;
    finite_positive("training.lr", t.lr)?;
    finite_positive("training.eps", t.eps)?;
    for (i, b) in t.betas.iter().enumerate() {
        if !(b.is_finite() && (0.0..1.0).contains(b)) {
            return fail(
                "training.betas",
                format!("β{} = {b}: must lie in [0, 1)", i + 1),
            );
        }
    }
    if !(t.rotation_min_range.is_finite() && t.rotation_min_range >= 0.0) {
        return fail(
            "training.rotation_min_range",
            format!("= {}: must be a finite number ≥ 0", t.rotation_min_range),
        );
    }
    if !(t.weight_decay.is_finite() && t.weight_decay >= 0.0) {
        return fail(
            "training.weight_decay",
            format!("= {}: must be a finite number ≥ 0", t.weight_decay),
        );
    }
    if !(t.ema_power.is_finite() && t.ema_power >= 0.0) {
        return fail(
            "training.ema_power",
            format!("= {}: must be ≥ 0", t.ema_power),
        );
    }
    finite_positive("training.ema_inv_gamma", t.ema_inv_gamma)?;
    if !(0.0..=1.0).contains(&t.ema_max_decay) {
        return fail(
            "training.ema_max_decay",
            format!("= {}: must lie in [0, 1]", t.ema_max_decay),
        );
    }
    if let Some(clip) = t.grad_clip {
        finite_positive("training.grad_clip", f64::from(clip))?;
    }
    if !(t.val_fraction.is_finite() && (0.0..1.0).contains(&t.val_fraction)) {
        return fail(
            "training.val_fraction",
            format!("= {}: must lie in [0, 1)", t.val_fraction),
        );
    }
    let p = &c.pose_training;
    positive("pose_training.batch_size", p.batch_size)?;
    positive("pose_training.epochs", p.epochs)?;
    positive("pose_training.checkpoint_every", p.checkpoint_every)?;
    positive("pose_training.sample_stride", p.sample_stride)?;
    finite_positive("pose_training.lr", p.lr)?;
    if !(p.weight_decay.is_finite() && p.weight_decay >= 0.0) {
        return fail("pose_training.weight_decay", "must be a finite number ≥ 0");
    }
    if let Some(clip) = p.grad_clip {
        finite_positive("pose_training.grad_clip", f64::from(clip))?;
    }
    if !(p.val_fraction.is_finite() && (0.0..1.0).contains(&p.val_fraction)) {
        return fail(
            "pose_training.val_fraction",
            format!("= {}: must lie in [0, 1)", p.val_fraction),
        );
    }
    Ok(())
}
