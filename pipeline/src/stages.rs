//! The built stage units of one model for one frame size.

use texsim_models::config::ModelConfig;
use texsim_models::error::KeyError;
use texsim_models::stages::filter::FilterUnits;
use texsim_models::stages::interp::InterpUnit;
use texsim_models::stages::output::OutputUnit;
use texsim_models::stages::setup::SetupUnit;

use crate::effects::EffectStages;

/// Every unit of the texture unit, built once per model: the colour chain's, the filters', and
/// the effect stages'.
#[derive(Clone, Debug)]
pub struct Stages {
    pub setup: SetupUnit,
    pub interp: InterpUnit,
    pub filter: FilterUnits,
    pub output: OutputUnit,
    pub effects: EffectStages,
}

/// A model whose units cannot be built: its name and the key at fault.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("model `{model}`: {source}")]
pub struct ModelError {
    pub model: String,
    pub source: KeyError,
}

impl Stages {
    pub fn new(cfg: &ModelConfig, width: u32, height: u32) -> Result<Self, ModelError> {
        let build = || -> Result<Self, KeyError> {
            // The units rely on validated widths (e.g. fraction bits ≤ 62 for their roundings).
            cfg.validate()?;
            Ok(Stages {
                setup: SetupUnit::new(&cfg.setup, width, height)?,
                interp: InterpUnit::new(&cfg.interp, &cfg.setup)?,
                filter: FilterUnits::new(cfg)?,
                output: OutputUnit::new(&cfg.output, &cfg.sampler.color),
                effects: EffectStages::new(cfg)?,
            })
        };
        build().map_err(|source| ModelError {
            model: cfg.name.clone(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_refuse_an_invalid_model_instead_of_panicking() {
        let mut cfg = texsim_models::config::preset("d3d11").unwrap();
        cfg.lod.lambda.frac_bits = 70;
        let err = Stages::new(&cfg, 64, 64).expect_err("an invalid width is refused");
        assert_eq!(err.model, "d3d11");
        assert_eq!(err.source.key, "lod.lambda.frac_bits");
        assert!(err.source.message.contains("70"), "{err}");
    }
}
