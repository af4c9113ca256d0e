//! The chain of stages, written once: how a primitive is set up and how a quad goes through
//! interpolation, the texture filter, the effect stages of its material and the output. Every
//! pipeline drives it with its own [`Evaluator`]: the fixed model (functional or with the cycle
//! model), the float reference, or the compare of the two.
//!
//! The chain is monomorphised per filter (`F`), per evaluator (which carries the timer) and per
//! material chain (`BUMP`, `ENV`, `HIGHLIGHT`, matched once per quad by [`with_chain!`]), so a
//! stage the chain does not contain costs nothing per fragment.

use texsim_models::config::FilterKind;
use texsim_models::stages::aniso::AnisoOut;
use texsim_models::stages::bump::MapFetchCtx;
use texsim_models::stages::envmap::{EnvMap, EnvQuadCtx};
use texsim_models::stages::fetch::Levels;
use texsim_models::stages::filter::{FilterFor, FilterUnits, Twins};
use texsim_models::stages::frame::{FrameCtx, LocalFrame, PrimGeom};
use texsim_models::stages::highlight::HighlightCtx;
use texsim_models::stages::interp::{FragmentUv, QuadAt, QUAD_PIXELS};
use texsim_models::stages::lod::TexDims;
use texsim_models::stages::mixture::{self, MAX_LOOKUPS};
use texsim_models::stages::probe::Anisotropic;
use texsim_models::stages::roughness::RoughTexel;
use texsim_models::stages::sampler::TexelSource;
use texsim_models::stages::sampler::Trilinear;
use texsim_models::stages::setup::Planes;
use texsim_models::stages::surface::Surface;
use texsim_models::stages::{EffectMap, Eval, Num, Same};

use crate::counters::Counters;
use crate::effects::{bary_input, map_dims, EffectMaps, MaterialConsts};
use crate::scene::{MaterialIn, PrimitiveIn, QuadIn, SceneData, SceneError};
use crate::stages::Stages;
use crate::timing::effects as fx_ops;
use texsim_models::stages::frame::FrameKind;

/// What the chain runs on: the model's units, the scene, and its effect maps (built when the
/// scene has shaded materials).
#[derive(Clone, Copy)]
pub(crate) struct Chain<'a> {
    pub stages: &'a Stages,
    pub scene: &'a SceneData,
    pub maps: Option<&'a EffectMaps>,
}

/// An evaluator as the chain drives it: the stage evaluations of [`Eval`], plus the counters,
/// the cycle model's events, where the values are (for the compare) and the pixels written.
pub(crate) trait Evaluator: Eval {
    /// What a primitive carries besides its values (the compare: whether setup diverged).
    type PrimTag: Copy + Default;

    fn counters(&mut self) -> &mut Counters;
    /// Whether a primitive's quads are skipped (zero area).
    fn skip(planes: &Self::V<Planes<Num>>) -> bool;

    // The cycle model's events (the fixed model with a timer; the others ignore them).
    fn quad_event(&mut self, _primitive: u32, _x: u32, _y: u32) {}
    /// Operations the current fragment asks of the effect units.
    fn effect_ops(&mut self, _ops: &crate::timing::effects::Ops) {}
    fn begin_fragment(&mut self, _texture: usize) {}
    /// The reads that follow go to map `id`.
    fn texture(&mut self, _id: usize) {}
    fn end_fragment(&mut self) {}

    // Where the values are (the compare attaches its records to them).
    fn begin_primitive(&mut self, _index: usize) {}
    fn end_primitive(&mut self) -> Self::PrimTag {
        Self::PrimTag::default()
    }
    fn begin_quad(
        &mut self,
        _q: &QuadIn,
        _covered: &[Option<(u32, u32)>; 4],
        _tag: &Self::PrimTag,
    ) {
    }
    /// The following per-pixel stages work on pixel `k` of the quad.
    fn at_pixel(&mut self, _k: usize) {}
    /// The following stage works on the whole quad.
    fn at_quad(&mut self) {}

