//! Names of the signals a model quantizes, and their saturation counters.
//!
//! A signal is one output of one stage in one fixed-point format. The hot path only increments an
//! array slot; names are attached when a report is written.

use serde::Serialize;

macro_rules! signals {
    ($($variant:ident => $name:literal,)*) => {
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
            /// The stage the signal belongs to (the part of the name before the dot).
            pub fn stage(self) -> &'static str {
                let n = self.name();
                &n[..n.find('.').unwrap_or(n.len())]
            }
        }
    };
}

signals! {
    ClipIn => "setup.clip_in",
    AttrIn => "setup.attr_in",
    VertexQ => "setup.vertex_q",
    ScreenXy => "setup.screen_xy",
    AttrQ => "setup.attr_q",
    GradNum => "setup.grad_num",
    InvArea => "setup.inv_area",
    QGrad => "setup.q_grad",
    AttrGrad => "setup.attr_grad",
    InterpQ => "interp.q",
    InterpAttrQ => "interp.attr_q",
    InterpW => "interp.w",
    InterpUv => "interp.uv",
    InterpDeriv => "interp.deriv",
    LodDerivTexels => "lod.deriv_texels",
    LodDerivSq => "lod.deriv_sq",
    LodLambda => "lod.lambda",
    LodProbeStep => "lod.probe_step",
    ProbeUv => "probe.uv",
    ProbeAccum => "probe.accum",
    SamplerCoord => "sampler.texel_coord",
    SamplerColor => "sampler.color",
    OutputRgba8 => "output.rgba8",
    GeomAttr => "frame.attr_in",
    FrameVector => "frame.vector",
    FrameTangent => "frame.tangent",
    BumpBlend => "bump.blend",
    ShadeVector => "shade.vector",
    EnvAngle => "env.angle",
    EnvFootprint => "env.footprint",
    EnvTexel => "env.texel",
    ShadeRadiance => "shade.radiance",
    ShadeHighlight => "shade.highlight",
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

impl std::ops::AddAssign<&Saturations> for Saturations {
    fn add_assign(&mut self, rhs: &Saturations) {
        for (a, b) in self.counts.iter_mut().zip(rhs.counts.iter()) {
            *a += b;
        }
    }
}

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
