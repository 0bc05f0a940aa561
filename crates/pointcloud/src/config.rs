//! The `[point_cloud]` section of a policy config and the registry of point-cloud encoders it
//! names.
//!
//! The built-in encoders are `dp3` (DP3's PointNet, XYZ or — with `color = true` — XYZRGB) and
//! `none` (no point cloud: the image baseline, the state oracle). Code outside this crate adds
//! its own with [`register_point_cloud_encoder`]; its keys go in `[point_cloud.params]`.

use std::sync::{Arc, LazyLock};

use poco_tensor::VarBuilder;
use poco_tensor::registry::Registry;
use serde::{Deserialize, Serialize};

use crate::encoder::{PointCloudEncoder, PointNetConfig, PointNetEncoder, PointNetVariant};
use crate::error::{PointCloudError, Result};

/// What a point-cloud encoder reads and gives, known before it is built.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PointCloudCapabilities {
    /// Points per cloud it reads (`None`: it reads no point cloud).
    pub points: Option<usize>,
    /// Channels per point: 3 (XYZ) or 6 (XYZRGB, colours in `[0, 1]`).
    pub channels: usize,
    /// Size of the feature it gives (`F_pc`; 0 without a point cloud).
    pub out_dim: usize,
}

/// Builds one kind of point-cloud encoder: what a registry entry is.
pub trait PointCloudEncoderFactory: Send + Sync {
    /// What the encoder built from `config` reads and gives.
    fn capabilities(&self, config: &PointCloudConfig) -> PointCloudCapabilities;

    /// Checks the encoder's keys before anything is built (errors name the key).
    fn check(&self, config: &PointCloudConfig) -> Result<()>;

    /// Builds the encoder under `vb`; `None` for an encoder that reads no point cloud.
    fn build(
        &self,
        config: &PointCloudConfig,
        vb: &VarBuilder,
    ) -> Result<Option<Box<dyn PointCloudEncoder>>>;
}

fn unfit(key: &str, message: impl Into<String>) -> PointCloudError {
    PointCloudError::Unfit {
        key: key.to_string(),
        message: message.into(),
    }
}

fn no_params(config: &PointCloudConfig) -> Result<()> {
    match config.params.keys().next() {
        None => Ok(()),
        Some(key) => Err(unfit(
            "point_cloud.params",
            format!(
                "the built-in encoder `{}` takes no parameters (got `{key}`)",
                config.encoder
            ),
        )),
    }
}

struct Dp3Factory;

impl Dp3Factory {
    fn net(config: &PointCloudConfig) -> PointNetConfig {
        let mut net = if config.color {
            PointNetConfig::xyzrgb()
        } else {
            PointNetConfig {
                variant: PointNetVariant::Xyz,
                ..PointNetConfig::default()
            }
        };
        net.out_dim = config.out_dim;
        net.widths = config.widths.clone();
        net
    }
}

impl PointCloudEncoderFactory for Dp3Factory {
    fn capabilities(&self, config: &PointCloudConfig) -> PointCloudCapabilities {
        PointCloudCapabilities {
            points: Some(config.points),
            channels: if config.color { 6 } else { 3 },
            out_dim: config.out_dim,
        }
    }

    fn check(&self, config: &PointCloudConfig) -> Result<()> {
        no_params(config)?;
        if config.points == 0 {
            return Err(unfit("point_cloud.points", "must be at least 1"));
        }
        if config.out_dim == 0 {
            return Err(unfit("point_cloud.out_dim", "must be at least 1"));
        }
        if let Some(w) = &config.widths
            && (w.is_empty() || w.contains(&0))
        {
            return Err(unfit(
                "point_cloud.widths",
                format!("= {w:?}: needs at least one width, all ≥ 1"),
            ));
        }
        if config.color && config.widths.as_ref().is_some_and(|w| w.len() < 2) {
            return Err(unfit(
                "point_cloud.widths",
                "the XYZRGB encoder (color = true) needs at least two widths",
            ));
        }
        Ok(())
    }

    fn build(
        &self,
        config: &PointCloudConfig,
        vb: &VarBuilder,
    ) -> Result<Option<Box<dyn PointCloudEncoder>>> {
        Ok(Some(Box::new(PointNetEncoder::new(vb, Self::net(config))?)))
    }
}

struct NoneFactory;

impl PointCloudEncoderFactory for NoneFactory {
    fn capabilities(&self, _: &PointCloudConfig) -> PointCloudCapabilities {
        PointCloudCapabilities::default()
    }

    fn check(&self, config: &PointCloudConfig) -> Result<()> {
        no_params(config)
    }

    fn build(
        &self,
        _: &PointCloudConfig,
        _: &VarBuilder,
    ) -> Result<Option<Box<dyn PointCloudEncoder>>> {
        Ok(None)
    }
}

