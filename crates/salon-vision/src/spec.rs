//! Which backbone to run, as one typed value: what `--backbone` and a profile's
//! `[vision]` section name. Adding a backbone (RADIO next) means a variant here, its
//! file beside `dinov2.rs`, and nothing outside this crate.

use crate::backbone::Backbone;
use crate::builtin::{BuiltinBackbone, BuiltinConfig};
use crate::dinov2_config::Dinov2Config;
use crate::error::{invalid, Result};

/// A backbone and its settings.
#[derive(Debug, Clone, PartialEq)]
pub enum BackboneSpec {
    /// Colour and texture statistics: no weights, any machine.
    Builtin(BuiltinConfig),
    /// DINOv2 (cargo feature `dinov2`) from a Hugging Face `model.safetensors` (`config.weights`);
    /// `hf:facebook/dinov2-small` downloads it (cargo feature `hub`).
    Dinov2(Dinov2Config),
}

impl Default for BackboneSpec {
    fn default() -> Self {
        BackboneSpec::Builtin(BuiltinConfig::default())
    }
}

impl BackboneSpec {
    /// The names `--backbone` accepts.
    pub const NAMES: [&'static str; 2] = ["builtin", "dinov2"];

    /// The spec a name and an optional weights file stand for (the built-in backbone with
    /// `builtin`'s settings, DINOv2 with `dinov2`'s).
    pub fn from_name(
        name: &str,
        builtin: &BuiltinConfig,
        dinov2: &Dinov2Config,
        weights: Option<&std::path::Path>,
    ) -> Result<BackboneSpec> {
        match name {
            "builtin" => Ok(BackboneSpec::Builtin(builtin.clone())),
            "dinov2" => match weights {
                Some(w) if !w.as_os_str().is_empty() => {
                    Ok(BackboneSpec::Dinov2(Dinov2Config { weights: w.to_path_buf(), ..dinov2.clone() }))
                }
                _ => Err(invalid("backbone", "dinov2 needs weights (--weights model.safetensors)")),
            },
            other => {
                Err(invalid("backbone", format!("unknown backbone `{other}` (known: {})", Self::NAMES.join(", "))))
            }
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            BackboneSpec::Builtin(_) => "builtin",
            BackboneSpec::Dinov2(_) => "dinov2",
        }
    }

    /// The backbone itself (weights loaded, or downloaded with the `hub` feature).
    pub fn build(&self) -> Result<Box<dyn Backbone>> {
        match self {
            BackboneSpec::Builtin(config) => Ok(Box::new(BuiltinBackbone::new(config.clone())?)),
            BackboneSpec::Dinov2(config) => dinov2(config),
        }
    }
}

#[cfg(feature = "dinov2")]
fn dinov2(config: &Dinov2Config) -> Result<Box<dyn Backbone>> {
    let weights = &config.weights;
    let text = weights.to_string_lossy();
    let local = match text.strip_prefix("hf:") {
        #[cfg(feature = "hub")]
        Some(id) => crate::dinov2::download(id)?,
        #[cfg(not(feature = "hub"))]
        Some(_) => return Err(invalid("backbone", "downloading from the hub needs the cargo feature `hub`")),
        None => weights.to_path_buf(),
    };
    Ok(Box::new(crate::dinov2::Dinov2::load(Dinov2Config { weights: local, ..config.clone() })?))
}

#[cfg(not(feature = "dinov2"))]
fn dinov2(_: &Dinov2Config) -> Result<Box<dyn Backbone>> {
    Err(invalid("backbone", "this build has no DINOv2: rebuild with `cargo build --release --features dinov2`"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_give_their_backbones_and_unknown_names_are_refused() {
        let builtin = BuiltinConfig { stride: 8, ..BuiltinConfig::default() };
        let spec = BackboneSpec::from_name("builtin", &builtin, &Dinov2Config::default(), None).unwrap();
        assert_eq!(spec, BackboneSpec::Builtin(builtin));
        assert!(spec.build().unwrap().id().contains('8'), "{}", spec.build().unwrap().id());
        let e = BackboneSpec::from_name("radio", &BuiltinConfig::default(), &Dinov2Config::default(), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("radio") && e.contains("builtin, dinov2"), "{e}");
        let e = BackboneSpec::from_name("dinov2", &BuiltinConfig::default(), &Dinov2Config::default(), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("weights"), "{e}");
    }
}
