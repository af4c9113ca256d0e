//! A filter variant added from outside the pipeline: point sampling (the nearest texel of the
//! selected level), written here as its own stage and filter and run by the fixed pipeline,
//! the float reference and the compare without any edit to `pipeline/` (`docs/architecture.md`,
//! "Adding a filter"). A registered filter would add one `FilterKind` variant and one arm of
//! `filter::visit`.

use texsim_models::fixed::Format;
use texsim_models::signals::Signal;
use texsim_models::stages::aniso::AnisoOut;
use texsim_models::stages::filter::{Filter, FilterUnits, Twins};
use texsim_models::stages::interp::FragmentUv;
use texsim_models::stages::lod::TexDims;
use texsim_models::stages::sampler::{TexelSource, Work};
use texsim_models::stages::words::Fields;
use texsim_models::stages::{Checks, Eval, Evaluated, FetchIn, Fx, Io, Num, Scratch, Stage};
use texsim_models::texture::Texture;
use texsim_pipeline::compare::Comparer;
use texsim_pipeline::timing::NoTiming;
use texsim_pipeline::{FixedPipeline, FloatPipeline, Replay, Stages};

use crate::common::job;

/// The nearest texel of the selection's finer level, in the sampler's colour format.
struct PointSampler {
    uv: Format,
    color: Format,
}

impl PointSampler {
    /// The texel index of coordinate `u` (raw at the uv format) on a side of `size` texels:
    /// ⌊u·size⌋, an exact shift of the product.
    fn index(&self, u: i64, size: u32) -> i64 {
        ((u as i128 * size as i128) >> self.uv.frac_bits) as i64
    }

    fn texel(
        tex: &Texture,
        level: u32,
        wrap: texsim_models::stages::sampler::Wrap,
        s: i64,
        t: i64,
    ) -> [u8; 4] {
        let l = &tex.levels[level as usize];
        l.texel(wrap.u.apply(s, l.width), wrap.v.apply(t, l.height))
    }
}

impl Stage for PointSampler {
    const NAME: &'static str = "sampler";
    const UNIT: &'static str = "point";
    type Ctx<'a> = TexelSource<'a>;
    type In = FetchIn;
    type Out = [Num; 4];

    fn input_fields(&self, x: &mut Fx<FetchIn>, f: &mut dyn Fields) {
        texsim_models::stages::sampler::fetch_in_fields(x, f);
    }

    fn output_fields(&self, y: &mut [i64; 4], f: &mut dyn Fields) {
        f.nums(format_args!("color"), "sampler.color", y);
    }

    fn fixed<W: Work>(
        &self,
        src: TexelSource<'_>,
        (f, sel): &(FragmentUv<i64>, AnisoOut<i64>),
        io: &mut Io<'_, W>,
    ) -> [i64; 4] {
        let l = &src.tex.levels[sel.lod.level as usize];
        let (s, t) = (self.index(f.u, l.width), self.index(f.v, l.height));
        let (x, y) = (src.wrap.u.apply(s, l.width), src.wrap.v.apply(t, l.height));
        io.work.probe();
        io.work.bilinear(sel.lod.level, [x, x], [y, y]);
        l.texel(x, y).map(|c| (c as i64) << self.color.frac_bits)
    }

    fn float(
        &self,
        src: TexelSource<'_>,
        (f, sel): &(FragmentUv<f64>, AnisoOut<f64>),
        _: &mut Scratch,
    ) -> [f64; 4] {
        let l = &src.tex.levels[sel.lod.level as usize];
        let s = (f.u * l.width as f64).floor() as i64;
        let t = (f.v * l.height as f64).floor() as i64;
        Self::texel(src.tex, sel.lod.level, src.wrap, s, t).map(|c| c as f64)
    }

    fn dequantize(&self, c: &[i64; 4]) -> [f64; 4] {
        c.map(|x| self.color.to_f64(x))
    }