    /// A pixel of an unshaded material: its display colour and its filtered colour.
    fn write_color(
        &mut self,
        x: u32,
        y: u32,
        rgba: &Self::V<Same<[u8; 4]>>,
        color: &Self::V<[Num; 4]>,
    );
    /// A pixel of a shaded material: its display colour and its radiance.
    fn write_radiance(
        &mut self,
        x: u32,
        y: u32,
        rgba: &Self::V<Same<[u8; 4]>>,
        radiance: &Self::V<[Num; 3]>,
    );
}

/// A pixel's mixture lobe (`effects.env_lobe = "mixture"`): its bump footprint's probe count,
/// its groups' blended texels and each group slot's surface.
pub(crate) struct MixPixel<E: Eval> {
    pub probes: u32,
    pub groups: usize,
    pub texels: E::V<[RoughTexel<Num>; MAX_LOOKUPS]>,
    pub surfaces: [E::V<Surface<Num>>; MAX_LOOKUPS],
}

/// A primitive after setup.
pub(crate) struct PrimState<E: Evaluator> {
    pub planes: E::V<Planes<Num>>,
    pub material: u16,
    /// The barycentric planes and the prepared vertex geometry of a shaded material.
    pub shaded: Option<ShadedPrim<E>>,
    pub tag: E::PrimTag,
}

pub(crate) struct ShadedPrim<E: Eval> {
    pub bary: E::V<Planes<Num>>,
    pub geom: E::V<PrimGeom<Num>>,
}

/// Shared checks of incoming items, so every pipeline refuses the same inputs.
pub(crate) fn check_primitive(
    scene: &SceneData,
    index: usize,
    p: &PrimitiveIn,
) -> Result<(), SceneError> {
    if p.material as usize >= scene.materials.len() {
        return Err(SceneError::BadMaterial {
            index,
            material: p.material,
            count: scene.materials.len(),
        });
    }
    if scene.materials[p.material as usize].shading.is_some() && p.geom.is_none() {
        return Err(SceneError::NoGeometry {
            index,
            material: p.material,
        });
    }
    Ok(())
}

pub(crate) fn check_quad(scene: &SceneData, prims: usize, q: &QuadIn) -> Result<(), SceneError> {
    if q.primitive as usize >= prims {
        return Err(SceneError::BadPrimitive {
            x: q.x,
            y: q.y,
            primitive: q.primitive,
            count: prims,
        });
    }
    if q.x >= scene.width || q.y >= scene.height {
        return Err(SceneError::OutsideFrame {
            x: q.x,
            y: q.y,
            width: scene.width,
            height: scene.height,
        });
    }
    Ok(())
}

/// The screen positions of a quad's covered pixels that lie inside the frame.
#[inline]
fn covered_pixels(scene: &SceneData, q: &QuadIn) -> [Option<(u32, u32)>; 4] {
    [0, 1, 2, 3].map(|k| {
        let (ix, iy) = QUAD_PIXELS[k];
        let (x, y) = (q.x + ix, q.y + iy);
        (q.coverage >> k & 1 == 1 && x < scene.width && y < scene.height).then_some((x, y))
    })
}

/// Set up primitive `index` (checked by the caller).
pub(crate) fn primitive<E: Evaluator>(
    cx: Chain<'_>,
    e: &mut E,
    index: usize,
    p: &PrimitiveIn,
) -> PrimState<E> {
    let st = cx.stages;
    e.begin_primitive(index);
    let planes = e.run(&st.setup, (), &E::lift(p.setup, p.setup, p.setup));
    let rejected = E::facts(&planes);
    let c = e.counters();
    c.setup.primitives += 1;
    c.setup.rejected += rejected as u64;
    let shaded = match p.geom {
        Some(g)
            if cx.maps.is_some() && cx.scene.materials[p.material as usize].shading.is_some() =>
        {
            let bary = bary_input(p);
            Some(ShadedPrim {
                bary: e.run_quiet(&st.setup, (), &E::lift(bary, bary, bary)),
                geom: e.run_quiet(&st.effects.geom, (), &E::lift(g, g, g)),
            })
        }
        _ => None,
    };
    PrimState {
        planes,
        material: p.material,
        shaded,
        tag: e.end_primitive(),
    }
}