static ENCODERS: LazyLock<Registry<dyn PointCloudEncoderFactory>> = LazyLock::new(|| {
    let registry: Registry<dyn PointCloudEncoderFactory> = Registry::new("point-cloud encoder");
    let built_in: [(&str, Arc<dyn PointCloudEncoderFactory>); 2] = [
        ("dp3", Arc::new(Dp3Factory)),
        ("none", Arc::new(NoneFactory)),
    ];
    for (name, factory) in built_in {
        // The built-in names are distinct and valid.
        let _ = registry.register(name, factory);
    }
    registry
});

/// The registry of point-cloud encoders: `dp3`, `none`, then whatever
/// [`register_point_cloud_encoder`] added.
pub fn point_cloud_encoders() -> &'static Registry<dyn PointCloudEncoderFactory> {
    &ENCODERS
}

/// Registers a point-cloud encoder that configs can name as `[point_cloud] encoder = "name"`.
pub fn register_point_cloud_encoder(
    name: &str,
    factory: Arc<dyn PointCloudEncoderFactory>,
) -> Result<()> {
    point_cloud_encoders()
        .register(name, factory)
        .map_err(|reason| PointCloudError::InvalidParameter {
            what: "point-cloud encoder registration",
            reason,
        })
}

/// The `[point_cloud]` section (docs/configs.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PointCloudConfig {
    /// A registered encoder: `dp3` (default), `none`, or one added by
    /// [`register_point_cloud_encoder`].
    pub encoder: String,
    /// Np, points per cloud; the data must have exactly this many (default 512).
    pub points: usize,
    /// Feed the RGB colour of each point too (DP3's XYZRGB encoder; default false).
    pub color: bool,
    /// Size of `F_pc` (default 64).
    pub out_dim: usize,
    /// Widths of the per-point layers; absent = DP3's (`[64, 128, 256]`, XYZRGB adds 512).
    pub widths: Option<Vec<usize>>,
    /// Keys of a registered encoder (the built-ins take none); left out of saved configs when
    /// empty.
    #[serde(skip_serializing_if = "toml::Table::is_empty")]
    pub params: toml::Table,
}

impl Default for PointCloudConfig {
    fn default() -> Self {
        Self {
            encoder: "dp3".into(),
            points: 512,
            color: false,
            out_dim: 64,
            widths: None,
            params: toml::Table::new(),
        }
    }
}

impl PointCloudConfig {
    /// The registered factory of the encoder (an error naming `point_cloud.encoder` and the
    /// registered encoders otherwise).
    pub fn factory(&self) -> Result<Arc<dyn PointCloudEncoderFactory>> {
        point_cloud_encoders().get(&self.encoder).ok_or_else(|| {
            unfit(
                "point_cloud.encoder",
                point_cloud_encoders().unknown(&self.encoder),
            )
        })
    }

    /// What the configured encoder reads and gives.
    pub fn capabilities(&self) -> Result<PointCloudCapabilities> {
        Ok(self.factory()?.capabilities(self))
    }

    /// Checks the section (errors name the key).
    pub fn validate(&self) -> Result<()> {
        self.factory()?.check(self)
    }

    /// Validates, then builds the encoder under `vb` (`None`: no point cloud).
    pub fn build(&self, vb: &VarBuilder) -> Result<Option<Box<dyn PointCloudEncoder>>> {
        let factory = self.factory()?;
        factory.check(self)?;
        factory.build(self, vb)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use poco_tensor::{ParamStore, Tensor};

    #[test]
    fn the_section_builds_dp3_or_nothing_and_names_bad_keys() {
        let config: PointCloudConfig = toml::from_str("points = 8\ncolor = true\n").unwrap();
        let caps = config.capabilities().unwrap();
        assert_eq!((caps.points, caps.channels, caps.out_dim), (Some(8), 6, 64));
        let store = ParamStore::new(0);
        let net = config.build(&store.root()).unwrap().expect("dp3");
        assert_eq!((net.in_channels(), net.out_dim()), (6, 64));
        let f = net.encode(&Tensor::ones(&[2, 8, 6]).unwrap()).unwrap();
        assert_eq!(f.dims(), &[2, 64]);
        let none: PointCloudConfig = toml::from_str("encoder = \"none\"\n").unwrap();
        assert!(none.build(&store.root().pp("n")).unwrap().is_none());
        assert_eq!(none.capabilities().unwrap().points, None);
        let e = PointCloudConfig {
            encoder: "pointnet2".into(),
            ..PointCloudConfig::default()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("point_cloud.encoder") && e.contains("dp3, none"),
            "{e}"
        );
        let e = PointCloudConfig {
            widths: Some(vec![]),
            ..PointCloudConfig::default()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("point_cloud.widths"), "{e}");
        assert_eq!(
            toml::to_string(&PointCloudConfig::default()).unwrap(),
            "encoder = \"dp3\"\npoints = 512\ncolor = false\nout_dim = 64\n"
        );
    }
}
