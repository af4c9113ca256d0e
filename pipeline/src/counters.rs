//! Counters of every stage, owned by the pipeline and merged with `+=` (`texsim_models::tally`:
//! each struct lists its fields once). Names are attached only when a report is written (serde
//! field names), and one reporter prints them all (`texsim::report`).

use serde::Serialize;
use texsim_models::merge_fields;
use texsim_models::signals::Saturations;
use texsim_models::stages::sampler::SampleWork;
use texsim_models::tally::Merge;

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SetupCounters {
    pub primitives: u64,
    /// Primitives whose fixed-point area was zero: their quads draw nothing.
    pub rejected: u64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct InterpCounters {
    pub quads: u64,
    /// Pixels interpolated (four per quad, covered or not).
    pub pixels: u64,
    /// Pixels interpolated only for the derivatives (not covered).
    pub helper_pixels: u64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LodCounters {
    pub fragments: u64,
    /// Fragments that read one level only (magnification, top level or a zero blend weight).
    pub single_level: u64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SamplerCounters {
    pub fragments: u64,
    #[serde(flatten)]
    pub work: SampleWork,
    /// Fragments by probe count.
    pub probe_histogram: Histogram,
}

/// Counts by a small integer value (probes per fragment); written as {"value": count} for the
/// non-zero entries.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Histogram(pub Vec<u64>);

impl Histogram {
    #[inline]
    pub fn record(&mut self, value: u64) {
        let i = value as usize;
        if i >= self.0.len() {
            self.0.resize(i + 1, 0);
        }
        self.0[i] += 1;
    }

    /// The mean value.
    pub fn mean(&self) -> f64 {
        let n: u64 = self.0.iter().sum();
        let s: u64 = self.0.iter().enumerate().map(|(v, c)| v as u64 * c).sum();
        if n == 0 {
            0.0
        } else {
            s as f64 / n as f64
        }
    }
}

impl Merge for Histogram {
    fn merge(&mut self, o: &Histogram) {
        if o.0.len() > self.0.len() {
            self.0.resize(o.0.len(), 0);
        }
        for (a, b) in self.0.iter_mut().zip(&o.0) {
            *a += b;
        }
    }
}

impl Serialize for Histogram {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let nz: Vec<_> = self.0.iter().enumerate().filter(|(_, c)| **c > 0).collect();
        let mut m = s.serialize_map(Some(nz.len()))?;
        for (v, c) in nz {
            m.serialize_entry(&v.to_string(), c)?;
        }
        m.end()
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct OutputCounters {
    pub fragments: u64,
}

/// All counters of one run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Counters {
    pub setup: SetupCounters,
    pub interp: InterpCounters,
    pub lod: LodCounters,
    pub sampler: SamplerCounters,
    pub output: OutputCounters,
    /// The effect stages (written only when a shaded material ran).
    #[serde(skip_serializing_if = "crate::effects::EffectsCounters::is_empty")]
    pub effects: crate::effects::EffectsCounters,
    /// Saturation or wrap events per signal (only non-zero ones are written).
    pub saturations: Saturations,
}

merge_fields!(SetupCounters {
    primitives,
    rejected
});
merge_fields!(InterpCounters {
    quads,
    pixels,
    helper_pixels
});
merge_fields!(LodCounters {
    fragments,
    single_level
});
merge_fields!(SamplerCounters {
    fragments,
    work,
    probe_histogram
});
merge_fields!(OutputCounters { fragments });
merge_fields!(Counters {
    setup,
    interp,
    lod,
    sampler,
    output,
    effects,
    saturations,
});