/// Calls `$f::<$g.., BUMP, ENV, HIGHLIGHT>($args..)` with a material's chain flags as constants:
/// one match per quad on the material's chain, none per fragment or stage.
macro_rules! with_chain {
    ($chain:expr, $f:ident::<$($g:ty),*>($($arg:expr),* $(,)?)) => {{
        let chain: $crate::effects::Chain = $chain;
        match (chain.bump, chain.env, chain.highlight) {
            (false, false, false) => $f::<$($g,)* false, false, false>($($arg),*),
            (false, false, true) => $f::<$($g,)* false, false, true>($($arg),*),
            (false, true, false) => $f::<$($g,)* false, true, false>($($arg),*),
            (false, true, true) => $f::<$($g,)* false, true, true>($($arg),*),
            (true, false, false) => $f::<$($g,)* true, false, false>($($arg),*),
            (true, false, true) => $f::<$($g,)* true, false, true>($($arg),*),
            (true, true, false) => $f::<$($g,)* true, true, false>($($arg),*),
            (true, true, true) => $f::<$($g,)* true, true, true>($($arg),*),
        }
    }};
}

/// Run one quad through the chain of its material.
pub(crate) fn quad<E: Evaluator, F: FilterFor<E>>(
    cx: Chain<'_>,
    e: &mut E,
    prims: &[PrimState<E>],
    q: &QuadIn,
) -> Result<(), SceneError> {
    check_quad(cx.scene, prims.len(), q)?;
    let prim = &prims[q.primitive as usize];
    if E::skip(&prim.planes) {
        return Ok(());
    }
    e.quad_event(q.primitive, q.x, q.y);
    let covered = covered_pixels(cx.scene, q);
    e.begin_quad(q, &covered, &prim.tag);
    let frags = e.run(&cx.stages.interp, QuadAt { x: q.x, y: q.y }, &prim.planes);
    let c = e.counters();
    c.interp.quads += 1;
    c.interp.pixels += 4;
    let mat = &cx.scene.materials[prim.material as usize];
    let quad = Quad {
        at: QuadAt { x: q.x, y: q.y },
        covered,
        mat,
    };
    match (&prim.shaded, cx.maps) {
        (Some(sp), Some(maps)) => {
            let consts = &maps.materials[prim.material as usize];
            with_chain!(
                consts.chain,
                shaded_quad::<E, F>(cx, e, maps, consts, sp, &quad, &frags)
            );
        }
        _ => plain_quad::<E, F>(cx, e, &quad, &frags),
    }
    Ok(())
}

/// What a quad's stages need of it besides values.
struct Quad<'a> {
    at: QuadAt,
    covered: [Option<(u32, u32)>; 4],
    mat: &'a MaterialIn,
}

impl Quad<'_> {
    /// The material's colour texture.
    fn texels<'s>(&self, scene: &'s SceneData) -> TexelSource<'s> {
        TexelSource::new(&scene.textures[self.mat.texture], self.mat.wrap)
    }
}

/// The colour texture's filtered colour of one fragment, and the selection's counters.
#[inline(always)]
fn colour<E: Evaluator, F: FilterFor<E>>(
    cx: Chain<'_>,
    e: &mut E,
    src: TexelSource<'_>,
    frag: &E::V<FragmentUv<Num>>,
) -> E::V<[Num; 4]> {
    let (color, facts) = F::colour(e, &cx.stages.filter, src, frag);
    if let Some(f) = facts {
        let c = e.counters();
        c.lod.single_level += !f.two_levels as u64;
        c.sampler.probe_histogram.record(f.probes as u64);
    }
    color
}