    /// A texel is returned exactly: no local difference at all (the shadow's coordinate is the
    /// fixed one, dequantized, so it picks the same texel).
    fn check<C: Checks>(&self, _: TexelSource<'_>, r: &Evaluated<'_, Self>, c: &mut C) {
        for ch in 0..4 {
            c.end_to_end(Signal::SamplerColor, &self.color, r.fixed[ch], r.float[ch]);
            let diff = (r.dequantized[ch] - r.shadow[ch]).abs();
            c.local(Signal::SamplerColor, diff, 0.0, false);
        }
    }
}

/// Point sampling: the isotropic LOD's level, then the nearest texel.
struct Point;

impl Filter for Point {
    const NAME: &'static str = "point";

    fn select<E: Eval>(
        e: &mut E,
        u: &FilterUnits,
        dims: TexDims,
        frag: &E::V<FragmentUv<Num>>,
        quiet: bool,
    ) -> E::V<AnisoOut<Num>> {
        if quiet {
            e.run_quiet(&u.lod, dims, frag)
        } else {
            e.run(&u.lod, dims, frag)
        }
    }

    fn sample<E: Eval>(
        e: &mut E,
        u: &FilterUnits,
        src: TexelSource<'_>,
        x: &E::V<FetchIn>,
    ) -> E::V<[Num; 4]> {
        let point = PointSampler {
            uv: u.probe.sampler.uv_format(),
            color: u.sampler.cfg.color,
        };
        e.sample(&point, src, x)
    }
}

#[test]
fn a_filter_written_outside_the_pipeline_runs_in_every_evaluator() {
    let j = job("checker-plane");
    let h = &j.header;
    for name in ["vulkan-core", "d3d11", "wide"] {
        let model = texsim_models::config::preset(name).unwrap();
        let stages = Stages::new(&model, h.width, h.height).unwrap();
        let mut fixed = Box::new(
            FixedPipeline::<Twins<Point>, NoTiming>::new(&stages, &j.scene, NoTiming::default())
                .unwrap(),
        );
        j.run(fixed.as_mut()).unwrap();
        let fixed = fixed.finish();
        let mut float = Box::new(FloatPipeline::<Twins<Point>>::new(&stages, &j.scene).unwrap());
        j.run(float.as_mut()).unwrap();
        let float = float.finish();
        let mut cmp = Comparer::with_filter::<Point>(&stages, &j.scene, name).unwrap();
        j.run(&mut cmp).unwrap();
        let (report, _, cmp_fixed, _) = cmp.finish();

        // Every mismatch is explained, and the compare ran the same chain as the pipelines.
        assert!(
            report.all_explained(),
            "{name}: {:?}",
            report.unexplained_examples
        );
        assert_eq!(cmp_fixed.rgba, fixed.frame.rgba, "{name}");
        assert_eq!(report.fixed_counters, fixed.counters, "{name}");
        let color = report.signal("sampler.color").unwrap();
        assert_eq!(
            color.local.within_bound, color.values,
            "{name}: texels are exact"
        );

        // Point sampling is what it says: every pixel is a texel of the texture, the fixed and
        // float images agree where their LODs do, and it is not the trilinear image.
        let texels: std::collections::HashSet<[u8; 4]> = j.scene.textures[0]
            .levels
            .iter()
            .flat_map(|l| l.texels.iter().copied())
            .collect();
        for (p, covered) in fixed.frame.rgba.iter().zip(&fixed.frame.covered) {
            assert!(!covered || texels.contains(p), "{name}: {p:?} is no texel");
        }
        let same = (fixed.frame.rgba.iter().zip(&float.frame.rgba))
            .filter(|(a, b)| a == b)
            .count();
        assert!(
            same as f64 > 0.95 * fixed.frame.rgba.len() as f64,
            "{name}: {same}"
        );
        let (tri, _) = texsim::commands::replay::replay(&j, &model, false).unwrap();
        assert_ne!(
            tri.rgba, fixed.frame.rgba,
            "{name}: point sampling is not trilinear"
        );
        // One probe and one (degenerate) bilinear sample per fragment.
        let frags = fixed.counters.sampler.fragments;
        assert_eq!(fixed.counters.sampler.work.probes, frags, "{name}");
        assert_eq!(
            fixed.counters.sampler.work.bilinear_samples, frags,
            "{name}"
        );
    }
}
