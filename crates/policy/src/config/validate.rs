//! The checks of a [`PolicyConfig`]: each value on its own, then the rules across sections.

use poco_diffusion::GeneratorConfig;

use super::{HeadNetworks, ImageEncoderKind, NormKind, PolicyConfig, StateEncoderKind};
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

/// A component's config error as poco-eval's, keeping the key the component names.
pub(crate) trait ComponentConfigError: std::fmt::Display {
    /// `(key, message)` when the error is about a config key.
    fn config_key(&self) -> Option<(String, String)>;
}

impl ComponentConfigError for poco_tactile::TactileError {
    fn config_key(&self) -> Option<(String, String)> {
        match self {
            poco_tactile::TactileError::Unfit { key, message } => {
                Some((key.clone(), message.clone()))
            }
            _ => None,
        }
    }
}

impl ComponentConfigError for poco_pointcloud::PointCloudError {
    fn config_key(&self) -> Option<(String, String)> {
        match self {
            poco_pointcloud::PointCloudError::Unfit { key, message } => {
                Some((key.clone(), message.clone()))
            }
            _ => None,
        }
    }
}

impl ComponentConfigError for poco_fusion::FusionError {
    fn config_key(&self) -> Option<(String, String)> {
        match self {
            poco_fusion::FusionError::Unfit { key, message } => {
                Some((key.to_string(), message.clone()))
            }
            _ => None,
        }
    }
}

/// Maps a component's config error to [`EvalError::Config`] with its key (errors that are not
/// about a key keep their section).
pub(crate) fn config_error<E: ComponentConfigError>(e: E) -> EvalError {
    match e.config_key() {
        Some((key, message)) => EvalError::config(key, message),
        None => EvalError::config("", e.to_string()),
    }
}

fn encoders(c: &PolicyConfig) -> Result<()> {
    let pc = &c.point_cloud;
    pc.validate().map_err(config_error)?;
    let pc_caps = pc.capabilities().map_err(config_error)?;
    if let Some(points) = pc_caps.points
        && points > poco_sim::MAX_POINTS
    {
        return fail(
            "point_cloud.points",
            format!(
                "= {points}: the simulator renders at most {} points per cloud",
                poco_sim::MAX_POINTS
            ),
        );
    }
    let t = &c.tactile;
    t.validate().map_err(config_error)?;
    let t_caps = t.capabilities().map_err(config_error)?;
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
        poco_tactile::check_resnet(
            "image",
            im.resnet_width,
            NormKind::GroupNorm,
            im.group_channels,
        )
        .map_err(config_error)?;
        positive("image.keypoints", im.keypoints)?;
        positive("image.feature_dim", im.feature_dim)?;
    }
    if c.state.encoder == StateEncoderKind::Mlp {
        positive("state.hidden", c.state.hidden)?;
        positive("state.out_dim", c.state.out_dim)?;
    }
    let points = pc_caps.points.is_some();
    if !points && im.encoder == ImageEncoderKind::None && !c.state.privileged {
        return fail(
            "point_cloud.encoder",
            "the policy needs a vision input: point_cloud.encoder = \"dp3\" or \
             image.encoder = \"resnet18\" (only the state oracle, state.privileged = true, \
             runs without one)",
        );
    }
    if points && im.encoder == ImageEncoderKind::Resnet18 {
        return fail(
            "image.encoder",
            "\"resnet18\" (the DP baseline) cannot be combined with a point-cloud encoder \
             (point_cloud.encoder = \"none\")",
        );
    }
    if im.encoder == ImageEncoderKind::Resnet18 && t_caps.gives_features() {
        return fail(
            "tactile.encoder",
            "the image baseline (image.encoder = \"resnet18\") takes no touch: set \"none\"",
        );
    }
    Ok(())
}

/// What the encoders give the fusion, from their capabilities (the vision feature is the point
/// cloud's `F_pc` or, for the image baseline, the cameras' features side by side).
pub(crate) fn fusion_inputs(c: &PolicyConfig) -> Result<poco_fusion::FusionInputs> {
    let pc = c.point_cloud.capabilities().map_err(config_error)?;
    let t = c.tactile.capabilities().map_err(config_error)?;
    let vision_dim = if pc.points.is_some() {
        pc.out_dim
    } else if c.image.encoder == ImageEncoderKind::Resnet18 {
        c.image.cameras.len() * c.image.feature_dim
    } else {
        0
    };
    Ok(poco_fusion::FusionInputs {
        vision_dim,
        point_cloud: pc.points.is_some(),
        tactile_dim: c.tactile.feature_dim,
        pose: t.pose_feature,
        contact: t.contact_feature,
        tactile_encoder: c.tactile.encoder.clone(),
        pose_encoders: c.tactile.pose_feature_encoders(),
    })
}

fn fusion(c: &PolicyConfig) -> Result<()> {
    let inputs = fusion_inputs(c)?;
    c.fusion.check(&inputs).map_err(config_error)
}

fn denoiser(c: &PolicyConfig) -> Result<()> {
    let d = &c.denoiser;
    d.unet(poco_data::ACTION_DIM, 1, 1)
        .validate()
        .map_err(|e| EvalError::config("denoiser", e.to_string()))?;
    let levels = d.down_dims.len();
    let factor = d.horizon_factor();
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