/// A quad of a plain textured material: the filter and the output.
#[inline(always)]
fn plain_quad<E: Evaluator, F: FilterFor<E>>(
    cx: Chain<'_>,
    e: &mut E,
    quad: &Quad<'_>,
    frags: &E::V<[FragmentUv<Num>; 4]>,
) {
    let src = quad.texels(cx.scene);
    for k in 0..4 {
        let Some((x, y)) = quad.covered[k] else {
            e.counters().interp.helper_pixels += 1;
            continue;
        };
        e.at_pixel(k);
        e.counters().lod.fragments += 1;
        e.begin_fragment(quad.mat.texture);
        let color = colour::<E, F>(cx, e, src, &E::pick(frags, k));
        e.end_fragment();
        e.counters().sampler.fragments += 1;
        let rgba = e.run(&cx.stages.output, (), &color);
        e.counters().output.fragments += 1;
        e.write_color(x, y, &rgba, &color);
    }
}

/// Timer ids of the effect maps: after the colour textures, the bump maps, then the
/// environment.
fn bump_map_id(scene: &SceneData, b: usize) -> usize {
    scene.textures.len() + b
}
fn env_map_id(scene: &SceneData) -> usize {
    scene.textures.len() + scene.bump_fields.len()
}

/// A quad of a shaded material, through the stages of its chain (`docs/effects.md`).
///
/// All four pixels of a quad need their frame, bump texel and surface, because the reflection's
/// quad differences use the helper pixels too; so the quad's bump reads are issued inside the
/// cycle model's window of its first covered fragment. Each covered fragment then reads its
/// colour and environment texels.
#[allow(clippy::too_many_arguments)]
/// The environment's own selection (`effects.env_filter`): its kind is data of the model, so
/// one match per fragment picks the selection type (the colour filter's path has none).
fn env_select<E: Evaluator>(
    e: &mut E,
    u: &FilterUnits,
    dims: TexDims,
    uv: &E::V<FragmentUv<Num>>,
) -> E::V<AnisoOut<Num>> {
    match u.cfg.kind {
        FilterKind::Trilinear | FilterKind::Ewa => {
            <Twins<Trilinear> as FilterFor<E>>::select_map(e, u, dims, uv)
        }
        FilterKind::Footprint | FilterKind::Ext => {
            <Twins<Anisotropic> as FilterFor<E>>::select_map(e, u, dims, uv)
        }
    }
}

fn shaded_quad<
    E: Evaluator,
    F: FilterFor<E>,
    const BUMP: bool,
    const ENV: bool,
    const HIGHLIGHT: bool,
