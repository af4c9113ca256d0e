//! The signals of the model: every quantized value a stage produces, in one registry. A signal
//! is one output of one stage in one fixed-point format; its entry names it in reports and
//! gives the model key of its format. A signal of the colour chain is named by its key
//! (`lod.lambda`, `filter.probe_step`); where one key's format serves several signals (the
//! effect stages' `effects.vector` is the normal, the view and the reflection) or a signal has
//! no format of its own (the probe count), the name is `stage.role` and the key is beside it. Saturation counters and the compare's
//! statistics are both indexed by it. The hot path only increments an array slot; names are
//! attached when a report is written.

use serde::Serialize;

macro_rules! signals {
    ($($variant:ident => $name:literal, $key:literal;)*) => {
        /// Every quantized signal of the model, in pipeline order.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        #[repr(u8)]
        pub enum Signal { $($variant,)* }

        impl Signal {
            pub const ALL: &'static [Signal] = &[$(Signal::$variant,)*];
            pub const COUNT: usize = Self::ALL.len();
            /// The dotted name used in reports (`stage.signal`).
            pub fn name(self) -> &'static str {
                match self { $(Signal::$variant => $name,)* }
            }
            /// The model key of the signal's format (or of the choice that bounds it).
            pub fn key(self) -> &'static str {
                match self { $(Signal::$variant => $key,)* }
            }
            /// The stage the signal belongs to (the part of the name before the dot).
            pub fn stage(self) -> &'static str {
                let n = self.name();
                &n[..n.find('.').unwrap_or(n.len())]
            }
        }
    };
}

signals! {
    ClipIn => "setup.clip_in", "setup.clip_in";
    AttrIn => "setup.attr_in", "setup.attr_in";
    VertexQ => "setup.vertex_q", "setup.vertex_q";
    ScreenXy => "setup.screen_xy", "setup.screen_xy";
    AttrQ => "setup.attr_q", "setup.attr_q";
    GradNum => "setup.grad_num", "setup.grad_num";
    InvArea => "setup.inv_area", "setup.inv_area";
    QGrad => "setup.q_grad", "setup.q_grad";
    AttrGrad => "setup.attr_grad", "setup.attr_grad";
    InterpQ => "interp.q", "interp.q";
    InterpAttrQ => "interp.attr_q", "interp.attr_q";
    InterpW => "interp.w", "interp.w";
    InterpUv => "interp.uv", "interp.uv";
    InterpDeriv => "interp.deriv", "interp.deriv";
    LodDerivTexels => "lod.deriv_texels", "lod.deriv_texels";
    LodDerivSq => "lod.deriv_sq", "lod.deriv_sq";
    LodLambda => "lod.lambda", "lod.lambda";
    LodProbes => "lod.probes", "filter.max_probes";
    LodProbeStep => "filter.probe_step", "filter.probe_step";
    ProbeUv => "probe.uv", "interp.uv";
    ProbeAccum => "filter.accum", "filter.accum";
    SamplerCoord => "sampler.texel_coord", "sampler.texel_coord";
    SamplerColor => "sampler.color", "sampler.color";
    OutputRgba8 => "output.rgba8", "output.rounding";
    GeomAttr => "frame.attr_in", "effects.attr";
    FrameVector => "frame.vector", "effects.vector";
    FrameNormal => "frame.normal", "effects.vector";
    FrameTangent => "frame.tangent", "effects.tangent";
    BumpBlend => "bump.blend", "effects.roughness";
    BumpF => "bump.f", "effects.roughness.bump";
    BumpK => "bump.k", "effects.roughness.cov";
    ShadeVector => "shade.vector", "effects.vector";
    ShadeReflect => "shade.reflect", "effects.vector";
    EnvAngle => "env.angle", "effects.cordic";
    EnvUv => "env.uv", "interp.uv";
    EnvFootprint => "env.footprint", "effects.footprint";
    EnvDeriv => "env.deriv", "interp.deriv";
    EnvTexel => "env.texel", "effects.env_texel";
    EnvColor => "env.color", "effects.env_texel";
    ShadeRadiance => "shade.radiance", "effects.radiance";
    ShadeHighlight => "shade.highlight", "effects.shading.out";
}

/// Saturation (or wrap) events per signal. Merged with `+=`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Saturations {
    pub counts: [u64; Signal::COUNT],
}

impl Default for Saturations {
    fn default() -> Self {
        Saturations {
            counts: [0; Signal::COUNT],
        }
    }
}

impl Saturations {
    #[inline]
    pub fn slot(&mut self, s: Signal) -> &mut u64 {
        &mut self.counts[s as usize]
    }

    pub fn get(&self, s: Signal) -> u64 {
        self.counts[s as usize]
    }

    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// The non-zero counters by name, for reports.
    pub fn named(&self) -> Vec<(&'static str, u64)> {
        Signal::ALL
            .iter()
            .filter(|s| self.get(**s) > 0)
            .map(|s| (s.name(), self.get(*s)))
            .collect()
    }
}

crate::merge_fields!(Saturations { counts });

impl Serialize for Saturations {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let named = self.named();
        let mut m = s.serialize_map(Some(named.len()))?;
        for (k, v) in named {
            m.serialize_entry(k, &v)?;
        }
        m.end()
    }
}