>(
    cx: Chain<'_>,
    e: &mut E,
    maps: &EffectMaps,
    consts: &MaterialConsts,
    sp: &ShadedPrim<E>,
    quad: &Quad<'_>,
    frags: &E::V<[FragmentUv<Num>; 4]>,
) {
    let (st, scene, mat) = (cx.stages, cx.scene, quad.mat);
    let ef = &st.effects;
    let Some(sh) = mat.shading else { return };
    let Some(first) = (0..4).find(|&k| quad.covered[k].is_some()) else {
        e.counters().interp.helper_pixels += 4;
        return;
    };
    let bary = e.run_quiet(&st.interp, quad.at, &sp.bary);
    e.begin_fragment(mat.texture);
    let frame_ctx = FrameCtx {
        axes: BUMP.then_some(sh.frame),
        main: consts.main,
    };
    let bump_index = sh.bump.unwrap_or(0);
    // The mixture lobe needs the bump footprint's probes (a bumped chain) and an environment.
    let mix = if BUMP && ENV {
        ef.mixture.as_ref()
    } else {
        None
    };
    type Pixel<E> = (
        <E as Eval>::V<LocalFrame<Num>>,
        <E as Eval>::V<RoughTexel<Num>>,
        <E as Eval>::V<Surface<Num>>,
        // Boxed: the single lobe's pixels carry one pointer, not the groups' values.
        Option<Box<MixPixel<E>>>,
    );
    let px: [Pixel<E>; 4] = std::array::from_fn(|k| {
        e.at_pixel(k);
        let frame = e.run(&ef.frame, frame_ctx, &E::zip2(&sp.geom, &E::pick(&bary, k)));
        let bump = if BUMP {
            let fell_back = E::facts(&frame);
            let c = e.counters();
            c.effects.frames += 1;
            c.effects.frame_fallbacks += fell_back as u64;
            let map = &maps.bumps[bump_index];
            let frag = E::pick(frags, k);
            let dims = map_dims(map.level_size(0), map.level_count());
            let sel = F::select_map(e, &st.filter, dims, &frag);
            e.texture(bump_map_id(scene, bump_index));
            let ctx = MapFetchCtx {
                probe: &st.filter.probe,
                wrap: sh.bump_wrap,
            };
            let input = E::zip2(&frag, &sel);
            let bump = e.fetch(map, ctx, &input, EffectMap::Bump);
            let groups = mix.map(|(unit, _)| {
                let probes = E::facts(&sel).probes.max(1);
                (probes, e.run(unit, (map, ctx), &input))
            });
            (bump, groups)
        } else {
            let none = E::lift(
                RoughTexel::default(),
                RoughTexel::default(),
                RoughTexel::default(),
            );
            (none, None)
        };
        let (bump, groups) = bump;
        let surface = e.run(&ef.surface, BUMP, &E::zip2(&frame, &bump));
        // The mixture: each probe group's own perturbed normal and reflection; slots beyond the
        // pixel's groups repeat slot (j mod G) (its neighbours' quad differences may read them).
        let mixed = match (mix, groups) {
            (Some((unit, _)), Some((probes, texels))) => {
                let g = mixture::groups(probes, unit.lookups) as usize;
                let mut surfaces: [Option<<E as Eval>::V<Surface<Num>>>; MAX_LOOKUPS] =
                    [None; MAX_LOOKUPS];
                for j in 0..g {
                    let t = E::pick(&texels, j);
                    surfaces[j] = Some(e.run(&ef.surface, BUMP, &E::zip2(&frame, &t)));
                }
                Some(Box::new(MixPixel {
                    probes,
                    groups: g,
                    texels,
                    surfaces: std::array::from_fn(|j| surfaces[j % g].unwrap_or(surface)),
                }))
            }
            _ => None,
        };
        (frame, bump, surface, mixed)
    });
    // The quad's frames, normalisations, reflections and environment coordinates, in the
    // effect units before its first fragment is addressed.
    let natural = !matches!(sh.frame, FrameKind::MainDirection);
    e.effect_ops(&fx_ops::quad_front(BUMP, ENV, natural));
    let looked_up = quad.covered.map(|c| c.is_some());
    let src = quad.texels(scene);
    // The mixture's footprints, one quad per group slot (the single lobe's stage on each
    // group's surfaces and texels).
    let mix_uv = mix.map(|_| {
        let slots = (0..4)
            .filter(|&k| quad.covered[k].is_some())
            .filter_map(|k| px[k].3.as_ref().map(|m| m.groups))
            .max()
            .unwrap_or(1);
        e.effect_ops(&fx_ops::mixture_front(slots as u32));
        let cube = maps.env.as_ref().is_some_and(|m| m.is_cube());
        let uvs: [Option<<E as Eval>::V<[FragmentUv<Num>; 4]>>; MAX_LOOKUPS] =
            std::array::from_fn(|j| {
                (j < slots).then(|| {
                    e.at_quad();
                    let at = |k: usize| px[k].3.as_ref();
                    let surfaces =
                        E::gather(&[0, 1, 2, 3].map(|k| at(k).map_or(px[k].2, |m| m.surfaces[j])));
                    let bumps = E::gather(
                        &[0, 1, 2, 3]
                            .map(|k| at(k).map_or(px[k].1, |m| E::pick(&m.texels, j % m.groups))),
                    );
                    let ctx = EnvQuadCtx {
                        looked_up: [0, 1, 2, 3].map(|k| {
                            quad.covered[k].is_some() && at(k).is_some_and(|m| j < m.groups)
                        }),
                        cone: BUMP,
                        cube,
                    };
                    e.run(&ef.env, ctx, &E::zip2(&surfaces, &bumps))
                })
            });
        uvs
    });
    let env_uv = (ENV && mix.is_none()).then(|| {
        e.at_quad();
        let surfaces = E::gather(&[0, 1, 2, 3].map(|k| px[k].2));
        let bumps = E::gather(&[0, 1, 2, 3].map(|k| px[k].1));
        let ctx = EnvQuadCtx {
            looked_up,
            cone: BUMP,
            cube: maps.env.as_ref().is_some_and(|m| m.is_cube()),
        };
        e.run(&ef.env, ctx, &E::zip2(&surfaces, &bumps))
    });
    for k in 0..4 {
        let Some((x, y)) = quad.covered[k] else {
            e.counters().interp.helper_pixels += 1;
            continue;
        };
        e.at_pixel(k);
        if k != first {
            e.begin_fragment(mat.texture);
        } else {
            e.texture(mat.texture);
        }
        e.counters().lod.fragments += 1;
        let color = colour::<E, F>(cx, e, src, &E::pick(frags, k));
        e.counters().sampler.fragments += 1;
        let env_lookup = |e: &mut E, map: &EnvMap, uv: &<E as Eval>::V<[FragmentUv<Num>; 4]>| {
            let uv = E::pick(uv, k);
            let dims = map_dims(map.level_size(0), map.level_count());
            let (sel, probe) = match &ef.env_filter {
                None => (F::select_map(e, &st.filter, dims, &uv), &st.filter.probe),
                Some(u) => (env_select(e, u, dims, &uv), &u.probe),
            };
            e.texture(env_map_id(scene));
            e.fetch(map, probe, &E::zip2(&uv, &sel), EffectMap::Env)
        };
        let env = match (&maps.env, &env_uv, &mix_uv, &px[k].3, mix) {
            (Some(map), Some(uv), _, _, _) if ENV => env_lookup(e, map, uv),
            (Some(map), _, Some(uvs), Some(m), Some((_, avg))) if ENV => {
                let zero = E::lift([0; 3], [0.0; 3], [0.0; 3]);
                let radiances: [<E as Eval>::V<[Num; 3]>; MAX_LOOKUPS] =
                    std::array::from_fn(|j| match &uvs[j] {
                        Some(uv) if j < m.groups => env_lookup(e, map, uv),
                        _ => zero,
                    });
                e.run(avg, m.probes, &E::gather(&radiances))
            }
            _ => E::lift([0; 3], [0.0; 3], [0.0; 3]),
        };
        e.effect_ops(&fx_ops::fragment_back(HIGHLIGHT));
        e.end_fragment();
        let (frame, bump, surface, _) = &px[k];
        let highlight = if HIGHLIGHT {
            let ctx = HighlightCtx {
                frames: &ef.frame,
                light: &consts.light,
            };
            e.run(&ef.highlight, ctx, &E::zip3(surface, frame, bump))
        } else {
            E::lift(0, 0.0, 0.0)
        };
        let input = E::zip4(surface, &color, &env, &highlight);
        let radiance = e.run(&ef.radiance, &consts.light, &input);
        let c = e.counters();
        c.effects.fragments += 1;
        c.output.fragments += 1;
        let rgba = e.run(&ef.display, (), &radiance);
        e.write_radiance(x, y, &rgba, &radiance);
    }
}
